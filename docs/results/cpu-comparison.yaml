# The paper's comparison (its MuJoCo figure) from pre-trainings kept in the zoo, every method by
# its own source's recipe at `cpu` sizes (docs/results/cpu-baselines.md, "The comparison from
# pre-trainings that hold: plan"). The data, then each method's pre-trainings, seeds 0-4:
#   enoto data make halfcheetah-medium-v5 --preset cpu --seed 0
#   enoto pretrain --method M --dataset TASK-medium-v5-cpu --env ENV --preset cpu --seed S --offline-steps 50000 \
#       --set offline_eval_interval=2500 eval_episodes=10 keep_offline_checkpoints=5 --out RUN
#   enoto zoo add RUN --name PREFIX-TASK-medium-v5-cpu-seedS
# with (M, PREFIX) = (cqln-sacn, cql10), (cql-sac, cql2), (iql, iql), (pex, pex), (awac, awac),
# (calql, calql), (br, br); then the fine-tunings only:
#   enoto sweep docs/results/cpu-comparison.yaml --out ~/runs/cpu-comparison --workers 2
#   enoto plot ~/runs/cpu-comparison --out docs/results/cpu-comparison
# Fixed before the runs: 5 seeds, 30,000 online steps, evaluations every 1,000 steps with 10 episodes.
preset: cpu
seeds: 5
online_steps: 30000
set: {online_eval_interval: 1000, eval_episodes: 10}
datasets:
  - {dataset: halfcheetah-medium-v5-cpu, env: HalfCheetah-v5}
  # Walker2d is left out (CQL-10's pre-trainings do not hold there; docs/results/cpu-claims.md).
  # Hopper: cpu-comparison-hopper.yaml (its CQL pre-trainings sum the conservative penalty, and so
  # does its CQL->CQL online).
variants:   # the first label is the one scores.md's probability of improvement compares with each other
  - {label: ENOTO, method: enoto-cql, pretrained: "zoo:cql10-{dataset}-seed{seed}"}
  - {label: AWAC, method: awac, pretrained: "zoo:awac-{dataset}-seed{seed}"}
  - {label: IQL, method: iql, pretrained: "zoo:iql-{dataset}-seed{seed}"}
  - {label: PEX, method: pex, pretrained: "zoo:pex-{dataset}-seed{seed}"}
  - {label: Cal-QL, method: calql, pretrained: "zoo:calql-{dataset}-seed{seed}"}
  - {label: BR, method: br, pretrained: "zoo:br-{dataset}-seed{seed}"}
  - {label: CQL-SAC, method: cql-sac, pretrained: "zoo:cql2-{dataset}-seed{seed}"}
  - {label: CQL-CQL, method: cql-cql, pretrained: "zoo:cql2-{dataset}-seed{seed}"}
  - {label: SAC, method: sac}
  - {label: Scratch, method: scratch}

# The paper's claims about the switch, retested from pre-trainings that are kept in the zoo
# (docs/results/cpu-claims.md). The data, then the pre-trainings (each `enoto pretrain` below, seeds
# 0-4, then `enoto zoo add RUN --name NAME` with the names the variants read), then this grid:
#   enoto data make halfcheetah-medium-v5 --preset cpu --seed 0
#   enoto data make walker2d-medium-v5 --preset cpu --seed 0
#   enoto pretrain --method cqln-sacn --dataset TASK-medium-v5-cpu --env ENV --preset cpu --seed S --offline-steps 50000 \
#       --set offline_eval_interval=2500 eval_episodes=10 keep_offline_checkpoints=5 --out RUN   # zoo: cql10-TASK-medium-v5-cpu-seedS
#   enoto pretrain --method cql-sac ... (the same)                                                # zoo: cql2-TASK-medium-v5-cpu-seedS
#   enoto sweep docs/results/cpu-claims.yaml --out ~/runs/cpu-claims --workers 2
#   enoto plot ~/runs/cpu-claims --out docs/results/cpu-claims
# Fixed before the runs: 5 seeds, 30,000 online steps, evaluations every 1,000 steps with 10 episodes.
preset: cpu
seeds: 5
online_steps: 30000
set: {online_eval_interval: 1000, eval_episodes: 10}
datasets:
  - {dataset: halfcheetah-medium-v5-cpu, env: HalfCheetah-v5}
  - {dataset: walker2d-medium-v5-cpu, env: Walker2d-v5}
  # Hopper: cpu-claims-hopper.yaml (its pre-trainings sum the conservative penalty, and so does its CQL->CQL online)
variants:   # the first label is the one scores.md's probability of improvement compares with each other
  - {label: ENOTO, method: enoto-cql, pretrained: "zoo:cql10-{dataset}-seed{seed}"}
  - {label: CQLN-SACN, method: cqln-sacn, pretrained: "zoo:cql10-{dataset}-seed{seed}"}
  - {label: CQL-SAC, method: cql-sac, pretrained: "zoo:cql2-{dataset}-seed{seed}"}
  - {label: CQL-CQL, method: cql-cql, pretrained: "zoo:cql2-{dataset}-seed{seed}"}

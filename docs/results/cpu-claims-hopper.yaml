# The paper's claims about the switch on Hopper, from pre-trainings with the conservative penalty
# summed over the critics (docs/results/cpu-claims.md, "Hopper with the summed penalty"; with the
# reference's averaged penalty no Hopper pre-training holds). The data, the ten pre-trainings
# (seeds 0-4 of each, then `enoto zoo add RUN --name NAME` with the names the variants read), then this grid:
#   enoto data make hopper-medium-v5 --preset cpu --seed 0        # sha256 6a42c030653ac3c991e444727684b5cd55270795ce2744bea73d14cf6b9428a4
#   enoto pretrain --method cqln-sacn --dataset hopper-medium-v5-cpu --env Hopper-v5 --preset cpu --seed S --offline-steps 50000 \
#       --set offline.conservative_reduction=sum offline_eval_interval=2500 eval_episodes=10 keep_offline_checkpoints=5 \
#       --out RUN   # zoo: cql10-hopper-medium-v5-cpu-seedS
#   enoto pretrain --method cql-sac ... (the same)                 # zoo: cql2-hopper-medium-v5-cpu-seedS
#   enoto sweep docs/results/cpu-claims-hopper.yaml --out ~/runs/cpu-claims-hopper --workers 2
#   enoto plot ~/runs/cpu-claims-hopper --out docs/results/cpu-claims
# Fixed before the runs: cpu-claims.yaml's settings; CQL->CQL keeps the summed penalty online, as
# its pre-training had it.
preset: cpu
seeds: 5
online_steps: 30000
set: {online_eval_interval: 1000, eval_episodes: 10}
datasets:
  - {dataset: hopper-medium-v5-cpu, env: Hopper-v5}
variants:   # the first label is the one scores.md's probability of improvement compares with each other
  - {label: ENOTO, method: enoto-cql, pretrained: "zoo:cql10-{dataset}-seed{seed}"}
  - {label: CQLN-SACN, method: cqln-sacn, pretrained: "zoo:cql10-{dataset}-seed{seed}"}
  - {label: CQL-SAC, method: cql-sac, pretrained: "zoo:cql2-{dataset}-seed{seed}"}
  - {label: CQL-CQL, method: cql-cql, set: {online.conservative_reduction: sum}, pretrained: "zoo:cql2-{dataset}-seed{seed}"}

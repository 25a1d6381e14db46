# The paper's grid at CPU scale; the report is docs/results/cpu-reproduction.md.
#   enoto data make hopper-medium-v5 --preset cpu --seed 0          # sha256 6a42c030653ac3c991e444727684b5cd55270795ce2744bea73d14cf6b9428a4
#   enoto data make hopper-medium-replay-v5 --preset cpu --seed 0   # sha256 634a122bb77f637d1ca82300708c1fc643712bffb272c802bd83649db6aa8d5a
#   enoto sweep docs/results/cpu-reproduction.yaml --out ~/runs/cpu-reproduction-v2 --workers 2
#   enoto plot ~/runs/cpu-reproduction-v2 --out docs/results/cpu-reproduction
# `data make --preset cpu` writes the -cpu names below. Scratch and SAC do not read the dataset:
# the sweep runs them once for Hopper-v5.
preset: cpu   # run in float32, before the cpu preset's bfloat16 default (pinned in set:)
seeds: 3
offline_steps: 3000
online_steps: 8000
set: {online_eval_interval: 1000, compute_dtype: float32}   # the switch is resolved to 1,000 environment steps
datasets:
  - {dataset: hopper-medium-v5-cpu, env: Hopper-v5}
  - {dataset: hopper-medium-replay-v5-cpu, env: Hopper-v5}
variants:
  # Q-ensembles (paper Fig. 1)
  - {label: CQL-CQL, method: cql-cql}
  - {label: CQL-SAC, method: cql-sac}
  - {label: CQLN-SACN, method: cqln-sacn}
  - {label: ENOTO, method: enoto-cql}
  # target rules on SAC-N after CQL-N (Fig. 3); MinQ is CQLN-SACN above
  - {label: MeanQ, method: cqln-sacn, set: {online.target_rule: mean}}
  - {label: REM, method: cqln-sacn, set: {online.target_rule: rem}}
  - {label: RandomMinPair, method: cqln-sacn, set: {online.target_rule: random_min_pair}}
  - {label: WeightedMinPair, method: cqln-sacn, set: {online.target_rule: weighted_min_pair}}
  # exploration on SAC-N + WeightedMinPair (Fig. 4); "none" is WeightedMinPair above, SUNRISE is ENOTO
  - {label: BootstrappedDQN, method: cqln-sacn, set: {online.target_rule: weighted_min_pair, online.exploration: bootstrapped-dqn}}
  - {label: OAC, method: cqln-sacn, set: {online.target_rule: weighted_min_pair, online.exploration: oac}}
  # baselines and the offline-data ablation (Fig. 5)
  - {label: Scratch, method: scratch}
  - {label: SAC, method: sac}
  - {label: ENOTO-buffer, method: enoto-cql, set: {online_buffer: offline}}
# one figure per claim of the report (enoto plot draws each group on figures of its own)
figures:
  q-ensembles: [CQL-CQL, CQL-SAC, CQLN-SACN, ENOTO]
  target-rules: [CQLN-SACN, MeanQ, REM, RandomMinPair, WeightedMinPair]
  exploration: [WeightedMinPair, BootstrappedDQN, OAC, ENOTO]
  baselines: [ENOTO, ENOTO-buffer, Scratch, SAC, CQL-CQL]

# BR for the baseline comparison (docs/results/cpu-baselines.md), on hopper-medium only: its five
# CQL agents pre-train at about 1.1 updates/s here (3 seeds vmapped, beside a second worker), so
# the second dataset was left out to fit the time available. Same preset, steps and seeds as cpu-baselines.yaml.
#   enoto data make hopper-medium-v5 --preset cpu --seed 0          # sha256 6a42c030653ac3c991e444727684b5cd55270795ce2744bea73d14cf6b9428a4
preset: cpu   # run in float32, before the cpu preset's bfloat16 default (pinned in set:)
seeds: 3
offline_steps: 3000
online_steps: 8000
set: {online_eval_interval: 1000, compute_dtype: float32}
datasets:
  - {dataset: hopper-medium-v5-cpu, env: Hopper-v5}
variants:
  - {label: BR, method: br}
figures:
  offline-to-online: [BR]   # joined with cpu-baselines.yaml's group when both are plotted together

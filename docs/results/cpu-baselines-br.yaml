# BR for the baseline comparison (docs/results/cpu-baselines.md), on hopper-medium only: its five
# CQL agents pre-train at about 1.1 updates/s here (3 seeds vmapped, beside a second worker), so
# the second dataset was cut to fit the session. Same preset, steps and seeds as cpu-baselines.yaml.
preset: cpu   # run in float32, before the cpu preset's bfloat16 default (pinned in set:)
seeds: 3
offline_steps: 3000
online_steps: 8000
set: {online_eval_interval: 1000, compute_dtype: float32}
datasets:
  - {dataset: hopper-medium-v5, env: Hopper-v5}
variants:
  - {label: BR, method: br}
figures:
  offline-to-online: [BR]   # joined with cpu-baselines.yaml's group when both are plotted together

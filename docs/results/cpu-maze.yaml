# ENOTO-LAPO against the paper's AntMaze baselines, on PointMaze datasets generated here by
# D4RL's maze2d recipe (AntMaze's data needs a trained goal-reaching ant). The report is
# docs/results/cpu-maze.md.
#   enoto data make pointmaze-umaze-v3 --preset cpu; enoto data make pointmaze-medium-v3 --preset cpu
#   enoto sweep docs/results/cpu-maze.yaml --out ~/runs/cpu-maze --workers 2
#   enoto plot ~/runs/cpu-maze --out docs/results/cpu-maze
# `data make --preset cpu` writes the -cpu names below. Each dataset names its environment (the one
# its file's metadata names), and evaluation and online training use its fixed evaluation goal.
preset: cpu   # run in float32, before the cpu preset's bfloat16 default (pinned in set:)
seeds: 3
offline_steps: 3000
online_steps: 6000
set: {online_eval_interval: 1000, offline_eval_interval: 1000, eval_episodes: 10, compute_dtype: float32}
datasets:
  - {dataset: pointmaze-umaze-v3-cpu, env: PointMaze_UMaze-v3}
  - {dataset: pointmaze-medium-v3-cpu, env: PointMaze_Medium-v3}
variants:
  - {label: ENOTO-LAPO, method: enoto-lapo}
  - {label: LAPO, method: lapo}
  - {label: IQL, method: iql}
  - {label: PEX, method: pex}
  - {label: Cal-QL, method: calql}
figures:
  offline-to-online: [ENOTO-LAPO, LAPO, IQL, PEX, Cal-QL]

# The paper's baseline comparison (its MuJoCo figure) at CPU scale; the report is
# docs/results/cpu-baselines.md. Same preset, steps, seeds and datasets as cpu-reproduction.yaml,
# so the two sweeps run into one folder share ENOTO, SAC and Scratch.
#   enoto data make hopper-medium-v5 --preset cpu --seed 0          # sha256 6a42c030653ac3c991e444727684b5cd55270795ce2744bea73d14cf6b9428a4
#   enoto data make hopper-medium-replay-v5 --preset cpu --seed 0   # sha256 634a122bb77f637d1ca82300708c1fc643712bffb272c802bd83649db6aa8d5a
#   enoto sweep docs/results/cpu-baselines.yaml --out ~/runs/cpu-baselines --workers 2
#   enoto sweep docs/results/cpu-baselines-br.yaml --out ~/runs/cpu-baselines-br   (BR, medium only)
#   enoto plot ~/runs/cpu-baselines ~/runs/cpu-baselines-br --out docs/results/cpu-baselines
# `data make --preset cpu` writes the -cpu names below. Scratch and SAC do not read the dataset:
# the sweep runs them once for Hopper-v5.
preset: cpu   # run in float32, before the cpu preset's bfloat16 default (pinned in set:)
seeds: 3
offline_steps: 3000
online_steps: 8000
set: {online_eval_interval: 1000, compute_dtype: float32}
datasets:
  - {dataset: hopper-medium-v5-cpu, env: Hopper-v5}
  - {dataset: hopper-medium-replay-v5-cpu, env: Hopper-v5}
variants:
  - {label: ENOTO, method: enoto-cql}
  - {label: IQL, method: iql}
  - {label: AWAC, method: awac}
  - {label: Cal-QL, method: calql}
  - {label: PEX, method: pex}
  - {label: SAC, method: sac}
  - {label: Scratch, method: scratch}
figures:
  offline-to-online: [ENOTO, IQL, AWAC, Cal-QL, PEX]   # cpu-baselines-br.yaml's group adds BR

# ENOTO's two online switches one at a time, beside the grid of docs/results/cpu-claims.yaml (same
# pre-trainings from the zoo, settings and seeds; docs/results/cpu-claims.md, "ENOTO's two online
# switches one at a time"). Run into the claims grid's folder, whose ENOTO and CQLN-SACN runs are done
# and skipped (the data and the CQL-10 pre-trainings as that file's header makes them):
#   enoto data make halfcheetah-medium-v5 --preset cpu --seed 0
#   enoto sweep docs/results/cpu-claims-switches.yaml --out ~/runs/cpu-claims --only-datasets halfcheetah-medium-v5-cpu
# Fixed before the runs: 5 seeds, 30,000 online steps, evaluations every 1,000 steps with 10 episodes.
preset: cpu
seeds: 5
online_steps: 30000
set: {online_eval_interval: 1000, eval_episodes: 10}
datasets:
  - {dataset: halfcheetah-medium-v5-cpu, env: HalfCheetah-v5}
variants:
  - {label: ENOTO, method: enoto-cql, pretrained: "zoo:cql10-{dataset}-seed{seed}"}
  - {label: CQLN-SACN, method: cqln-sacn, pretrained: "zoo:cql10-{dataset}-seed{seed}"}
  - label: CQLN-SACN+WMP
    method: cqln-sacn
    pretrained: "zoo:cql10-{dataset}-seed{seed}"
    set: {online.target_rule: weighted_min_pair}
  - label: CQLN-SACN+SUNRISE
    method: cqln-sacn
    pretrained: "zoo:cql10-{dataset}-seed{seed}"
    set: {online.sunrise_weighting: sample}

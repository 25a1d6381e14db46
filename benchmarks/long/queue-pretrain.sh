#!/usr/bin/env bash
# Resumable long pre-training through `enoto pretrain` on one core (issue 19's N = 2 and `sum`
# curves): queue-pretrain.sh CORE NAME METHOD "SEED:STEPS ..." [--set KEY=VALUE ...]; rerun the same
# command after an interruption (each run resumes from its last evaluation's checkpoint).
set -u
CORE=$1; NAME=$2; METHOD=$3; ITEMS=$4; shift 4
W=~/enoto-long/wt-1348fd3
PY=/work/main/.venv/bin/python
DATA=~/enoto-long/data/hopper-medium-v5.hdf5
for item in $ITEMS; do
  seed=${item%%:*}; steps=${item##*:}; out=~/enoto-long/$NAME/seed$seed
  resume=(); [ -f "$out/config.json" ] && resume=(--resume)
  echo "$(date -Is) start $NAME seed $seed steps $steps core $CORE"
  PYTHONPATH=$W/src XLA_FLAGS=--xla_cpu_multi_thread_eigen=false taskset -c $CORE \
    $PY -m enoto.cli pretrain --method $METHOD --dataset $DATA --env Hopper-v5 --preset cpu --seed $seed \
    --offline-steps $steps --out $out --no-progress "${resume[@]}" \
    --set offline_eval_interval=2500 eval_episodes=10 "$@" > $out.log 2>&1
  echo "$(date -Is) end $NAME seed $seed rc $?"
done

#!/usr/bin/env bash
# Resumable queue of long runs on one core: queue.sh CORE DTYPE "SEED:STEPS ..."; rerun the same
# command after an interruption (each run resumes from its last evaluation's checkpoint).
set -u
CORE=$1; DTYPE=$2; shift 2
W=~/enoto-long/wt-1348fd3
PY=/work/main/.venv/bin/python
DATA=$W/../data/hopper-medium-v5.hdf5
for item in $1; do
  seed=${item%%:*}; steps=${item##*:}
  echo "$(date -Is) start seed $seed steps $steps dtype $DTYPE core $CORE"
  PYTHONPATH=$W/src XLA_FLAGS=--xla_cpu_multi_thread_eigen=false taskset -c $CORE \
    $PY $W/benchmarks/parity_d3rlpy.py --side enoto --cases cql-10 --seeds $seed --dataset $DATA \
    --offline-steps $steps --offline-eval-interval 2500 --eval-episodes 10 --compute-dtype $DTYPE \
    --out ~/enoto-long/cql10-$DTYPE
  echo "$(date -Is) end seed $seed rc $?"
done

#!/usr/bin/env bash
# Cal-QL's online beta 5 at the grid's seeds 1 and 2 (seed 0 in calql-switch.sh), and their defaults
set -u
L=~/enoto-long; W=$L/wt-reports; PY=/work/main/.venv/bin/python
export ENOTO_DATA_DIR=$L/data XLA_FLAGS=--xla_cpu_multi_thread_eigen=false PYTHONPATH=$W/src
export MALLOC_ARENA_MAX=1 MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=1073741824
P=$L/reports/cpu-baselines/pretrained
for job in "1:hopper-medium-v5-seed1-4607687c617a" "2:hopper-medium-v5-seed2-60cd08d8d871"; do
  seed=${job%%:*}; pre=${job#*:}; out=$L/calql-switch/beta5-seed$seed
  [ -f "$out/checkpoints/online_final.ckpt" ] && continue
  resume=(); [ -f "$out/config.json" ] && resume=(--resume)
  echo "$(date -Is) start beta5 seed $seed"
  taskset -c 1 $PY -m enoto.cli finetune --checkpoint $P/$pre/checkpoints/offline_final.ckpt --out $out --online-steps 8000 \
    --seed $seed --no-progress --set online_eval_interval=1000 online.conservative_weight=5 "${resume[@]}" > $out.log 2>&1
  echo "$(date -Is) end beta5 seed $seed rc $?"
done

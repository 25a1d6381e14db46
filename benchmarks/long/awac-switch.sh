#!/usr/bin/env bash
# Which of AWAC's changed defaults (2150f6d) lowers its 3,000-step pre-training on the cpu
# hopper-medium-v5 data; each run reverts one to its value before, three seeds vmapped, the report
# grid's settings (cpu preset, float32), from the worktree of 5cf403b (the grid's), on core 0
set -u
L=~/enoto-long; W=$L/wt-reports; PY=/work/main/.venv/bin/python
export ENOTO_DATA_DIR=$L/data XLA_FLAGS=--xla_cpu_multi_thread_eigen=false PYTHONPATH=$W/src
export MALLOC_ARENA_MAX=1 MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=1073741824
for v in "default:" "lambda2:awac_lambda=2" "plain:backup=plain" "mean:actor_loss_reduction=mean" \
         "noclip:clip_value_actions=false" "all-before:awac_lambda=2 backup=plain actor_loss_reduction=mean clip_value_actions=false"; do
  name=${v%%:*}; sets=${v#*:}; out=$L/awac-switch/$name
  [ -f "$out/seed2/checkpoints/offline_final.ckpt" ] && continue
  echo "$(date -Is) start $name"
  taskset -c 0 $PY -m enoto.cli run --method awac --dataset hopper-medium-v5 --env Hopper-v5 --preset cpu \
    --offline-steps 3000 --online-steps 0 --seeds 0,1,2 --out $out --no-progress --set compute_dtype=float32 $sets > $out.log 2>&1; rc=$?
  echo "$(date -Is) end $name rc $rc"
done

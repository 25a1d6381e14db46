#!/usr/bin/env bash
# Issue 20: Cal-QL on hopper-medium-v5 stays at 1.8 through its 8,000 online steps at today's
# defaults (the report grid, all three seeds; was 2.4 -> 25.2 before 2150f6d). Which online
# setting keeps it there: one switch at a time back to its value before 2150f6d, fine-tuning the
# grid's own seed-0 pre-training (same config as the grid's fine-tuning but for the switch), one
# seed, from the worktree of 5cf403b, on core $1. Resumable: rerun it.
set -u
CORE=$1
L=~/enoto-long; W=$L/wt-reports; PY=/work/main/.venv/bin/python
export ENOTO_DATA_DIR=$L/data XLA_FLAGS=--xla_cpu_multi_thread_eigen=false PYTHONPATH=$W/src
export MALLOC_ARENA_MAX=1 MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=1073741824
C=$L/reports/cpu-baselines/pretrained/hopper-medium-v5-seed0-74997ef8a1d6/checkpoints/offline_final.ckpt
mkdir -p $L/calql-switch
for v in "default:" "beta5:online.conservative_weight=5" "max:online.backup=max" \
         "alpha-lr:online.temperature_lr=1e-4" "alpha-form:online.temperature_loss_form=alpha" \
         "actor-q:online.actor_q_params=updated" "rtg:online.cql_lower_bound=returns_to_go" \
         "all-before:online.conservative_weight=5 online.backup=max online.temperature_lr=1e-4 online.temperature_loss_form=alpha online.actor_q_params=updated online.cql_lower_bound=returns_to_go"; do
  name=${v%%:*}; sets=${v#*:}; out=$L/calql-switch/$name
  [ -f "$out/checkpoints/online_final.ckpt" ] && continue
  resume=(); [ -f "$out/config.json" ] && resume=(--resume)
  echo "$(date -Is) start $name"
  taskset -c $CORE $PY -m enoto.cli finetune --checkpoint $C --out $out --online-steps 8000 --seed 0 --no-progress \
    --set online_eval_interval=1000 $sets "${resume[@]}" > $out.log 2>&1
  echo "$(date -Is) end $name rc $?"
done

#!/usr/bin/env bash
# Cal-QL on hopper-medium-v5 stays at 1.8 through its 8,000 online steps at the source-following
# defaults (the report grid, all three seeds; was 2.4 -> 25.2 before 2150f6d). Which online
# setting keeps it there: one switch at a time back to its value before 2150f6d, fine-tuning the
# grid's own pre-training of the run's seed (same config as the grid's fine-tuning but for the
# switch), from the worktree of 5cf403b, on core $1; then the switch that frees it (beta 5) at
# seeds 1 and 2. Resumable: rerun it.
set -u
CORE=$1
L=~/enoto-long; W=$L/wt-reports; PY=/work/main/.venv/bin/python
export ENOTO_DATA_DIR=$L/data XLA_FLAGS=--xla_cpu_multi_thread_eigen=false PYTHONPATH=$W/src
export MALLOC_ARENA_MAX=1 MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=1073741824
P=$L/reports/cpu-baselines/pretrained
PRE=(hopper-medium-v5-seed0-74997ef8a1d6 hopper-medium-v5-seed1-4607687c617a hopper-medium-v5-seed2-60cd08d8d871)
mkdir -p $L/calql-switch
for v in "default:0:" "beta5:0:online.conservative_weight=5" "max:0:online.backup=max" \
         "alpha-lr:0:online.temperature_lr=1e-4" "alpha-form:0:online.temperature_loss_form=alpha" \
         "actor-q:0:online.actor_q_params=updated" "rtg:0:online.cql_lower_bound=returns_to_go" \
         "all-before:0:online.conservative_weight=5 online.backup=max online.temperature_lr=1e-4 online.temperature_loss_form=alpha online.actor_q_params=updated online.cql_lower_bound=returns_to_go" \
         "beta5-seed1:1:online.conservative_weight=5" "beta5-seed2:2:online.conservative_weight=5"; do
  IFS=: read -r name seed sets <<< "$v"; out=$L/calql-switch/$name
  [ -f "$out/checkpoints/online_final.ckpt" ] && continue
  resume=(); [ -f "$out/config.json" ] && resume=(--resume)
  echo "$(date -Is) start $name"
  taskset -c $CORE $PY -m enoto.cli finetune --checkpoint $P/${PRE[$seed]}/checkpoints/offline_final.ckpt --out $out \
    --online-steps 8000 --seed $seed --no-progress --set online_eval_interval=1000 $sets "${resume[@]}" > $out.log 2>&1; rc=$?
  echo "$(date -Is) end $name rc $rc"
done

#!/usr/bin/env bash
# Resumable chain of long runs on one core (benchmarks/long/README.md), from the worktree
# $ENOTO_WT (default ~/enoto-long/wt) into ~/enoto-long/:
#   queue-jobs.sh CORE JOB ...   with JOB one of
#     pre:NAME:METHOD:SEED:STEPS[:KEY=VALUE,...]  `enoto pretrain` (cpu preset, bfloat16, evaluations every
#                                                 2,500 steps with 10 episodes) into NAME/seedS/
#     ft:METHOD:PRE:SEED[:KEY=VALUE,...[:NAME]]   `enoto finetune` (30,000 online steps, evaluations every
#                                                 2,000 with 10 episodes) from PRE/seedS's offline_final.ckpt
#                                                 into grid/NAME/seedS/ (NAME: METHOD; required with settings),
#                                                 the settings (no commas inside a value) added to --set with
#                                                 --dataset given; waits until that checkpoint exists
# A finished job (its final checkpoint exists) is skipped; an interrupted one resumes from its last
# evaluation's checkpoint, so rerun the same command after an interruption.
set -u
CORE=$1; shift
W=${ENOTO_WT:-~/enoto-long/wt}
PY=${ENOTO_PY:-/work/main/.venv/bin/python}
L=~/enoto-long
DATA=$L/data/hopper-medium-v5.hdf5
run() {  # OUT CMD...: resume when OUT has a config.json
  local out=$1; shift
  local resume=(); [ -f "$out/config.json" ] && resume=(--resume)
  mkdir -p "$(dirname "$out")"
  PYTHONPATH=$W/src XLA_FLAGS=--xla_cpu_multi_thread_eigen=false taskset -c $CORE \
    $PY -m enoto.cli "$@" --out "$out" --no-progress "${resume[@]}" > "$out.log" 2>&1
}
for job in "$@"; do
  IFS=: read -r kind a b c d e <<< "$job"
  case $kind in
    pre)  # NAME METHOD SEED STEPS [SETS]
      out=$L/$a/seed$c; [ -f "$out/checkpoints/offline_final.ckpt" ] && continue
      extra=(); [ -n "${e:-}" ] && IFS=, read -r -a extra <<< "$e"
      echo "$(date -Is) start $job core $CORE"
      run "$out" pretrain --method "$b" --dataset "$DATA" --env Hopper-v5 --preset cpu --seed "$c" \
        --offline-steps "$d" --set offline_eval_interval=2500 eval_episodes=10 "${extra[@]}"
      rc=$?; echo "$(date -Is) end $job rc $rc" ;;
    ft)  # METHOD PRE SEED [SETS [NAME]]
      [ -n "${d:-}" ] && [ -z "${e:-}" ] && { echo "job $job: settings need a NAME (the plain job's folder is grid/$a)"; exit 2; }
      out=$L/grid/${e:-$a}/seed$c; ckpt=$L/$b/seed$c/checkpoints/offline_final.ckpt
      extra=(); data=(); [ -n "${d:-}" ] && IFS=, read -r -a extra <<< "$d" && data=(--dataset "$DATA")
      [ -f "$out/checkpoints/online_final.ckpt" ] && continue
      until [ -f "$ckpt" ]; do sleep 60; done
      echo "$(date -Is) start $job core $CORE"
      run "$out" finetune --checkpoint "$ckpt" --method "$a" "${data[@]}" \
        --set online_steps=30000 online_eval_interval=2000 eval_episodes=10 "${extra[@]}"
      rc=$?; echo "$(date -Is) end $job rc $rc" ;;
    *) echo "unknown job $job"; exit 2 ;;
  esac
done

#!/usr/bin/env bash
# One-switch branches of a long pre-training from a checkpoint copied aside (benchmarks/long/branch_run.py),
# one after another on one core, from the worktree $ENOTO_WT (default ~/enoto-long/wt) into ~/enoto-long/branch/:
#   queue-branches.sh CORE SRC_RUN CHECKPOINT STEPS NAME:KEY=VALUE,... ...   (NAME: for the unchanged branch)
# A finished branch is skipped; an interrupted one resumes, so rerun the same command after an interruption.
set -u
CORE=$1 SRC=$2 CKPT=$3 STEPS=$4; shift 4
W=${ENOTO_WT:-~/enoto-long/wt}
PY=${ENOTO_PY:-/work/main/.venv/bin/python}
TOOL=$(dirname "$(readlink -f "$0")")/branch_run.py
[ -f "$TOOL" ] || TOOL=/work/main/benchmarks/long/branch_run.py
mkdir -p ~/enoto-long/branch
for item in "$@"; do
  name=${item%%:*}; sets=${item#*:}
  out=~/enoto-long/branch/$name
  [ -f "$out/checkpoints/offline_final.ckpt" ] && continue
  if [ ! -f "$out.cmd" ]; then
    args=(); [ -n "$sets" ] && IFS=, read -r -a args <<< "$sets"
    if ! $PY "$TOOL" "$SRC" "$CKPT" "$out" --offline-steps "$STEPS" ${args[@]:+--set "${args[@]}"} > "$out.cmd.new"; then
      echo "$(date -Is) branch $name: not prepared"; rm -f "$out.cmd.new"; continue
    fi
    tail -1 "$out.cmd.new" > "$out.cmd" && rm "$out.cmd.new"
  fi
  echo "$(date -Is) start branch $name ($sets) core $CORE"
  eval "PYTHONPATH=$W/src XLA_FLAGS=--xla_cpu_multi_thread_eigen=false taskset -c $CORE $PY -m enoto.cli \
    $(cut -d' ' -f4- "$out.cmd")" > "$out.log" 2>&1; rc=$?
  echo "$(date -Is) end branch $name rc $rc"
done

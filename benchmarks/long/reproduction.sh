#!/usr/bin/env bash
# docs/results/cpu-reproduction.yaml again (its page is stale since 1348fd3 stepped α first), both cores
# (--workers 2), resumable: rerun this script after an interruption (the sweep skips finished runs and
# resumes the rest). From the worktree $ENOTO_WT_REPRO (default ~/enoto-long/wt-repro, made with
# `git worktree add ~/enoto-long/wt-repro 7fe8088`) into ~/enoto-long/reports/cpu-reproduction/; the
# datasets as `enoto data make hopper-{medium,medium-replay}-v5 --preset cpu --seed 0` names them, in
# ~/enoto-long/data/ (sha256 6a42c030… and 634a122b…).
set -u
W=${ENOTO_WT_REPRO:-~/enoto-long/wt-repro}
PY=${ENOTO_PY:-/work/main/.venv/bin/python}
L=~/enoto-long
export ENOTO_DATA_DIR=$L/data XLA_FLAGS=--xla_cpu_multi_thread_eigen=false PYTHONPATH=$W/src
mkdir -p "$L/reports"
echo "$(date -Is) start"
"$PY" -m enoto.cli sweep "$W/docs/results/cpu-reproduction.yaml" --out "$L/reports/cpu-reproduction" --workers 2 \
  --no-progress >> "$L/reports/cpu-reproduction.log" 2>&1; rc=$?
echo "$(date -Is) end rc $rc"

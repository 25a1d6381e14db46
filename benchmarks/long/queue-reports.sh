#!/usr/bin/env bash
# The report rows again, at the baselines' source-following defaults (docs/results/cpu-baselines.md
# and cpu-maze.md), resumable, on one core, from the worktree $ENOTO_WT_REPORTS (default
# ~/enoto-long/wt-reports) into ~/enoto-long/reports/:
#   queue-reports.sh CORE STAGE ...   with STAGE one of
#     quick      cpu-baselines.yaml --only IQL,PEX,AWAC (the changed baselines that cost minutes)
#     baselines  the rest of cpu-baselines.yaml (ENOTO, Cal-QL, SAC, Scratch; hours, Cal-QL the most)
#     br         cpu-baselines-br.yaml (BR on medium, about 1 h)
#     maze       cpu-maze.yaml, its two PointMaze datasets made first when missing
#     reproduction  cpu-reproduction.yaml (made before 1348fd3 stepped α first; shares ENOTO, SAC and
#                Scratch with cpu-baselines.yaml, so run into the same folder after `baselines`)
# Rerun the same command after an interruption: each sweep skips its finished runs and resumes the rest.
set -u
CORE=$1; shift
W=${ENOTO_WT_REPORTS:-~/enoto-long/wt-reports}
PY=${ENOTO_PY:-/work/main/.venv/bin/python}
L=~/enoto-long; R=$L/reports
export ENOTO_DATA_DIR=$L/data XLA_FLAGS=--xla_cpu_multi_thread_eigen=false PYTHONPATH=$W/src
# what `import enoto` sets since d329c2d (enoto.machine.allocator), for the older worktree: XLA's per-call
# scratch buffer reused instead of mapped anew each online step (Cal-QL online 2.0x faster, same numbers)
export MALLOC_ARENA_MAX=1 MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=1073741824
mkdir -p "$R"
sweep() {  # OUT FILE [ARGS...]
  local out=$1 file=$2; shift 2
  echo "$(date -Is) start sweep $file $* core $CORE"
  taskset -c "$CORE" "$PY" -m enoto.cli sweep "$W/$file" --out "$R/$out" --no-progress "$@" >> "$R/$out.log" 2>&1; rc=$?
  echo "$(date -Is) end sweep $file $* rc $rc"
}
for stage in "$@"; do
  case $stage in
    quick) sweep cpu-baselines docs/results/cpu-baselines.yaml --only IQL,PEX,AWAC ;;
    baselines) sweep cpu-baselines docs/results/cpu-baselines.yaml ;;
    br) sweep cpu-baselines-br docs/results/cpu-baselines-br.yaml ;;
    maze)
      for name in pointmaze-umaze-v3 pointmaze-medium-v3; do
        [ -f "$L/data/$name.hdf5" ] || taskset -c "$CORE" "$PY" -m enoto.cli data make "$name" --preset cpu \
          --out "$L/data/$name.hdf5" >> "$R/data.log" 2>&1
        sha256sum "$L/data/$name.hdf5" >> "$R/data.log"
      done
      sweep cpu-maze docs/results/cpu-maze.yaml ;;
    reproduction) sweep cpu-baselines docs/results/cpu-reproduction.yaml ;;
    *) echo "unknown stage $stage"; exit 2 ;;
  esac
done

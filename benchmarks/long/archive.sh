#!/usr/bin/env bash
# Keep the long runs' records in the repository (~/enoto-long is not guaranteed to survive):
# archive.sh [ROOT] copies config.json, metrics.jsonl and evaluations.csv of every run folder under ROOT
# (default ~/enoto-long) into docs/results/cpu-long/records/, in the same layout, and the d3rlpy peer's
# evaluations (peer/cql10/seed*.jsonl); checkpoints and the worktrees (wt*) stay behind.
set -eu
ROOT=${1:-$HOME/enoto-long}
DEST=$(cd "$(dirname "$0")/../.." && pwd)/docs/results/cpu-long/records
cd "$ROOT"
find . -path "./wt*" -prune -o -name config.json -print | while read -r cfg; do
  dir=$(dirname "$cfg"); mkdir -p "$DEST/$dir"
  for f in config.json metrics.jsonl evaluations.csv; do [ -f "$dir/$f" ] && cp "$dir/$f" "$DEST/$dir/"; done
done
for f in peer/cql10/seed*.jsonl; do [ -f "$f" ] && mkdir -p "$DEST/peer/cql10" && cp "$f" "$DEST/peer/cql10/"; done
du -sh "$DEST"

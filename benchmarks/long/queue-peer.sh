#!/usr/bin/env bash
# Resumable d3rlpy 2.8.1 CQL-10 runs (the long-parity peer, parity_long.py): queue-peer.sh "SEED:STEPS ..."; rerun after an interruption.
set -u
DATA=~/enoto-long/data/hopper-medium-v5.hdf5
mkdir -p ~/enoto-long/peer/cql10
for item in $1; do
  seed=${item%%:*}; steps=${item##*:}
  echo "$(date -Is) start peer seed $seed steps $steps"
  OMP_NUM_THREADS=1 ~/peer-venv/bin/python ~/enoto-long/peer/d3rlpy_parity_peer.py cql --dataset $DATA --env Hopper-v5 \
    --num-critics 10 --hidden-dims 128,128 --actor-lr 1e-4 --critic-lr 3e-4 --temperature-lr 1e-4 --batch-size 256 \
    --conservative-weight 0.5 --num-samples 10 --steps $steps --eval-interval 2500 --eval-episodes 10 \
    --seed $seed --eval-seed $((10000 + 1000 * seed)) --progress-file ~/enoto-long/peer/cql10/seed$seed.jsonl \
    > ~/enoto-long/peer/cql10/seed$seed.out 2> ~/enoto-long/peer/cql10/seed$seed.err
  rc=$?; echo "$(date -Is) end peer seed $seed rc $rc"
done

#!/usr/bin/env bash
# IQL and Cal-QL at their source-following (PEX / CORL, 2150f6d) defaults against d3rlpy 2.8.1, 3 seeds, 5k offline + 5k online
cd ${ENOTO_WT:-~/enoto-long/wt}
for c in iql-pex calql-corl; do
  PYTHONPATH=src XLA_FLAGS=--xla_cpu_multi_thread_eigen=false /work/main/.venv/bin/python benchmarks/parity_d3rlpy.py \
    --peer-python ~/peer-venv/bin/python --dataset ~/enoto-long/data/hopper-medium-v5.hdf5 --cases $c \
    --online-eval-interval 1000 --out ~/enoto-long/parity-baselines
done

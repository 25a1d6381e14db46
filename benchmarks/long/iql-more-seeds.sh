#!/usr/bin/env bash
# IQL at PEX's settings, 5 more seeds (3-7) on both sides, into the same results.jsonl
cd ~/enoto-long/wt-drop
PYTHONPATH=src XLA_FLAGS=--xla_cpu_multi_thread_eigen=false /work/main/.venv/bin/python benchmarks/parity_d3rlpy.py \
  --peer-python ~/peer-venv/bin/python --dataset ~/enoto-long/data/hopper-medium-v5.hdf5 --cases iql-pex --seeds 3,4,5,6,7 \
  --online-eval-interval 1000 --out ~/enoto-long/parity-baselines

#!/usr/bin/env bash
# AWAC at d3rlpy's settings, 5 more seeds (3-7) on both sides, beside seeds 0-2 of 2026-12-19
cd ~/enoto-long/wt-drop
PYTHONPATH=src XLA_FLAGS=--xla_cpu_multi_thread_eigen=false /work/main/.venv/bin/python benchmarks/parity_d3rlpy.py \
  --peer-python ~/peer-venv/bin/python --dataset ~/enoto-long/data/hopper-medium-v5.hdf5 --cases awac --seeds 3,4,5,6,7 \
  --online-eval-interval 1000 --out ~/enoto-long/parity-awac

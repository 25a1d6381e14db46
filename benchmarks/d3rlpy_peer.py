"""The peer workload: d3rlpy 2.8.1 (PyTorch CPU) SAC / CQL updates at the same sizes as
``enoto bench``, on synthetic data; prints one JSON line with updates_per_sec. With
``--dataset FILE`` it times ``fit`` on a D4RL-layout file instead (d3rlpy's own batch sampling,
logging and evaluation off), counting the steps after the first ``--warmup``.

Run with a Python that has the ``bench`` extra (torch==2.13.0, d3rlpy==2.8.1).
"""

import argparse
import json
import time

import numpy as np


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--algo", choices=["sac-n", "cql-n"], default="sac-n")
    p.add_argument("--num-critics", type=int, default=10)
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--observation-dim", type=int, default=17)
    p.add_argument("--action-dim", type=int, default=6)
    p.add_argument("--hidden-dims", type=int, nargs="+", default=[256, 256, 256])
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    p.add_argument("--dataset", default=None, help="time fit() on this D4RL-layout file")
    p.add_argument("--warmup", type=int, default=3, help="fit() steps left out of the timing")
    a = p.parse_args()

    import d3rlpy
    import torch
    from d3rlpy.dataset import TransitionMiniBatch
    from d3rlpy.models.encoders import VectorEncoderFactory

    torch.manual_seed(0)
    if a.threads:
        torch.set_num_threads(a.threads)
    enc = VectorEncoderFactory(list(a.hidden_dims))
    common = dict(
        batch_size=a.batch_size,
        n_critics=a.num_critics,
        actor_encoder_factory=enc,
        critic_encoder_factory=enc,
        actor_learning_rate=3e-5,
        critic_learning_rate=3e-4,
        temp_learning_rate=1e-4,
    )
    if a.algo == "cql-n":
        cfg = d3rlpy.algos.CQLConfig(conservative_weight=5.0, n_action_samples=10, alpha_learning_rate=0.0, **common)
    else:
        cfg = d3rlpy.algos.SACConfig(**common)
    algo = cfg.create(device="cpu:0")
    if a.dataset:
        return fit_rate(a, algo, d3rlpy, torch)
    algo.create_impl((a.observation_dim,), a.action_dim)
    rng = np.random.default_rng(0)
    n = 100_000
    data = {
        "observations": rng.normal(size=(n, a.observation_dim)).astype(np.float32),
        "actions": rng.uniform(-1, 1, (n, a.action_dim)).astype(np.float32),
        "rewards": rng.normal(size=(n, 1)).astype(np.float32),
        "next_observations": rng.normal(size=(n, a.observation_dim)).astype(np.float32),
        "terminals": (rng.uniform(size=(n, 1)) < 0.01).astype(np.float32),
    }

    def batch():
        idx = rng.integers(0, n, a.batch_size)
        return TransitionMiniBatch(
            observations=data["observations"][idx],
            actions=data["actions"][idx],
            rewards=data["rewards"][idx],
            next_observations=data["next_observations"][idx],
            next_actions=data["actions"][idx],
            terminals=data["terminals"][idx],
            intervals=np.ones((a.batch_size, 1), np.float32),
            transitions=[],
        )

    for _ in range(3):
        algo.update(batch())
    start = time.perf_counter()
    for _ in range(a.steps):
        algo.update(batch())
    elapsed = time.perf_counter() - start
    print(
        json.dumps(
            {
                "peer": f"d3rlpy {d3rlpy.__version__} torch {torch.__version__}",
                "algo": a.algo,
                "num_critics": a.num_critics,
                "steps": a.steps,
                "updates_per_sec": a.steps / elapsed,
                "torch_threads": torch.get_num_threads(),
            }
        )
    )


def fit_rate(a, algo, d3rlpy, torch):
    """Steps per second of ``algo.fit`` on the file, from a per-step callback's clock."""
    import sys
    from pathlib import Path

    from d3rlpy.logging import NoopAdapterFactory

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from d3rlpy_parity_peer import load_d4rl

    stamps = []
    algo.fit(
        load_d4rl(a.dataset),
        n_steps=a.steps,
        n_steps_per_epoch=a.steps,
        save_interval=10**9,
        logger_adapter=NoopAdapterFactory(),
        show_progress=False,
        callback=lambda algo, epoch, step: stamps.append(time.perf_counter()),
    )
    timed = a.steps - a.warmup
    print(
        json.dumps(
            {
                "peer": f"d3rlpy {d3rlpy.__version__} torch {torch.__version__}",
                "algo": a.algo,
                "mode": "fit",
                "num_critics": a.num_critics,
                "steps": timed,
                "updates_per_sec": timed / (stamps[-1] - stamps[a.warmup - 1]),
                "torch_threads": torch.get_num_threads(),
            }
        )
    )


if __name__ == "__main__":
    main()

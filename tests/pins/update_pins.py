"""Pinned float32 outputs of one update per learner on a fixed batch.

The test in ``tests/test_update_pins.py`` recomputes them and compares to the stored file to
float tolerance, so a rewrite of the update's numerics (a matmul layout, a fused kernel, a new
XLA flag) that changes what it computes fails. After an intended change of the definition,
regenerate from the new code and say why in the commit:

    python tests/pins/update_pins.py      # writes tests/pins/update_pins.npz
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import numpy as np

from enoto import bench
from enoto.agents import learner as learners
from enoto.run.methods import build_run_config

PIN_FILE = Path(__file__).with_name("update_pins.npz")
BENCH_ALGOS = ("cql-n", "sac-n", "iql", "lapo-n", "awac")
"""Pinned through ``enoto bench``'s configs (N = 10 for every learner)."""
METHOD_PINS = {
    "calql": "offline",
    "pex-online": "online",
    "br-offline": "offline",
    "br-online": "online",
    "calql-online": "online",
    "lapo-online": "online",
}
"""Pinned with the method's own offline config (its N), or its online config after one offline
update and the switch: the methods' other update paths. ``calql-online`` also z-scores the
observations (CORL's normalisation, with the fixed statistics ``OBS_STATS``); ``lapo-online`` is
LAPO's online update (the official ``finetune`` branch's losses)."""
VARIANT_PINS = {"awac-d3rlpy2": ("awac", dict(policy_distribution="gaussian", backup="soft"))}
"""Pinned through a bench config with options set: d3rlpy 2.8.1's AWAC (the parity cases' form,
AWAC's default until 2026-12-24, whose pins it keeps)."""
ALGOS = BENCH_ALGOS + tuple(METHOD_PINS) + tuple(VARIANT_PINS)
SIZES = dict(num_critics=10, batch_size=64, hidden_dims=(64, 64), compute_dtype="float32")
OBS, ACT, UPDATES = 11, 3, 3
OBS_STATS = dict(
    observation_mean=tuple(0.1 * i for i in range(OBS)), observation_std=tuple(1.0 + 0.05 * i for i in range(OBS))
)
"""The dataset statistics ``calql-online`` normalises with (what ``sacn.prepare`` sets from data)."""


def _configs(algo: str) -> tuple[object, object | None]:
    """The offline config updated first, and the online config the state switches to (or None)."""
    if algo in BENCH_ALGOS:
        return bench.bench_config(algo, **SIZES), None
    if algo in VARIANT_PINS:
        base, options = VARIANT_PINS[algo]
        return dataclasses.replace(bench.bench_config(base, **SIZES), **options), None
    run = build_run_config(
        algo.split("-")[0],
        "Hopper-v5",
        "pins.hdf5",
        preset="smoke",
        overrides={"batch_size": "64", "hidden_dims": "64,64", "compute_dtype": "float32"},
    )
    offline, online = run.offline, run.online
    if algo == "calql-online":
        offline, online = (dataclasses.replace(c, **OBS_STATS) for c in (offline, online))
    return (offline, None) if METHOD_PINS[algo] == "offline" else (offline, online)


def pinned_outputs(algo: str) -> dict[str, np.ndarray]:
    """A fingerprint of every floating-point state leaf (parameters, target parameters, optimiser
    moments) and every metric after ``UPDATES`` float32 updates from seed 0 on one fixed synthetic
    batch (``bench.synthetic_data``, with Balanced Replay's density-ratio samples and Cal-QL's returns-to-go), keyed
    ``algo/path``; an online pin switches the freshly created state at once. (It took one offline
    update first until 2026-12-22: PEX's and BR's switch draw their new network's key from the bits
    of a parameter (``base.key_from``), which one float32 update makes depend on the CPU, so the
    pins written on one machine failed on an AMD EPYC of family 25 whose other pins all held.) The
    fingerprint (``fingerprint``) keeps the stored file small."""
    config, online = _configs(algo)
    learner = learners.learner_for(config)
    state = learner.create(jax.random.PRNGKey(0), OBS, ACT, config)
    batch = bench.learner_batch(SIZES["batch_size"], OBS, ACT, seed=3, other_seed=4)
    update = jax.jit(learner.update, static_argnames="config")
    if online is not None:
        state, config = learner.switch(state, online, "reset"), online
    for i in range(UPDATES):
        state, metrics = update(state, batch, jax.random.PRNGKey(100 + i), config=config)
    leaves = jax.tree_util.tree_flatten_with_path(state)[0]
    out = {
        f"{algo}/{jax.tree_util.keystr(path)}": fingerprint(leaf)
        for path, leaf in leaves
        if np.issubdtype(np.asarray(leaf).dtype, np.floating)
    }
    out.update({f"{algo}/metric/{k}": np.asarray(v) for k, v in metrics.items()})
    return out


def fingerprint(leaf) -> np.ndarray:
    """Mean, std, largest magnitude and the first and last 8 entries of a leaf, float64."""
    flat = np.asarray(leaf, np.float64).ravel()
    return np.concatenate([[flat.mean(), flat.std(), np.abs(flat).max()], flat[:8], flat[-8:]])


if __name__ == "__main__":
    pins = {k: v for algo in ALGOS for k, v in pinned_outputs(algo).items()}
    np.savez_compressed(PIN_FILE, **pins)
    print(f"wrote {len(pins)} arrays to {PIN_FILE}")

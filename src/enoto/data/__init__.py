"""Datasets: loading, name resolution, validation against an environment, and summaries.

``enoto.data.load(path_or_name)`` accepts a path to a D4RL-layout HDF5 file, or the name of a
dataset shipped with enoto or cached under ``ENOTO_DATA_DIR`` (default
``~/.cache/enoto/datasets``), e.g. ``hopper-medium-v5-demo``, or ``minari:<dataset_id>`` for a
Minari dataset on disk (the ``minari`` extra).
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from enoto.data import minari_source
from enoto.data.d4rl import from_arrays, read_hdf5, slice_episodes, write_hdf5
from enoto.data.dataset import TRANSITION_KEYS, Dataset
from enoto.envs import EnvSpec, normalized_score, reference_scores
from enoto.errors import EnotoError

__all__ = ["Dataset", "TRANSITION_KEYS", "load", "resolve", "check_compatible", "summary", "from_arrays",
           "read_hdf5", "write_hdf5", "slice_episodes", "cache_dir", "shipped_dir", "guess_env",
           "env_from_name"]


def guess_env(path: str, dataset: Dataset) -> str | None:
    """The environment a dataset was made on: its metadata's ``env_id`` (enoto's files, Minari's
    spec), else the task its file name starts with (D4RL's names); None if neither says."""
    if "env_id" in dataset.metadata and str(dataset.metadata["env_id"]) not in ("", "None"):
        return str(dataset.metadata["env_id"])
    return env_from_name(path)


MAZE_NAME_PREFIXES = ("antmaze", "pointmaze", "maze2d")
"""Dataset names of maze tasks, whose environment only the file's metadata can name (an
'antmaze-*' file is not an Ant-v5 dataset)."""


def env_from_name(path: str | os.PathLike) -> str | None:
    """The Gymnasium task a D4RL-style file name starts with ('hopper-medium-v5.hdf5' ->
    Hopper-v5); None for other names and for mazes."""
    from enoto.envs import TASKS

    stem = Path(path).name.lower()
    if stem.startswith(MAZE_NAME_PREFIXES):
        return None
    for task, env_id in sorted(TASKS.items(), key=lambda t: -len(t[0])):
        if stem.startswith(task):
            return env_id
    return None


def cache_dir() -> Path:
    return Path(os.environ.get("ENOTO_DATA_DIR", Path.home() / ".cache" / "enoto" / "datasets"))


def shipped_dir() -> Path:
    return Path(str(resources.files("enoto") / "assets"))


def resolve(path_or_name: str | os.PathLike) -> Path:
    """The file a ``--dataset`` argument means: an existing path, else a cached or shipped name."""
    p = Path(path_or_name)
    if p.exists():
        if p.is_dir():
            raise EnotoError(f"dataset '{p}' is a directory; expected a D4RL-layout .hdf5 file")
        return p
    name = str(path_or_name)
    if os.sep not in name and not name.endswith((".hdf5", ".h5")):
        for folder in (cache_dir(), shipped_dir()):
            candidate = folder / f"{name}.hdf5"
            if candidate.exists():
                return candidate
        raise EnotoError(
            f"dataset '{name}' not found: no such file, nor a cached or shipped dataset of that name "
            f"(looked in {cache_dir()} and {shipped_dir()}); make it with `enoto data make {name}`"
        )
    raise EnotoError(f"dataset file '{name}' not found; expected a path to a D4RL-layout .hdf5 file or a dataset name")


def load(path_or_name: str | os.PathLike, max_episode_steps: int = 1000) -> Dataset:
    """Load a dataset (see the module docstring); ``minari:<dataset_id>`` reads a Minari dataset.
    Raises :class:`EnotoError` on bad input."""
    if str(path_or_name).startswith(minari_source.PREFIX):
        return minari_source.load_minari(str(path_or_name)[len(minari_source.PREFIX):])
    return read_hdf5(resolve(path_or_name), max_episode_steps=max_episode_steps)


def check_compatible(dataset: Dataset, spec: EnvSpec, tolerance: float = 1e-4) -> None:
    """Raise :class:`EnotoError` when the dataset's dimensions or action range do not fit the env."""
    if dataset.observation_dim != spec.observation_dim:
        raise EnotoError(
            f"{dataset.source}: key 'observations' has dimension {dataset.observation_dim}, "
            f"expected {spec.observation_dim} for {spec.env_id}"
        )
    if dataset.action_dim != spec.action_dim:
        raise EnotoError(
            f"{dataset.source}: key 'actions' has dimension {dataset.action_dim}, expected {spec.action_dim} for {spec.env_id}"
        )
    low, high = dataset.actions.min(axis=0), dataset.actions.max(axis=0)
    if np.any(low < spec.action_low - tolerance) or np.any(high > spec.action_high + tolerance):
        raise EnotoError(
            f"{dataset.source}: key 'actions' ranges over [{low.min():.3g}, {high.max():.3g}], expected values inside "
            f"{spec.env_id}'s action space [{spec.action_low.min():.3g}, {spec.action_high.max():.3g}]"
        )


def summary(dataset: Dataset, env_id: str | None = None) -> dict[str, Any]:
    """The dataset card as a JSON-ready dict."""
    returns = dataset.episode_returns
    env_id = env_id or str(dataset.metadata.get("env_id", dataset.metadata.get("task", "")))
    card: dict[str, Any] = {
        "env_id": env_id or None,
        "source": dataset.source,
        "transitions": len(dataset),
        "episodes": dataset.num_episodes,
        "observation_dim": dataset.observation_dim,
        "action_dim": dataset.action_dim,
        "terminals": int(dataset.terminals.sum()),
        "timeouts": int(dataset.timeouts.sum()),
        "return_mean": float(returns.mean()),
        "return_std": float(returns.std()),
        "return_min": float(returns.min()),
        "return_max": float(returns.max()),
        "length_mean": float(dataset.episode_lengths.mean()),
        "length_min": int(dataset.episode_lengths.min()),
        "length_max": int(dataset.episode_lengths.max()),
        "action_min": float(dataset.actions.min()),
        "action_max": float(dataset.actions.max()),
    }
    ref = reference_scores(env_id, dataset.metadata) if env_id else None
    if ref is not None:
        for stat in ("mean", "min", "max"):
            card[f"normalized_return_{stat}"] = float(normalized_score(env_id, float(getattr(returns, stat)()), dataset.metadata))
        card["reference"] = ref[2]
    card["metadata"] = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in dataset.metadata.items()}
    return card

"""Datasets: loading, name resolution, validation against an environment, and summaries.

``enoto.data.load(path_or_name)`` accepts a path to a D4RL-layout HDF5 file, or the name of a
dataset shipped with enoto or cached under ``ENOTO_DATA_DIR`` (default
``~/.cache/enoto/datasets``), e.g. ``hopper-medium-v5-demo``, or ``d4rl:<name>`` for D4RL's own file (downloaded once,
:mod:`enoto.data.download`), or ``minari:<dataset_id>`` for a Minari dataset (downloaded by
minari when not on disk; the ``minari`` extra).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from enoto.data import download, minari_source
from enoto.data.d4rl import from_arrays, read_hdf5, slice_episodes, write_hdf5
from enoto.data.dataset import TRANSITION_KEYS, Dataset
from enoto.data.paths import (
    FULL_SIZE_PRESET,
    SMALLER_PRESETS,
    cache_dir,
    output_path,
    preset_name,
    refuse_existing,
    shipped_dir,
)
from enoto.envs import EnvSpec, normalized_score, reference_scores
from enoto.errors import EnotoError, did_you_mean

__all__ = [
    "Dataset",
    "TRANSITION_KEYS",
    "load",
    "resolve",
    "check_compatible",
    "summary",
    "from_arrays",
    "read_hdf5",
    "write_hdf5",
    "slice_episodes",
    "cache_dir",
    "shipped_dir",
    "guess_env",
    "env_from_name",
    "preset_name",
    "output_path",
    "refuse_existing",
    "listing",
]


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

    stem = Path(str(path).removeprefix(download.D4RL_PREFIX)).name.lower()
    if stem.startswith(MAZE_NAME_PREFIXES):
        return None
    for task, env_id in sorted(TASKS.items(), key=lambda t: -len(t[0])):
        if stem.startswith(task):
            return env_id
    return None


def resolve(path_or_name: str | os.PathLike) -> Path:
    """The file a ``--dataset`` argument means: an existing path, else a cached or shipped name,
    else (``d4rl:NAME``) D4RL's file, downloaded into the cache the first time."""
    if str(path_or_name).startswith(download.D4RL_PREFIX):
        return download.d4rl_path(str(path_or_name)[len(download.D4RL_PREFIX) :])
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
                if folder == cache_dir() and not name.endswith(tuple(f"-{p}" for p in SMALLER_PRESETS)):
                    _note_smaller_preset(name, candidate)
                return candidate
        raise EnotoError(
            f"dataset '{name}' not found: no such file, nor a cached or shipped dataset of that name "
            f"(looked in {cache_dir()} and {shipped_dir()}); {_how_to_get(name)}"
        )
    raise EnotoError(f"dataset file '{name}' not found; expected a path to a D4RL-layout .hdf5 file or a dataset name")


def _how_to_get(name: str) -> str:
    """The command that makes or fetches a dataset name that resolves to nothing."""
    if name in download.d4rl_urls():
        return f"D4RL's own file is `--dataset {download.D4RL_PREFIX}{name}` (downloaded once into the cache)"
    made = sorted(p.stem for p in cache_dir().glob(f"{name}-*.hdf5")) if cache_dir().exists() else []
    if made:
        return (
            f"the cache holds {', '.join(made)} (a smaller preset's file); name it, or make this one with "
            f"`enoto data make {name} --preset {FULL_SIZE_PRESET}`"
        )
    base, preset = name, FULL_SIZE_PRESET
    for smaller in SMALLER_PRESETS:
        if name.endswith(f"-{smaller}"):
            base, preset = name[: -len(smaller) - 1], smaller
    if base in makeable_names():
        return f"make it with `enoto data make {base} --preset {preset}`"
    known = [
        *makeable_names(),
        *(f"{n}-{p}" for n in makeable_names() for p in SMALLER_PRESETS),
        *(r["name"] for r in listing()),
    ]
    hint = did_you_mean(name, known).removeprefix("; ")
    return hint or "`enoto data list` shows the datasets there are; `enoto data make --help` the names it makes"


def makeable_names() -> list[str]:
    """The names ``enoto data make`` generates."""
    from enoto.choices import DATASET_KINDS, MAZE_DATASETS
    from enoto.envs import TASKS

    return [f"{task}-{kind}-v5" for task in TASKS for kind in DATASET_KINDS] + list(MAZE_DATASETS)


def _note_smaller_preset(name: str, path: Path) -> None:
    """A bare name whose cached file was made at a smaller preset (by an earlier enoto, which named
    every preset's file alike, or with ``--out``): loaded as asked, with one line saying what it is."""
    import sys

    import h5py

    try:
        with h5py.File(path, "r") as f:
            preset = f["metadata/preset"][()] if "metadata/preset" in f else None
            size = int(f["rewards"].shape[0]) if "rewards" in f else 0
    except (OSError, KeyError):
        return  # an unreadable file is refused by the reader, with its own message
    preset = preset.decode() if isinstance(preset, bytes) else preset
    if preset and preset != FULL_SIZE_PRESET:
        print(
            f"enoto: note: dataset '{name}' is {path}, made with --preset {preset} ({size:,} transitions), not the "
            f"full-size file the bare name means; `enoto data make` names such a file {preset_name(name, preset)}",
            file=sys.stderr,
        )


def load(path_or_name: str | os.PathLike, max_episode_steps: int = 1000) -> Dataset:
    """Load a dataset (see the module docstring); ``minari:<dataset_id>`` reads a Minari dataset.
    Raises :class:`EnotoError` on bad input."""
    if str(path_or_name).startswith(minari_source.PREFIX):
        return minari_source.load_minari(str(path_or_name)[len(minari_source.PREFIX) :])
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
            f"{dataset.source}: key 'actions' has dimension {dataset.action_dim}, "
            f"expected {spec.action_dim} for {spec.env_id}"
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
            score = normalized_score(env_id, float(getattr(returns, stat)()), dataset.metadata)
            assert score is not None  # the task has reference scores (ref)
            card[f"normalized_return_{stat}"] = float(score)
        card["reference"] = ref[2]
    card["metadata"] = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in dataset.metadata.items()}
    return card


def listing() -> list[dict[str, Any]]:
    """One row per dataset file shipped with enoto or cached in :func:`cache_dir` (D4RL's
    downloads under ``d4rl/`` included): where it is, its name, the preset that made it,
    transitions, episodes and mean normalised episode return (None where no reference is known)."""
    rows = []
    for label, folder in (("shipped", shipped_dir()), ("cached", cache_dir()), ("d4rl", cache_dir() / "d4rl")):
        for path in sorted(Path(folder).glob("*.hdf5")) if Path(folder).is_dir() else []:
            rows.append(
                {
                    "where": label,
                    "name": (f"d4rl:{path.stem}" if label == "d4rl" else path.stem),
                    "path": str(path),
                    **_file_card(path),
                }
            )
    return rows


def _file_card(path: Path) -> dict[str, Any]:
    """Preset, transitions, episodes and mean normalised return of a D4RL-layout file, read from
    its per-step flags and rewards only (a listing does not load observations)."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            rewards = np.asarray(f["rewards"][()], np.float64).reshape(-1)
            ends = np.asarray(f["terminals"][()]).reshape(-1) > 0.5
            if "timeouts" in f:
                ends |= np.asarray(f["timeouts"][()]).reshape(-1) > 0.5
            meta = {k: f[f"metadata/{k}"][()] for k in ("preset", "env_id", "sliced_from") if f"metadata/{k}" in f}
    except (OSError, KeyError) as e:
        return {
            "preset": None,
            "transitions": None,
            "episodes": None,
            "score": None,
            "error": f"{e.__class__.__name__}: {e}",
        }
    meta = {k: v.decode() if isinstance(v, bytes) else v for k, v in meta.items()}
    ends[-1] = True
    episode_returns = np.add.reduceat(rewards, np.concatenate([[0], np.flatnonzero(ends[:-1]) + 1]))
    env_id = str(meta.get("env_id") or "") or env_from_name(path)
    score = normalized_score(env_id, float(episode_returns.mean())) if env_id else None
    preset = meta.get("preset")
    if preset and meta.get("sliced_from"):
        preset = f"{preset}/slice"  # a slice of that preset's file, not the file itself
    return {
        "preset": preset,
        "transitions": int(rewards.size),
        "episodes": int(ends.sum()),
        "score": None if score is None else round(float(score), 1),
    }

"""D4RL HDF5 files: reading any D4RL-layout file (docs/algorithms.md, "Datasets") and writing enoto's own datasets in
the same layout, so that anything that reads D4RL reads ours.

Semantics (as d4rl's ``qlearning_dataset``, made exact where the file allows):
- Rows are time steps in file order; an episode ends at a terminal, at a timeout, or at the
  end of the file.
- With ``next_observations`` in the file, every row is a transition and a timeout row keeps
  its true successor with d = 0 (it bootstraps).
- Without it (AntMaze, v0 files), s' = observations[i + 1] within an episode; the timeout row
  and the file's last row have no successor and are dropped. A terminal row keeps s' = s as a
  placeholder: d = 1 masks it out of the target, and no row of the next episode leaks in.
- Files without ``timeouts`` (v0) get one every ``max_episode_steps`` steps of an episode, as
  d4rl does with the environment's time limit.
- float64 arrays (medium-replay) become float32; rewards and terminals shaped (N, 1) become (N,).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from enoto.data.dataset import Dataset
from enoto.errors import DATA_GO_ON, EnotoError, write_or_explain

REQUIRED_KEYS = ("observations", "actions", "rewards", "terminals")


def read_hdf5(path: str | os.PathLike, max_episode_steps: int = 1000) -> Dataset:
    """Load a D4RL-layout HDF5 file. Raises :class:`EnotoError` naming the file and the key."""
    path = str(path)
    try:
        f = h5py.File(path, "r")
    except (OSError, ValueError) as e:
        raise EnotoError(f"{path}: cannot read as an HDF5 dataset ({e.__class__.__name__}: {e})") from None
    with f:
        for key in REQUIRED_KEYS:
            if key not in f or not isinstance(f[key], h5py.Dataset):
                raise EnotoError(f"{path}: missing key '{key}'; a D4RL-layout file needs {', '.join(REQUIRED_KEYS)}")
        raw = {k: np.asarray(f[k][()]) for k in (*REQUIRED_KEYS, "timeouts", "next_observations") if k in f}
        metadata = _read_metadata(f)
    return from_arrays(raw, metadata=metadata, source=path, max_episode_steps=max_episode_steps)


def _check_finite(source: str, n: int, **arrays: np.ndarray | None) -> None:
    """Refuse, in one line naming the key and the first row, arrays with NaN or infinite values."""
    for key, arr in arrays.items():
        if arr is not None and not np.all(np.isfinite(arr)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(arr.reshape(n, -1)), axis=1))[0])
            raise EnotoError(
                f"{source}: key '{key}' holds NaN or infinite values (first at row {bad}); expected finite numbers"
            )


def from_arrays(
    raw: dict[str, np.ndarray], metadata: dict | None = None, source: str = "<arrays>", max_episode_steps: int = 1000
) -> Dataset:
    """Build a :class:`Dataset` from D4RL-style per-step arrays (see the module docstring)."""
    obs = _as_2d(raw["observations"], "observations", source)
    actions = _as_2d(raw["actions"], "actions", source)
    n = obs.shape[0]
    rewards = _as_1d(raw["rewards"], "rewards", n, source)
    terminals = _as_1d(raw["terminals"], "terminals", n, source) > 0.5
    if actions.shape[0] != n:
        raise EnotoError(f"{source}: key 'actions' has {actions.shape[0]} rows, expected {n} like 'observations'")
    if "timeouts" in raw:
        timeouts = _as_1d(raw["timeouts"], "timeouts", n, source) > 0.5
    else:
        timeouts = _infer_timeouts(terminals, max_episode_steps)
    timeouts &= ~terminals
    next_obs = None
    if "next_observations" in raw:
        next_obs = _as_2d(raw["next_observations"], "next_observations", source)
        if next_obs.shape != obs.shape:
            raise EnotoError(f"{source}: key 'next_observations' has shape {next_obs.shape}, expected {obs.shape}")
    _check_finite(source, n, observations=obs, actions=actions, rewards=rewards, next_observations=next_obs)
    if n == 0:
        raise EnotoError(f"{source}: the dataset is empty; expected at least one transition")

    ends = terminals | timeouts
    ends[-1] = True
    episode_of_row = np.concatenate([[0], np.cumsum(ends[:-1])]).astype(np.int64)  # (n,)
    episode_returns = np.bincount(episode_of_row, weights=rewards.astype(np.float64))
    episode_lengths = np.bincount(episode_of_row).astype(np.int64)

    if next_obs is not None:
        keep = np.ones(n, bool)
    else:
        has_successor = np.zeros(n, bool)
        has_successor[:-1] = ~ends[:-1]  # the next row continues this episode
        keep = terminals | has_successor
        next_obs = np.empty_like(obs)
        next_obs[:-1] = obs[1:]
        next_obs[terminals] = obs[terminals]  # placeholder, masked by d = 1
    if not keep.any():
        raise EnotoError(
            f"{source}: no row has a successor state; expected 'next_observations' or episodes longer than one step"
        )
    return Dataset(
        observations=obs[keep],
        actions=actions[keep],
        rewards=rewards[keep],
        next_observations=next_obs[keep],
        terminals=terminals[keep].astype(np.float32),
        timeouts=timeouts[keep],
        episode_ids=episode_of_row[keep],
        episode_returns=episode_returns,
        episode_lengths=episode_lengths,
        metadata=dict(metadata or {}),
        source=source,
    )


def write_hdf5(path: str | os.PathLike, arrays: dict[str, np.ndarray], metadata: dict[str, Any]) -> None:
    """Write per-step arrays in the D4RL layout (float32; ``infos/*`` from keys ``infos/...``)
    plus ``metadata/*``, atomically: a temporary file renamed at the end."""
    write_or_explain(path, lambda tmp: _write_layout(tmp, arrays, metadata), DATA_GO_ON)


def _write_layout(path: Path, arrays: dict[str, np.ndarray], metadata: dict[str, Any]) -> None:
    with h5py.File(path, "w") as f:
        for key, value in arrays.items():
            value = np.asarray(value)
            if value.dtype == np.float64:
                value = value.astype(np.float32)
            f.create_dataset(key, data=value, compression="gzip", compression_opts=4, shuffle=True)
        for key, value in metadata.items():
            f[f"metadata/{key}"] = json.dumps(value) if isinstance(value, (dict, list)) else value


def _read_metadata(f: h5py.File) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if "metadata" in f and isinstance(f["metadata"], h5py.Group):
        for key, item in f["metadata"].items():
            if isinstance(item, h5py.Dataset):
                value = item[()]
                if isinstance(value, bytes):
                    value = value.decode()
                    if value[:1] in "[{":
                        try:
                            value = json.loads(value)
                        except json.JSONDecodeError:
                            pass
                elif isinstance(value, np.generic):
                    value = value.item()
                out[key] = value
    for key, value in f.attrs.items():  # some writers put the metadata in root attributes
        out.setdefault(key, value.item() if isinstance(value, np.generic) else value)
    return out


def _as_2d(arr: np.ndarray, key: str, source: str) -> np.ndarray:
    if arr.ndim != 2:
        raise EnotoError(f"{source}: key '{key}' has shape {arr.shape}, expected (transitions, dim)")
    return np.ascontiguousarray(arr, dtype=np.float32)


def _as_1d(arr: np.ndarray, key: str, n: int, source: str) -> np.ndarray:
    if arr.ndim == 2 and arr.shape[1] == 1:
        arr = arr[:, 0]
    if arr.shape != (n,):
        raise EnotoError(
            f"{source}: key '{key}' has shape {arr.shape}, expected ({n},) or ({n}, 1) like 'observations'"
        )
    return np.asarray(arr, dtype=np.float32)


def _infer_timeouts(terminals: np.ndarray, max_episode_steps: int) -> np.ndarray:
    timeouts = np.zeros_like(terminals)
    step = 0
    for i, term in enumerate(terminals):
        step += 1
        if term:
            step = 0
        elif step == max_episode_steps:
            timeouts[i] = True
            step = 0
    return timeouts


def slice_episodes(source: str | os.PathLike, out: str | os.PathLike, transitions: int) -> int:
    """Write the first whole episodes of a D4RL-layout file, at most ``transitions`` steps, to
    ``out`` in the same layout (every per-step key, ``infos/*`` included), with the source's
    metadata plus ``sliced_from`` and ``slice_transitions``. Returns the steps written.

    An episode ends at a terminal or a timeout; a file's unfinished last episode counts as one.
    """
    with h5py.File(source, "r") as f:
        missing = [k for k in ("rewards", "terminals", "timeouts") if k not in f]
        if missing:
            raise EnotoError(f"'{source}': no key '{missing[0]}'; slicing needs a D4RL v1/v2 layout with timeouts")
        ends = (
            np.flatnonzero(
                np.asarray(f["terminals"]).reshape(-1).astype(bool) | np.asarray(f["timeouts"]).reshape(-1).astype(bool)
            )
            + 1
        )
        ends = np.union1d(ends, [f["rewards"].shape[0]])  # the file's last episode ends with it
        n = int(ends[ends <= transitions].max()) if np.any(ends <= transitions) else 0
        if n == 0:
            raise EnotoError(f"'{source}': its first episode is longer than {transitions} steps; ask for more")
        arrays: dict[str, np.ndarray] = {}
        f.visititems(
            lambda key, item: (
                arrays.__setitem__(key, np.asarray(item[:n]))
                if isinstance(item, h5py.Dataset)
                and not key.startswith("metadata/")
                and item.shape
                and item.shape[0] == f["rewards"].shape[0]
                else None
            )
        )
        metadata = _read_metadata(f)
    for key in ("mean_return", "mean_normalized_return"):  # the whole file's, not the slice's
        metadata.pop(key, None)
    metadata.update(sliced_from=Path(source).name, slice_transitions=n)
    write_hdf5(out, arrays, metadata)
    return n

"""Minari datasets (``--dataset minari:<dataset_id>``), read through the ``minari`` package (the
optional ``minari`` extra): from disk, or downloaded first with minari's own
``download_dataset`` when the dataset is not there (no network call for a local dataset).

Each episode holds T + 1 observations and T actions, rewards, terminations and truncations.
Terminations map to ``terminals``; truncations, and the last step of an episode that has
neither (a cut recording), map to ``timeouts`` and bootstrap. Dict observations are flattened:
goal-conditioned ones (AntMaze: ``observation``, ``achieved_goal``, ``desired_goal``) the way
D4RL's AntMaze observation is, the ant's (x, y) followed by the rest, without the goal; other
dicts by concatenating their entries in key order. ``ref_min_score``/``ref_max_score`` from the
dataset's metadata become the normalisation reference. The dataset's ``eval_env_spec`` (when it
names the dataset's own environment) becomes ``eval_env_kwargs``, the task enoto evaluates and
fine-tunes on (:func:`enoto.envs.task_kwargs`): for D4RL's mazes, the maze map with its fixed
goal cell, against which the rewards and terminals are relabelled (D4RL's convention; Minari
records them against each segment's own goal, which the flattened observation leaves out).
"""

from __future__ import annotations

import json
import os
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

from enoto.data.d4rl import from_arrays
from enoto.data.dataset import Dataset
from enoto.errors import EnotoError

PREFIX = "minari:"


def datasets_root() -> str:
    return os.environ.get("MINARI_DATASETS_PATH", os.path.join(os.path.expanduser("~"), ".minari", "datasets"))


def flatten_observation(obs: Any) -> np.ndarray:
    """(T, d) float32 from an array or a dict of arrays (see the module docstring)."""
    if isinstance(obs, dict):
        if {"observation", "achieved_goal"} <= set(obs):
            from enoto.envs import flatten_goal_observation

            return flatten_goal_observation({k: np.asarray(v) for k, v in obs.items()}).astype(np.float32)
        parts = [flatten_observation(obs[k]) for k in sorted(obs)]
        return np.concatenate([p.reshape(p.shape[0], -1) for p in parts], axis=-1)
    return np.asarray(obs, np.float32)


def is_local(dataset_id: str) -> bool:
    """Whether the dataset's folder exists under :func:`datasets_root` (an id without its
    version counts when some version is there)."""
    folder = Path(datasets_root(), *dataset_id.split("/"))
    return folder.exists() or (folder.parent.is_dir() and any(folder.parent.glob(f"{folder.name}-v*")))


MINARI_ID = re.compile(r"([\w.-]+/)*[\w.-]+-v\d+")
"""A Minari dataset id: optional namespaces, then a name ending in its version (``D4RL/door/human-v2``)."""


def download(minari, dataset_id: str) -> None:
    """Minari's own download of a dataset that is not on disk; an id without a version, a missing
    download package, no network or an id the server does not know: one line saying which."""
    if not MINARI_ID.fullmatch(dataset_id):
        raise EnotoError(
            f"'minari:{dataset_id}' is not a Minari dataset id: one ends with its version, e.g. "
            "minari:D4RL/door/human-v2 (`minari list remote` lists them)"
        )
    print(f"enoto: minari:{dataset_id} is not under {datasets_root()}; downloading it with minari", file=sys.stderr)
    try:
        minari.download_dataset(dataset_id)
    except ImportError as e:  # minari's remote storage needs huggingface_hub (minari[hf])
        raise EnotoError(
            f"minari cannot download without {e.name or 'its download extra'}: "
            "pip install 'enoto[minari]' (it brings minari[hf])"
        ) from None
    except Exception as e:  # requests' connection errors, minari's ValueError for unknown ids, ...
        first = str(e).splitlines()[0] if str(e) else ""
        answered = getattr(getattr(e, "response", None), "status_code", None) or getattr(e, "code", None)
        offline = not answered and (  # an HTTP status is the server's answer (requests', urllib's errors)
            isinstance(e, (ConnectionError, OSError, TimeoutError)) or "connect" in type(e).__name__.lower()
        )
        cause = "no network reached the dataset server" if offline else "the server does not give it"
        raise EnotoError(
            f"dataset 'minari:{dataset_id}' is not on disk under {datasets_root()} and minari could not "
            f"download it: {cause} ({e.__class__.__name__}: {first}); copy the dataset folder there "
            "or set MINARI_DATASETS_PATH"
        ) from None


def load_minari(dataset_id: str) -> Dataset:
    source = PREFIX + dataset_id
    try:
        import minari
    except ImportError:
        raise EnotoError(f"dataset '{source}' needs the minari extra: pip install 'enoto[minari]'") from None
    if not is_local(dataset_id):
        download(minari, dataset_id)
    try:
        ds = minari.load_dataset(dataset_id, download=False)
    except Exception as e:  # minari raises several types for a missing or malformed dataset
        raise EnotoError(
            f"dataset '{source}' not found or unreadable under {datasets_root()} "
            f"({e.__class__.__name__}: {str(e).splitlines()[0] if str(e) else ''}); "
            "expected <root>/<namespace>/<name>-v<k>/data/main_data.hdf5"
        ) from None
    rows: dict[str, list[np.ndarray]] = {
        k: [] for k in ("observations", "actions", "rewards", "next_observations", "terminals", "timeouts")
    }
    for episode in ds.iterate_episodes():
        obs = flatten_observation(episode.observations)  # (T + 1, d)
        steps = len(episode.actions)
        term = np.asarray(episode.terminations, bool).reshape(steps)
        trunc = np.asarray(episode.truncations, bool).reshape(steps)
        trunc[-1] |= not term[-1]
        rows["observations"].append(obs[:-1])
        rows["next_observations"].append(obs[1:])
        rows["actions"].append(np.asarray(episode.actions, np.float32).reshape(steps, -1))
        rows["rewards"].append(np.asarray(episode.rewards, np.float32).reshape(steps))
        rows["terminals"].append(term)
        rows["timeouts"].append(trunc & ~term)
    if not rows["rewards"]:
        raise EnotoError(f"dataset '{source}' holds no episodes")
    metadata = _metadata(ds)
    arrays = {k: np.concatenate(v) for k, v in rows.items()}
    _relabel_to_evaluation_goal(arrays, metadata)
    return from_arrays(arrays, metadata=metadata, source=source)


def _relabel_to_evaluation_goal(arrays: dict[str, np.ndarray], metadata: dict[str, Any]) -> None:
    """A maze dataset whose evaluation task has a fixed goal cell: rewards and terminals are
    relabelled against it (r = 1 and terminal where the next (x, y) is within 0.45 of a goal
    cell's centre), D4RL's convention for AntMaze and maze2d. Minari records goal-conditioned
    rewards, against the goal drawn for each segment, which the flattened observation leaves
    out; the task enoto evaluates and fine-tunes on is the fixed goal's."""
    from enoto.envs import MAZE_SUCCESS_DISTANCE, goal_positions, task_kwargs

    env_id = str(metadata.get("env_id") or "")
    goals = goal_positions(env_id, task_kwargs(metadata)) if env_id else None
    if goals is None:
        return
    xy = arrays["next_observations"][:, None, :2].astype(np.float64)  # (T, 1, 2): achieved_goal first
    reached = (np.linalg.norm(xy - goals[None], axis=-1) <= MAZE_SUCCESS_DISTANCE).any(axis=1)
    ends = arrays["terminals"] | arrays["timeouts"]  # the recorded episodes' ends stay ends (then timeouts)
    arrays["rewards"] = reached.astype(np.float32)
    arrays["terminals"] = reached
    arrays["timeouts"] = ends & ~reached
    metadata["rewards_relabelled_to"] = [[float(x) for x in g] for g in goals]


def _metadata(ds) -> dict[str, Any]:
    raw = dict(getattr(ds.storage, "metadata", {}) or {})
    meta: dict[str, Any] = {"minari_dataset_id": raw.get("dataset_id", "")}
    for key in ("ref_min_score", "ref_max_score"):
        if raw.get(key) is not None:
            meta[key] = float(raw[key])
    spec, eval_spec = _spec(raw.get("env_spec")), _spec(raw.get("eval_env_spec"))
    if spec.get("id"):
        meta["env_id"] = spec["id"]
    if eval_spec.get("id") and eval_spec["id"] == meta.get("env_id"):  # another id would be another task: not ours
        kwargs = dict(eval_spec.get("kwargs") or {})
        if eval_spec.get("max_episode_steps"):
            kwargs["max_episode_steps"] = int(eval_spec["max_episode_steps"])
        meta["eval_env_kwargs"] = kwargs
    return meta


def _spec(value: Any) -> dict[str, Any]:
    """A gymnasium EnvSpec as Minari stores it (a JSON string) -> dict; {} when absent or unreadable."""
    if isinstance(value, str):
        try:
            value = json.loads(value)
        except json.JSONDecodeError:
            return {}
    return value if isinstance(value, dict) else {}

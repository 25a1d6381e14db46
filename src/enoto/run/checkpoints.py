"""Checkpoints: the whole agent (actor, critics, target critics, temperature, optimiser states,
step) plus the config that built it, in one msgpack file. Round trips are bit-exact."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any

import flax.serialization
import jax
import msgpack
import numpy as np

from enoto.agents import learner as learners
from enoto.errors import EnotoError, write_or_explain
from enoto.run import migration

FORMAT = migration.CHECKPOINT_FORMAT


def save(path: str | os.PathLike, state: Any, config: Any, extra: dict[str, Any] | None = None) -> Path:
    """Write atomically (temporary file, then rename), so a crash never leaves half a checkpoint."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        "format": FORMAT,
        "learner": learners.learner_for(config).name,
        "config": dataclasses.asdict(config),
        "observation_dim": state.observation_dim,
        "action_dim": state.action_dim,
        "extra": extra or {},
    }
    payload = {"meta": json.dumps(meta), "agent": flax.serialization.to_state_dict(jax.device_get(state))}
    data = flax.serialization.msgpack_serialize(payload)
    write_or_explain(path, lambda tmp: tmp.write_bytes(data))
    return path


def read_meta(path: str | os.PathLike) -> dict[str, Any]:
    return _read(path)[0]


def load(path: str | os.PathLike, config: Any = None) -> tuple[Any, Any, dict[str, Any]]:
    """(state, config, meta) of a checkpoint written by :func:`save`.

    ``config``: build the state's static parts (its optimisers, whose learning rates are not
    saved) from this learner config instead of the one stored with the checkpoint, as a resumed
    run does with its own; it must give the stored networks' shapes. Returned as ``config``."""
    meta, agent = _read(path)
    stored = learners.config_from_dict(meta["config"], source=str(path), learner=meta["learner"])
    if config is not None and learners.learner_for(config).name != learners.learner_for(stored).name:
        raise EnotoError(
            f"checkpoint '{path}' holds the {learners.learner_for(stored).name} learner, "
            f"not {learners.learner_for(config).name}"
        )
    config = stored if config is None else config
    template = learners.learner_for(config).create(
        jax.random.PRNGKey(0), meta["observation_dim"], meta["action_dim"], config
    )
    try:
        state = flax.serialization.from_state_dict(template, agent)
    except ValueError as e:
        raise EnotoError(f"checkpoint '{path}' does not fit the given learner config ({e})") from None
    if config is not stored and not _same_shapes(state, template):
        raise EnotoError(f"checkpoint '{path}' holds networks of other shapes than the given learner config's")
    return state, config, meta


def _same_shapes(a: Any, b: Any) -> bool:
    structure = jax.tree_util.tree_structure(a)  # PyTreeDef: jaxlib's compiled type, without a stub
    return structure == jax.tree_util.tree_structure(b) and all(  # type: ignore[operator]
        np.shape(x) == np.shape(y) for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b))
    )


def _read(path: str | os.PathLike) -> tuple[dict[str, Any], Any]:
    path = Path(path)
    if not path.is_file():
        raise EnotoError(f"checkpoint '{path}' not found; expected a file written by enoto (checkpoints/*.ckpt)")
    try:
        payload = flax.serialization.msgpack_restore(path.read_bytes())
        meta = json.loads(payload["meta"])
    except (ValueError, KeyError, TypeError, msgpack.exceptions.ExtraData) as e:
        raise EnotoError(f"checkpoint '{path}' is not an enoto checkpoint ({e.__class__.__name__})") from None
    return migration.checkpoint_meta(meta, str(path)), payload["agent"]


def run_folder_of(path: str | os.PathLike) -> Path:
    """The run folder a checkpoint of a run sits in: ``RUN/checkpoints/NAME.ckpt`` -> ``RUN``."""
    return Path(path).resolve().parent.parent


def origin(path: str | os.PathLike) -> dict[str, Any]:
    """What a checkpoint knows of the run that wrote it, for ``enoto finetune``: ``learner`` and
    ``config`` (its learner config) always; ``method``, ``env_id``, ``preset`` and ``dataset`` from
    the run config that an API save keeps in its ``extra``, else from the ``config.json`` of the run
    folder it sits in (``RUN/checkpoints/NAME.ckpt``), else absent."""
    meta = read_meta(path)
    known: dict[str, Any] = {"learner": meta["learner"], "config": meta["config"]}
    run = (meta.get("extra") or {}).get("run")
    if isinstance(run, str):
        run = json.loads(run)
    if not isinstance(run, dict):
        stored = run_folder_of(path) / "config.json"
        try:  # method, env_id, preset and dataset: the same keys in every format
            run = json.loads(stored.read_text()).get("run")
        except (OSError, ValueError, AttributeError):
            run = None
    for key in ("method", "env_id", "preset", "dataset"):
        if isinstance(run, dict) and run.get(key):
            known[key] = run[key]
    return known


def params_equal(a: Any, b: Any) -> bool:
    """True when two pytrees hold bit-identical arrays."""
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return len(la) == len(lb) and all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb))

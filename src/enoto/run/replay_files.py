"""A run's online replay on disk: each part of ``Replay.state_dict`` as an .npz beside the
``online_<at>`` checkpoint, with the step it was saved at, and the check that a resume reads the
replay of its own checkpoint."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from enoto.errors import EnotoError, write_or_explain
from enoto.replay.buffer import Replay
from enoto.run import checkpoints
from enoto.run.folder import RunFolder


def save_arrays(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write an .npz atomically (a crash leaves the previous file)."""
    columns: dict[str, Any] = arrays  # Any: mypy would match ** against savez's allow_pickle: bool too
    write_or_explain(path, lambda tmp: np.savez(tmp, **columns))


SAVED_AT = "saved_at_step"
"""The key of a saved replay part that holds the online step it was saved at, which its checkpoint
must record too."""


def save_replay(folder: RunFolder, replay: Replay, at: str = "latest", step: int | None = None) -> None:
    """A replay's parts beside the ``online_<at>`` checkpoint (what :func:`load_replay` reads),
    each with the online ``step`` it was saved at."""
    for name, arrays in replay.state_dict().items():
        save_arrays(folder.replay_file(name, at), arrays if step is None else {**arrays, SAVED_AT: np.asarray(step)})


def load_replay(folder: RunFolder, at: str = "latest") -> dict[str, dict[str, np.ndarray]]:
    """A run folder's online replay saved beside its ``online_<at>`` checkpoint (file name ->
    arrays), as :meth:`Replay.state_dict` wrote it. A part saved at another step than the
    checkpoint (a run stopped between the two writes, or a file copied from elsewhere) is refused
    with one line; parts written before the step was stored are taken as they are."""
    checkpoint = folder.checkpoint(f"online_{at}")
    if not folder.replay_names(at):
        raise EnotoError(
            f"--resume: '{folder.path}' has {checkpoint.name} without its replay (it stopped while "
            f"saving); delete {checkpoint} to go on from the previous checkpoint's phase, or start anew"
        )
    step = int(checkpoints.read_meta(checkpoint)["extra"]["step"]) if checkpoint.exists() else None
    out = {}
    for name in folder.replay_names(at):
        with np.load(folder.replay_file(name, at)) as f:
            arrays = dict(f)
        saved = arrays.pop(SAVED_AT, None)
        if saved is not None and step is not None and int(saved) != step:
            raise EnotoError(
                f"--resume: '{folder.replay_file(name, at)}' was saved at online step {int(saved):,}, "
                f"{checkpoint.name} at step {step:,} (a stop while saving, or a file from another run); "
                f"delete {checkpoint} and the replay beside it to go on from the previous checkpoint's phase"
            )
        out[name] = arrays
    return out

"""Stopping a training loop on SIGTERM or Ctrl-C at a step's end, with a checkpoint there.

A cluster's scheduler sends SIGTERM before it preempts a job; a user presses Ctrl-C (SIGINT).
Inside :func:`deferred` (the offline and online loops of ``enoto.run.training``) either signal only
sets a flag; the loop reads :func:`requested` after each fused chunk of updates (offline) or
environment step (online), saves the phase's ``*_latest`` checkpoint (and the online replay) at
that step, and raises ``KeyboardInterrupt``, which the CLI reports with exit code 130. So
``--resume`` loses nothing, where it used to go back to the last evaluation's checkpoint. A
second signal raises at once (a loop stuck in a long compilation still stops). Outside the main
thread (where Python cannot install handlers) nothing changes."""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Iterator

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_requested: str | None = None


def requested() -> str | None:
    """The name of the signal that asked the running loop to stop (SIGTERM, SIGINT), else None."""
    return _requested


def _handler(signum, frame) -> None:
    global _requested
    if _requested is not None:  # the second signal: stop now
        raise KeyboardInterrupt
    _requested = signal.Signals(signum).name


@contextmanager
def deferred() -> Iterator[None]:
    """Within: SIGINT and SIGTERM set :func:`requested` instead of stopping the process; the
    handlers before are restored on exit, and a signal the loop did not read stops the caller
    then. Nests (an inner loop keeps the outer's handlers)."""
    global _requested
    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGTERM) is _handler:
        yield
        return
    before = {s: signal.getsignal(s) for s in SIGNALS}
    _requested = None
    for s in SIGNALS:
        signal.signal(s, _handler)
    try:
        yield
    finally:
        stop, _requested = _requested, None
        for s, h in before.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)
    if stop:  # a signal the loop did not read (it came during the phase's last save): stop here
        raise KeyboardInterrupt

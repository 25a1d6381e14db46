"""The cores a process runs on, and XLA's thread count that follows from them.

XLA's CPU client sizes its thread pool from the process's affinity mask when the backend starts,
and the thread count reaches the numbers: the same 256-wide behaviour SAC pinned to one core and
run on two held other parameters after 2,000 updates (docs/datasets.md). So a program whose
output must not depend on the machine's core count starts XLA on one core."""

from __future__ import annotations

import os


def usable_cores() -> list[int]:
    """The cores this process may run on (its affinity mask, which ``taskset`` narrows)."""
    if hasattr(os, "sched_getaffinity"):
        return sorted(os.sched_getaffinity(0))
    return list(range(os.cpu_count() or 1))


def one_core_before_xla() -> None:
    """Pin this process to its first usable core if XLA's backend has not started yet, so that
    its thread pool is one thread. Where the backend already runs (a library caller, a test
    process) nothing changes: its pool is already sized."""
    from jax._src import xla_bridge

    cores = usable_cores()
    if len(cores) > 1 and hasattr(os, "sched_setaffinity") and not xla_bridge.backends_are_initialized():
        os.sched_setaffinity(0, {cores[0]})

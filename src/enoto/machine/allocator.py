"""glibc's allocator, set so that XLA's per-call scratch memory is reused instead of mapped anew.

XLA's CPU runtime allocates one scratch buffer per call of a compiled program (all of its
intermediates: about 250 MB for a Cal-QL update of 3 seeds) and frees it when the call returns.
glibc serves an allocation that large with ``mmap`` and gives it back with ``munmap``: from XLA's
worker threads always, as their arenas cannot grow that far, whatever ``M_MMAP_MAX`` says. So
every call touches a quarter of a gigabyte of fresh pages, one page fault per 4 KiB. The offline
loop fuses its updates into one call per ``log_interval`` (``lax.scan``) and hardly notices; the
online loop makes one call per environment step and pays it every step.

:func:`reuse_freed_memory` makes every thread allocate from glibc's main heap (``M_ARENA_MAX``
1), never by ``mmap`` (``M_MMAP_MAX`` 0), and keeps up to 1 GiB freed at the heap's top
(``M_TRIM_THRESHOLD``), so the next call finds its scratch buffer already mapped.
It changes where buffers live, not what is computed: runs are identical with and without it
(``tests/test_allocator.py``). The process's resident memory then stays at its peak instead of
falling between calls. ``ENOTO_MALLOC=system`` leaves glibc as it is. Only glibc (Linux) has
these settings; elsewhere nothing is done. This module imports nothing heavy: ``import enoto``
applies it before jax starts its threads (a thread keeps the arena it first allocated from).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

ENV = "ENOTO_MALLOC"
"""``system``: leave glibc's settings alone; anything else (or unset): :func:`reuse_freed_memory`."""

_M_TRIM_THRESHOLD, _M_MMAP_MAX, _M_ARENA_MAX = -1, -4, -8
"""glibc's ``mallopt`` parameters (malloc.h)."""

_KEEP = 1 << 30
"""Trim threshold, bytes: freed memory up to 1 GiB stays mapped for the next call."""

_applied: bool | None = None


def reuse_freed_memory() -> bool:
    """Set glibc's ``mallopt`` as the module docstring says, once per process. Returns whether
    the settings are in force (False: ``ENOTO_MALLOC=system``, or not glibc)."""
    global _applied
    if _applied is None:
        _applied = os.environ.get(ENV, "").strip().lower() != "system" and _mallopt_all()
    return _applied


def _mallopt_all() -> bool:
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc: musl and macOS have no mallopt
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    settings = ((_M_ARENA_MAX, 1), (_M_MMAP_MAX, 0), (_M_TRIM_THRESHOLD, _KEEP))
    return all(mallopt(param, value) == 1 for param, value in settings)

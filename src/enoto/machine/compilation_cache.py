"""XLA's persistent compilation cache, one setting for the CLI and the Python API. This module
imports nothing heavy: ``import enoto`` applies it before jax is imported."""

from __future__ import annotations

import os
import sys
import warnings
from pathlib import Path

ENV = "JAX_COMPILATION_CACHE_DIR"


def default_dir() -> Path:
    """``~/.cache/enoto/xla``."""
    return Path.home() / ".cache" / "enoto" / "xla"


def use_compilation_cache() -> None:
    """Keep XLA's compiled programs on disk between runs (``~/.cache/enoto/xla``), so that a
    second run of the same sizes starts training without compiling again (a ``smoke`` run
    measured 23 s cold and 10 s warm). ``JAX_COMPILATION_CACHE_DIR`` chooses another folder; set
    it empty to turn the cache off. jax reads it when it is first imported, so this runs before
    (``import enoto``, the CLI's ``main``); where jax came first and has no folder set, its
    config is updated instead (effective for programs not yet compiled). Sweep workers use a
    subfolder each (``enoto.sweep.own_compilation_cache``). No size limit is set: jax's LRU
    eviction keeps access-time files that processes sharing the folder (a sweep's workers) race
    on, and its errors would print warnings; the cache is an optimisation, so its failures stay
    silent."""
    if ENV not in os.environ:
        os.environ[ENV] = str(default_dir())
        if "jax" in sys.modules:  # imported before enoto: the variable came too late for it
            _update_jax_config(os.environ[ENV])
    warnings.filterwarnings("ignore", message="Error (writing|reading) persistent compilation cache")


def _update_jax_config(folder: str) -> None:
    """Set jax's cache folder where jax, already imported, has none."""
    jax = sys.modules["jax"]
    config = getattr(jax, "config", None)
    if config is not None and not getattr(config, "jax_compilation_cache_dir", None):
        config.update("jax_compilation_cache_dir", folder)

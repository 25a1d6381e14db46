"""enoto: offline-to-online reinforcement learning with Q-ensembles (ENOTO, Zhao et al. IJCAI 2024).

``enoto.Agent`` is the Python API (``fit`` offline, ``fit_online`` online); ``enoto.data.load``
reads datasets. Both are imported lazily so that the CLI starts fast. Importing enoto keeps
XLA's compiled programs in the same on-disk cache as the CLI
(:func:`enoto.machine.compilation_cache.use_compilation_cache`), without importing jax, and sets glibc's
allocator to reuse XLA's per-call scratch memory (:func:`enoto.machine.allocator.reuse_freed_memory`;
``ENOTO_MALLOC=system`` opts out).
"""

from enoto.machine.allocator import reuse_freed_memory as _reuse_freed_memory
from enoto.machine.compilation_cache import use_compilation_cache as _use_compilation_cache

__version__ = "0.1.0"
__all__ = ["Agent", "data", "__version__"]

_use_compilation_cache()
_reuse_freed_memory()


def __getattr__(name):
    if name == "Agent":
        from enoto.api import Agent

        return Agent
    if name == "data":
        import importlib

        return importlib.import_module("enoto.data")
    raise AttributeError(f"module 'enoto' has no attribute {name!r}")


def __dir__():
    """The module's names and the lazy ones (``Agent``, ``data``), for ``dir(enoto)`` and completion."""
    return sorted({*globals(), *__all__})

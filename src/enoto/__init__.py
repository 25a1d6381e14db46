"""enoto: offline-to-online reinforcement learning with Q-ensembles (ENOTO, Zhao et al. IJCAI 2024).

``enoto.Agent`` is the Python API (``fit`` offline, ``fit_online`` online); ``enoto.data.load``
reads datasets. Both are imported lazily so that the CLI starts fast.
"""

__version__ = "0.1.0"


def __getattr__(name):
    if name == "Agent":
        from enoto.api import Agent

        return Agent
    if name == "data":
        import importlib

        return importlib.import_module("enoto.data")
    raise AttributeError(f"module 'enoto' has no attribute {name!r}")

"""Where datasets live: the cache (``ENOTO_DATA_DIR``), the shipped files, and the names and
paths ``enoto data make`` writes."""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

from enoto.choices import DATA_PRESETS
from enoto.errors import EnotoError


def cache_dir() -> Path:
    return Path(os.environ.get("ENOTO_DATA_DIR", Path.home() / ".cache" / "enoto" / "datasets"))


FULL_SIZE_PRESET = "paper"
"""The generation preset whose files take a dataset's bare name (D4RL's sizes); every other
preset's files are named ``NAME-PRESET`` (``hopper-medium-v5-cpu``), so that a smaller file
never answers for the full-size name (the shipped ``hopper-medium-v5-demo`` follows the rule)."""
SMALLER_PRESETS = tuple(p for p in DATA_PRESETS if p != FULL_SIZE_PRESET)
"""The generation presets whose files carry their name as a suffix."""


def preset_name(name: str, preset: str) -> str:
    """The dataset name ``enoto data make NAME --preset PRESET`` writes."""
    return name if preset == FULL_SIZE_PRESET else f"{name}-{preset}"


def output_path(name: str, preset: str, out: str | os.PathLike | None = None, force: bool = False) -> Path:
    """Where ``enoto data make`` writes (``out``, else the cache under :func:`preset_name`); an
    existing file is refused unless ``force``, before any work is done."""
    path = Path(out) if out else cache_dir() / f"{preset_name(name, preset)}.hdf5"
    refuse_existing(path, force)
    return path


def refuse_existing(path: Path, force: bool) -> None:
    """One line instead of overwriting a dataset file silently."""
    if Path(path).exists() and not force:
        raise EnotoError(f"'{path}' already exists; give --force to replace it (or --out for another file)")


def shipped_dir() -> Path:
    return Path(str(resources.files("enoto") / "assets"))

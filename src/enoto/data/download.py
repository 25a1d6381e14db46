"""D4RL's own files by name (``--dataset d4rl:hopper-medium-v2``): downloaded once into the
cache (``$ENOTO_DATA_DIR/d4rl/NAME.hdf5``), atomically and with a progress bar, then read as any
D4RL-layout file is.

The URLs are D4RL's (``d4rl/infos.py`` for the locomotion files, ``d4rl/locomotion/__init__.py``
for AntMaze), relative to its base URL ``D4RL_BASE_URL``; ``ENOTO_D4RL_URL`` replaces the base
(a mirror, or a local server in the tests) and keeps the same path layout.
"""

from __future__ import annotations

import os
import shutil
import sys
import urllib.error
import urllib.request
from pathlib import Path

from enoto.data.paths import cache_dir
from enoto.errors import EnotoError

D4RL_PREFIX = "d4rl:"
D4RL_BASE_URL = "http://rail.eecs.berkeley.edu/datasets/offline_rl/"
LOCOMOTION_TASKS = ("halfcheetah", "hopper", "walker2d", "ant")

_V0_FILES = {
    "random": "random",
    "medium": "medium",
    "expert": "expert",
    "medium-replay": "mixed",
    "medium-expert": "medium_expert",
}
"""D4RL v0's file stem per kind (``walker2d-medium-replay-v0`` is ``walker_mixed``)."""

_ANTMAZE_LAYOUTS = {"umaze": ("u-maze", "umaze"), "medium": ("big-maze", "medium"), "large": ("hardest-maze", "large")}
"""AntMaze's maze name in the v0/v2 file names and in the v1 ones."""
_ANTMAZE_DATASETS = {"": ("False", "False"), "-diverse": ("True", "True"), "-play": ("True", "False")}
"""(multistart, multigoal) of each AntMaze dataset; umaze has the plain and diverse ones, the
medium and large mazes play and diverse."""


def d4rl_urls() -> dict[str, str]:
    """D4RL's locomotion (v0, v1, v2) and AntMaze (v0, v1, v2) dataset names -> their paths under
    the base URL."""
    urls: dict[str, str] = {}
    for task in LOCOMOTION_TASKS:
        for kind, stem in _V0_FILES.items():
            urls[f"{task}-{kind}-v0"] = (
                f"gym_mujoco/{'walker' if (task, kind) == ('walker2d', 'medium-replay') else task}_{stem}.hdf5"
            )
        for kind in (*_V0_FILES, "full-replay"):
            for version in ("v1", "v2"):
                urls[f"{task}-{kind}-{version}"] = (
                    f"gym_mujoco_{version}/{task}_{kind.replace('-', '_')}-{version}.hdf5"
                )
    for maze, (big_name, v1_name) in _ANTMAZE_LAYOUTS.items():
        for suffix, (multistart, multigoal) in _ANTMAZE_DATASETS.items():
            if suffix == ("-play" if maze == "umaze" else ""):
                continue
            flags = f"noisy_multistart_{multistart}_multigoal_{multigoal}_sparse"
            urls[f"antmaze-{maze}{suffix}-v0"] = f"ant_maze_new/Ant_maze_{big_name}_{flags}.hdf5"
            urls[f"antmaze-{maze}{suffix}-v1"] = f"ant_maze_v1/Ant_maze_{v1_name}_{flags}.hdf5"
            urls[f"antmaze-{maze}{suffix}-v2"] = f"ant_maze_v2/Ant_maze_{big_name}_{flags}_fixed.hdf5"
    return urls


def base_url() -> str:
    url = os.environ.get("ENOTO_D4RL_URL") or D4RL_BASE_URL
    return url if url.endswith("/") else url + "/"


def d4rl_path(name: str, progress: bool = True) -> Path:
    """The cached file of D4RL dataset ``name``, downloaded first if it is not in the cache."""
    urls = d4rl_urls()
    if name not in urls:
        raise EnotoError(
            f"'{D4RL_PREFIX}{name}' is not a D4RL dataset enoto knows; expected "
            f"{{{','.join(LOCOMOTION_TASKS)}}}-{{random,medium,medium-replay,medium-expert,expert,full-replay}}"
            "-v{0,1,2} (no full-replay in v0) or antmaze-{umaze,umaze-diverse,medium-play,medium-diverse,"
            "large-play,large-diverse}-v{0,1,2}"
        )
    path = cache_dir() / "d4rl" / f"{name}.hdf5"
    if not path.exists():
        fetch(base_url() + urls[name], path, progress=progress)
    return path


def fetch(url: str, path: Path, progress: bool = True) -> None:
    """Download ``url`` to ``path``: into ``PATH.partial`` first, renamed when complete, so an
    interrupted download never leaves a file that looks whole. Errors are one-line
    :class:`EnotoError`\\ s naming the URL and the way around them."""
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial")
    try:
        with urllib.request.urlopen(url, timeout=60) as response, open(partial, "wb") as out:
            total = int(response.headers.get("Content-Length") or 0) or None
            _copy_with_bar(response, out, total, f"downloading {path.name}", progress)
        os.replace(partial, path)
    except (urllib.error.URLError, OSError, ValueError) as e:
        partial.unlink(missing_ok=True)
        reason = getattr(e, "reason", None) or e
        raise EnotoError(
            f"cannot download {url} ({reason}); set ENOTO_D4RL_URL to a mirror, or download the file "
            "and pass its path to --dataset"
        ) from None
    except BaseException:  # Ctrl-C: no partial file left behind
        partial.unlink(missing_ok=True)
        raise


def _copy_with_bar(source, out, total: int | None, desc: str, progress: bool, chunk: int = 1 << 20) -> None:
    """Copy a response to a file, with a tqdm bar in bytes on stderr when ``progress``."""
    if not progress:
        shutil.copyfileobj(source, out, chunk)
        return
    from tqdm import tqdm

    with tqdm(
        total=total, unit="B", unit_scale=True, unit_divisor=1024, desc=desc, file=sys.stderr, disable=None
    ) as bar:
        while block := source.read(chunk):
            out.write(block)
            bar.update(len(block))

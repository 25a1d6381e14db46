"""``enoto data {info,make,slice,list}``: dataset cards, generation, slicing and listing (the
``enoto`` entry point in :mod:`enoto.cli` dispatches here)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import tyro

from enoto.choices import DataPreset


def data_info(
    path: tyro.conf.Positional[str],
    json_output: Annotated[bool, tyro.conf.arg(name="json")] = False,
    env: str | None = None,
    plot: Path | None = None,
) -> None:
    """Print a dataset's card; checks it against its environment when that is known.

    Args:
        path: D4RL-layout HDF5 file, dataset name, or minari:<dataset_id>.
        json_output: One JSON object instead of text.
        env: Environment id for the checks and normalised returns (default: from the metadata or name).
        plot: Also draw the histogram of episode returns into this PNG file.
    """
    from enoto import data

    dataset = data.load(path)
    env_id = env or data.guess_env(path, dataset)
    if env_id:
        from enoto.envs import env_spec, make_env

        e = make_env(env_id)
        data.check_compatible(dataset, env_spec(e))
        e.close()
    card = data.summary(dataset, env_id)
    if plot is not None:
        from enoto.views.plotting import plot_returns_histogram

        card["plot"] = str(plot_returns_histogram(dataset, plot, env_id))
    if json_output:
        print(json.dumps(card))
        return
    for key, value in card.items():  # --json keeps every digit
        if key != "metadata":
            print(f"{key:>24}: {shown(value)}")
    for key, value in card["metadata"].items():
        print(f"{'metadata/' + key:>24}: {shown(value)}")


def shown(value):
    """A card's value as `data info` prints it: every float (numpy's too, inside lists and
    mappings) to 6 significant digits."""
    import numpy as np

    if isinstance(value, (float, np.floating)):
        return f"{float(value):.6g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(str(shown(v)) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {shown(v)}" for k, v in value.items()) + "}"
    return value


def data_make(
    name: tyro.conf.Positional[str],
    preset: DataPreset = "cpu",
    out: Path | None = None,
    seed: int = 0,
    progress: bool = True,
    force: bool = False,
) -> None:
    """Generate a D4RL-style dataset: on a Gymnasium v5 task (SAC behaviour run, D4RL's recipe),
    or on a PointMaze (waypoint planner and PD controller, D4RL's maze2d recipe). Runs on one
    core, so that the file does not depend on the machine's core count.

    Args:
        name: {hopper,halfcheetah,walker2d,ant}-{random,medium,medium-replay,expert,medium-expert}-v5,
            or pointmaze-{umaze,medium,large}-v3.
        preset: smoke (seconds), demo, cpu or paper (D4RL's sizes).
        out: Output file (default: $ENOTO_DATA_DIR/NAME-PRESET.hdf5; NAME.hdf5 for paper, D4RL's sizes).
        seed: Seed of the behaviour run and the samples.
        progress: Show progress bars.
        force: Replace the output file if it exists.
    """
    from enoto.generation import locomotion as generate
    from enoto.machine.cores import one_core_before_xla

    one_core_before_xla()  # the file then does not depend on the machine's core count
    path = generate.make(name, preset=preset, out=out, seed=seed, progress=progress, force=force)
    print(json.dumps({"path": str(path)}))


def data_slice(source: tyro.conf.Positional[str], out: Path, transitions: int = 40_000, force: bool = False) -> None:
    """Write the first whole episodes of a dataset (at most TRANSITIONS steps) to a new file in
    the same layout, keeping its metadata (how the shipped demo data was cut from the cpu data).

    Args:
        source: D4RL-layout HDF5 file or dataset name.
        out: Output file.
        transitions: Most steps to keep; the cut falls at the end of an episode.
        force: Replace the output file if it exists.
    """
    from enoto import data

    data.refuse_existing(out, force)
    data.load(source)  # a bad file is a one-line error here, as in every command
    n = data.slice_episodes(data.resolve(source), out, transitions)
    print(json.dumps({"path": str(out), "transitions": n}))


def data_list(json_output: Annotated[bool, tyro.conf.arg(name="json")] = False) -> None:
    """List the datasets shipped with enoto, those cached in $ENOTO_DATA_DIR and D4RL's
    downloads: the preset that made each, transitions, episodes, mean normalised return.

    Args:
        json_output: One JSON object per line instead of a table.
    """
    from enoto import data

    rows = data.listing()
    if json_output:
        for row in rows:
            print(json.dumps(row))
        return
    print(f"{'where':8} {'name':36} {'preset':9} {'transitions':>11} {'episodes':>8} {'score':>6}  path")
    for r in rows:
        dash = lambda v, fmt: "-" if v is None else format(v, fmt)  # noqa: E731
        print(
            f"{r['where']:8} {r['name']:36} {r['preset'] or '-':9} {dash(r['transitions'], ',d'):>11} "
            f"{dash(r['episodes'], ',d'):>8} {dash(r['score'], '.1f'):>6}  {r['path']}"
        )


DATA_COMMANDS = {"info": data_info, "make": data_make, "slice": data_slice, "list": data_list}

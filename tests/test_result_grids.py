"""The sweep files behind docs/results/ load, plan with valid settings, and read the dataset names
that the `enoto data make` commands in their headers write (a user runs those commands, then the
sweep)."""

import re
from pathlib import Path

import pytest

from enoto.data import preset_name
from enoto.sweep import load_spec, plan

GRIDS = sorted((Path(__file__).resolve().parents[1] / "docs" / "results").glob("*.yaml"))
MAKE = re.compile(r"enoto data make ([\w.-]+)((?: --[\w-]+ [\w.-]+)*)")


def made_names(text: str) -> set[str]:
    """The dataset names the `enoto data make` commands of a file's comments write."""
    names = set()
    for line in text.splitlines():
        if not line.lstrip().startswith("#"):
            continue
        for name, flags in MAKE.findall(line):
            found = re.search(r"--preset ([\w-]+)", flags)
            names.add(preset_name(name, found.group(1) if found else "paper"))
    return names


def test_every_report_grid_is_found():
    assert {g.name for g in GRIDS} >= {
        "cpu-baselines.yaml",
        "cpu-baselines-br.yaml",
        "cpu-maze.yaml",
        "cpu-reproduction.yaml",
    }


@pytest.mark.parametrize("grid", GRIDS, ids=lambda p: p.name)
def test_grid_reads_what_its_header_makes(grid):
    spec = load_spec(grid)
    made = made_names(grid.read_text())
    assert made, f"{grid.name} names no `enoto data make` command"
    assert {dataset for dataset, _ in spec.datasets} == made


def missing_zoo_entries(spec) -> list[str]:
    """The zoo entries a grid's variants fine-tune that the zoo does not hold (yet)."""
    from enoto import zoo

    names = {
        v.pretrained.format(dataset=Path(d).stem, env=e, seed=s)
        for v in spec.variants
        if v.pretrained
        for d, e in spec.datasets
        for s in spec.seeds
    }
    held = {f"{zoo.PREFIX}{e.name}" for e in zoo.entries() if e.finished}
    return sorted(n for n in names if n.startswith(zoo.PREFIX) and n not in held)


def with_held_datasets(spec):
    """The grid on the datasets whose every zoo entry it fine-tunes is in the zoo (None if none is)."""
    import dataclasses

    held = tuple(d for d in spec.datasets if not missing_zoo_entries(dataclasses.replace(spec, datasets=(d,))))
    return dataclasses.replace(spec, datasets=held) if held else None


@pytest.mark.parametrize("grid", GRIDS, ids=lambda p: p.name)
def test_grid_plans_with_valid_settings(grid, tmp_path):
    spec = with_held_datasets(load_spec(grid))
    if spec is None:
        pytest.skip("no dataset of the grid has all the zoo entries it fine-tunes yet")
    pretrains, finetunes, rows = plan(spec, tmp_path)  # build_run_config refuses unknown settings
    assert len(rows) == len(spec.datasets) * len(spec.variants) * len(spec.seeds)
    assert finetunes


def test_made_names_follow_the_preset_rule():
    text = (
        "#   enoto data make hopper-medium-v5 --preset cpu --seed 0   # sha\n"
        "# enoto data make a-v3 --preset cpu; enoto data make b-v3 --preset cpu\nenoto data make c --preset cpu\n"
    )
    assert made_names(text) == {"hopper-medium-v5-cpu", "a-v3-cpu", "b-v3-cpu"}

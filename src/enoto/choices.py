"""The one list of each named choice, as Literal types: learner configs, the CLI and the checks
all read them from here (a module without heavy imports, so the CLI starts fast)."""

from __future__ import annotations

import dataclasses
import typing
from typing import Any, Literal

TargetRuleName = Literal["min", "mean", "rem", "random_min_pair", "weighted_min_pair"]
"""Ensemble target rules (docs/algorithms.md, "Target rules")."""
Exploration = Literal["none", "ucb", "bootstrapped-dqn", "oac"]
"""Online action selection rules (docs/algorithms.md, "Exploration")."""
SunriseWeighting = Literal["none", "sample", "batch"]
"""SUNRISE's weighted backup: off, per transition, or one scalar per batch."""
BenchAlgo = Literal["sac-n", "cql-n", "iql", "awac", "lapo-n", "calql"]
"""What ``enoto bench`` times: SAC-N (ENOTO's online learner), CQL-N (its offline learner), and
the other learners (``lapo-n`` is ENOTO-LAPO's offline learner); see ``enoto.bench.bench_config``."""
RunPreset = Literal["paper", "cpu", "smoke"]
"""Training presets (``enoto.run.methods.PRESETS``): the paper's settings, this machine's, the tests'."""
DataPreset = Literal["smoke", "demo", "cpu", "paper"]
"""Dataset generation presets (``enoto.generation.locomotion.GENERATION_PRESETS``); ``paper`` is D4RL's size."""

TARGET_RULE_NAMES = typing.get_args(TargetRuleName)
EXPLORATIONS = typing.get_args(Exploration)
SUNRISE_WEIGHTINGS = typing.get_args(SunriseWeighting)
BENCH_ALGOS = typing.get_args(BenchAlgo)
RUN_PRESETS = typing.get_args(RunPreset)
DATA_PRESETS = typing.get_args(DataPreset)

DATASET_KINDS = ("random", "medium", "medium-replay", "expert", "medium-expert")
"""The kinds of locomotion dataset ``enoto data make`` generates (``<task>-<kind>-v5``)."""
MAZE_DATASETS = ("pointmaze-umaze-v3", "pointmaze-medium-v3", "pointmaze-large-v3")
"""The maze datasets ``enoto data make`` generates."""


def check_choices(obj: Any) -> None:
    """Raise ValueError naming the field when a field of the dataclass ``obj`` typed as a
    ``Literal`` holds none of its choices (learner configs and ``RunConfig`` alike)."""
    hints = typing.get_type_hints(type(obj))
    for field in dataclasses.fields(obj):
        choices = typing.get_args(hints[field.name]) if typing.get_origin(hints[field.name]) is Literal else None
        if choices and getattr(obj, field.name) not in choices:
            raise ValueError(f"{field.name} {getattr(obj, field.name)!r}: expected one of {list(choices)}")

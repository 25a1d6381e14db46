"""Named methods (docs/algorithms.md, "Methods") and presets, resolved into one :class:`RunConfig`.

Every method is a preset of the same code path: an optional offline learner config, an online
learner config, and the loop settings. Presets size the networks and the loops:
``paper`` (the paper's settings, for a GPU), ``cpu`` (this 2-core machine), ``smoke`` (tests).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from enoto.agents import learner as learners
from enoto.envs import task_family
from enoto.errors import EnotoError, did_you_mean
from enoto.run.config import (  # noqa: F401  (the schema, re-exported where it was first imported from)
    SHAPE_FIELDS,
    RunConfig,
    _coerce,
    parse_overrides,
    run_config_from_json,
)

# ---------------------------------------------------------------------------------------------
# Methods: (offline learner, online learner, loop overrides), before the preset's sizes.

CQL = dict(target_rule="min", conservative_weight=5.0, backup="deterministic")
"""CQL as the reference code runs it: β = 5, the penalty averaged over members (the field's
default), the deterministic backup."""
CQL_N = dict(CQL, num_critics=10)
ENOTO_ONLINE = dict(num_critics=10, target_rule="weighted_min_pair", sunrise_weighting="sample", exploration="none")
"""ENOTO's online learner: SAC-N with WeightedMinPair and SUNRISE's weighted backups, collecting with
π's samples as the reference's online script does (UCB, ``exploration="ucb"``, is an option:
over ten online seeds from the shipped agent it did not score above sampling,
docs/results/cpu-claims.md)."""

IQL = dict(num_critics=2, expectile=0.9, advantage_temperature=10.0)
"""IQL as PEX's official code runs it (the paper's source): its README's locomotion example
(τ = 0.9, β = 10), rewards as they are; its update rules are the config's defaults."""

CAL_QL = dict(
    target_rule="min",
    num_critics=2,
    conservative_weight=10.0,
    conservative_reduction="sum",
    backup="sampled",
    cql_lower_bound="returns_to_go",
    actor_lr=1e-4,
    temperature_lr=5e-3,
    temperature_order="last",
    temperature_loss_form="log_alpha",
    actor_q_params="previous",
    normalize_observations=True,
    critic_hidden_layers=2,
)
"""Cal-QL as CORL runs it (``algorithms/finetune/cal_ql.py``, the paper's source) with the paper's
policy lr 1e-4 and α lr 5e-3: CQL with each critic's penalty weighted β = 10 (``cql_alpha``), the
backup at one a' ~ π(·|s') without entropy term, CORL's α loss and its order (every loss from the
parameters before the update), observations normalised with the dataset's statistics, critics of
2 hidden layers (the actor keeps ``hidden_dims``), the returns-to-go lower bound offline."""
CAL_QL_ONLINE = dict(CAL_QL, cql_lower_bound="none")
"""CORL switches the calibration off at the switch (``switch_calibration``): online it is CQL."""

PEX = dict(num_critics=2, expectile=0.9, advantage_temperature=10.0, inv_temperature=10.0)
"""PEX as its official code runs its locomotion example: IQL with τ = 0.9, β = 10, rewards as
they are, and β' = 10 for the choice between the policies."""

BR_OFFLINE = dict(conservative_weight=5.0, backup="deterministic", actor_lr=1e-4, temperature_lr=1e-4)
"""BR's offline agents: enoto's CQL (β = 5 averaged over each agent's two critics, the
deterministic backup, α stepped first at lr 1e-4) with CQL's official policy lr 1e-4; the
official BR code has no offline part."""

LAPO_OFFLINE = dict(losses="main")
"""LAPO offline: the official code's branch main (its offline script); online the learner's
default ``losses="finetune"``, the official fine-tuning branch's."""
LAPO_N_ONLINE = dict(num_critics=10, target_rule="weighted_min_pair", sunrise_weighting="sample", exploration="ucb")
"""ENOTO-LAPO online: LAPO-N's online (fine-tuning branch) losses with WeightedMinPair inside V's
λ-mix and the advantage's min, SUNRISE's weights, UCB over candidates decoded from the latent policy."""

SPARSE_GOAL_IQL = dict(reward_normalization="none", reward_shift=-1.0, expectile=0.9, advantage_temperature=10.0)
"""PEX's code's AntMaze settings, for its IQL and PEX alike: rewards r − 1 (``get_env_and_dataset``),
τ = 0.9, β = 10 (its README's AntMaze commands)."""

TASK_SETTINGS: dict[str, dict[str, dict[str, Any]]] = {
    "antmaze": {
        "iql": SPARSE_GOAL_IQL,
        "pex": SPARSE_GOAL_IQL,
        "lapo": dict(reward_normalization="antmaze", value_lambda=0.7),
        "awac": dict(reward_shift=-1.0),
    },
    "pointmaze": {"iql": SPARSE_GOAL_IQL, "pex": SPARSE_GOAL_IQL, "lapo": dict(kl_weight=0.3)},
}
"""Per task family (``enoto.envs.task_family``) and learner, the settings each method's official
code uses there, applied over the method's and under ``--set``. AntMaze: IQL's and PEX's
configs, LAPO's AntMaze script (rewards × 100 with V in [0, 100], λ = 0.7), d3rlpy's AWAC
fine-tuning script (rewards r − 1; AWAC keeps its rewards on PointMaze). PointMaze: LAPO's
maze2d script (KL weight 0.3, λ = 1, rewards / max r); IQL and PEX never ran maze2d, so they get
their AntMaze settings, the other sparse goal task (an enoto choice, docs/algorithms.md)."""


@dataclasses.dataclass(frozen=True)
class Method:
    """A named method: which learner, the settings of its offline and online learner configs (over
    the preset's sizes), and the loop settings it changes."""

    name: str
    offline: dict[str, Any] | None
    """Offline learner settings; None: no offline phase (trained from scratch)."""
    online: dict[str, Any]
    """Online learner settings."""
    learner: str = "sacn"
    """The learner (``enoto.agents``) of both phases."""
    loop: dict[str, Any] = dataclasses.field(default_factory=dict)
    """RunConfig settings; ``random_steps: None`` means as many as ``learning_starts`` (SAC's usual
    warm-up), where the other methods keep RunConfig's 0: a pre-trained agent acts with its own
    policy from step 1."""
    decay_actor_lr_offline: bool = False
    """Set the offline ``actor_lr_decay_steps`` to the run's offline steps (IQL's official cosine
    schedule), unless ``--set`` sets it."""
    preset_loop: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    """Loop settings for one preset only, over the method's ``loop``: the official code's values
    at the scale only the ``paper`` preset runs (PEX's 5,000 steps before the first update,
    which the smaller presets' shorter online phases keep at their own ``learning_starts``)."""


_BUFFER_KEEPS_DATA = {"online_buffer": "offline", "buffer_capacity": 2_000_000}
"""The loop of the methods whose online buffer starts with the whole dataset (their official code)."""

_PEX_LOOP = {"offline_ratio": 0.5, "switch_optimizers": "reset"}
"""The loop of PEX's online script (``main_online.py``), for its IQL and PEX alike: every batch
half dataset, half online buffer (which starts empty), new optimisers at the switch."""
_PEX_PAPER_LOOP = {"paper": {"learning_starts": 5000}}
"""PEX's ``initial_collection_steps``: updates start after 5,000 online steps (``paper`` preset)."""

METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        # CQL and its ensembles (E2O's d3rlpy fork): ENOTO, its ablations and the N = 2 baselines
        Method("enoto-cql", CQL_N, ENOTO_ONLINE),
        Method("cqln-sacn", CQL_N, dict(num_critics=10, target_rule="min")),
        Method("cql-sac", dict(CQL, num_critics=2), dict(num_critics=2, target_rule="min")),
        Method("cql-cql", dict(CQL, num_critics=2), dict(CQL, num_critics=2)),
        Method("scratch", None, ENOTO_ONLINE, loop={"random_steps": None}),
        Method("sac", None, dict(num_critics=2, target_rule="min"), loop={"random_steps": None}),
        Method("calql", CAL_QL, CAL_QL_ONLINE, loop={"offline_ratio": 0.5}),
        Method("br", BR_OFFLINE, {}, learner="br", loop={"switch_optimizers": "reset"}),
        # the other families, each from its own official code
        Method(
            "iql", IQL, IQL, learner="iql", loop=_PEX_LOOP, decay_actor_lr_offline=True, preset_loop=_PEX_PAPER_LOOP
        ),
        Method(
            "pex",
            PEX,
            dict(PEX, expand=True),
            learner="pex",
            loop=_PEX_LOOP,
            decay_actor_lr_offline=True,
            preset_loop=_PEX_PAPER_LOOP,
        ),
        Method(
            "awac",
            {},
            {},
            learner="awac",  # d3rlpy's script: a 1M FIFO buffer holding the dataset
            loop={"online_buffer": "offline", "buffer_capacity": 1_000_000},
        ),
        # LAPO's fine-tuning script: the dataset stays in a 2M buffer, one update per step from step 1
        Method("lapo", LAPO_OFFLINE, {}, learner="lapo", loop=dict(_BUFFER_KEEPS_DATA, learning_starts=0)),
        Method(
            "enoto-lapo",
            dict(LAPO_OFFLINE, num_critics=10),
            LAPO_N_ONLINE,
            learner="lapo",
            loop=dict(_BUFFER_KEEPS_DATA, learning_starts=0),
        ),
    )
}
"""Every method by name (docs/algorithms.md, "Methods")."""

BF16_LEARNERS = {"sacn": dict(compute_dtype="bfloat16")}
"""Where the ``paper`` and ``cpu`` presets compute in bfloat16: the SAC-N / CQL-N / Cal-QL learner,
whose returns matched float32's seed for seed (CQL N = 2 and N = 10 offline, SAC from scratch
online; docs/benchmarks.md, "bfloat16 parity on returns"). The other learners stay float32
until theirs are checked; ``--set compute_dtype=float32`` restores the reference's dtype."""

PRESETS: dict[str, dict[str, Any]] = {
    "paper": {
        "agent": {},
        "sacn": dict(BF16_LEARNERS["sacn"]),
        "awac": dict(hidden_dims=(256, 256, 256, 256)),  # d3rlpy's MuJoCo script: both networks 4 × 256
        "loop": dict(
            offline_steps=1_000_000,
            online_steps=250_000,
            learning_starts=1000,
            offline_eval_interval=5000,
            online_eval_interval=5000,
            eval_episodes=10,
            log_interval=1000,
            buffer_capacity=1_000_000,
        ),
    },
    "cpu": {
        # actor_lr 1e-4, a departure from the paper's 3e-5 (docs/algorithms.md, "Hyperparameters and
        # presets"): on the cpu hopper-medium-v5 data CQL-10 first passes 15 at 15,000 offline steps
        # with 1e-4 and at 20,000 with 3e-5 (float32, seed 0; docs/results/cpu-claims.md, "Earlier
        # long runs on Hopper"). At this preset's own 5,000 offline steps neither rate has learnt a
        # policy (4.3 and 2.9).
        "agent": dict(hidden_dims=(128, 128)),
        "sacn": dict(actor_lr=1e-4, **BF16_LEARNERS["sacn"]),
        "loop": dict(
            offline_steps=5000,
            online_steps=20_000,
            learning_starts=1000,
            offline_eval_interval=1000,
            online_eval_interval=2000,
            eval_episodes=5,
            log_interval=500,
            buffer_capacity=200_000,
        ),
    },
    "smoke": {
        "agent": dict(hidden_dims=(32, 32), batch_size=32),
        "sacn": dict(cql_num_samples=4),
        "br": dict(cql_num_samples=4),
        "loop": dict(
            offline_steps=40,
            online_steps=300,
            learning_starts=100,
            offline_eval_interval=20,
            online_eval_interval=150,
            eval_episodes=1,
            log_interval=20,
            buffer_capacity=10_000,
        ),
    },
}


NOT_OVERRIDABLE = ("offline", "online", "method", "preset", "env_id", "dataset", "seed")
"""RunConfig fields that have their own arguments (--method, --env, --seed, …) instead of --set."""


def checkpoint_settings(origin: dict[str, Any], method: str) -> dict[str, Any]:
    """The settings a pre-trained checkpoint fixes for ``method`` (``resolve``'s ``checkpoint``):
    the network sizes and what they mean in its config (``SHAPE_FIELDS``), which both learners
    must share to load it; empty when ``method``'s learner is not the checkpoint's (refused later, with the reason).
    ``origin`` is :func:`enoto.run.checkpoints.origin` of the checkpoint."""
    if method not in METHODS or METHODS[method].learner != origin["learner"]:
        return {}
    return {
        name: tuple(value) if isinstance(value, list) else value
        for name, value in origin["config"].items()
        if name in SHAPE_FIELDS
    }


def build_run_config(*args, **kwargs) -> RunConfig:
    """Resolve a method and a preset into a RunConfig: :func:`resolve`'s arguments, its sources
    dropped."""
    return resolve(*args, **kwargs)[0]


def resolve(
    method: str,
    env_id: str,
    dataset: str | None,
    seed: int = 0,
    preset: str = "cpu",
    offline_steps: int | None = None,
    online_steps: int | None = None,
    overrides: dict[str, Any] | None = None,
    checkpoint: dict[str, Any] | None = None,
) -> tuple[RunConfig, dict[str, str]]:
    """The RunConfig of a method on a task, and where each value came from.

    Precedence, each layer over the one before (docs/algorithms.md, "Methods"): the learner's and
    RunConfig's defaults < the preset (its sizes for every learner, then its settings for this
    learner, then its loop) < the method (its ``loop``, then its ``preset_loop`` for this preset)
    < the task family's settings for this learner (``TASK_SETTINGS``) < the arguments
    (``--offline-steps``, ``--online-steps``) < the settings a pre-trained ``checkpoint`` fixes
    (:func:`checkpoint_settings`) < ``--set``. ``overrides`` and ``checkpoint`` map ``offline.<field>`` /
    ``online.<field>`` (one learner), a bare learner field (both), or a RunConfig field to a value.
    Two values follow from others unless ``--set`` gives them (:func:`_put_derived`).

    The sources map ``offline.<field>``, ``online.<field>`` and loop fields to "default",
    "preset cpu", "method iql", "task antmaze", "argument", "checkpoint", "--set" or "derived"."""
    if method not in METHODS:
        raise EnotoError(f"unknown method '{method}'; expected one of {', '.join(METHODS)}")
    if preset not in PRESETS:
        raise EnotoError(f"unknown preset '{preset}'; expected one of {', '.join(PRESETS)}")
    spec, sizes = METHODS[method], PRESETS[preset]
    learner = learners.get(spec.learner)
    family = task_family(env_id)
    layers = _Layers(spec.offline is not None)
    put = layers.put
    for side in ("offline", "online"):
        put(side, sizes["agent"], f"preset {preset}")
        put(side, sizes.get(learner.name, {}), f"preset {preset}")
        put(side, getattr(spec, side) or {}, f"method {method}")
        put(side, TASK_SETTINGS.get(family, {}).get(learner.name, {}), f"task {family}")
    put("loop", sizes["loop"], f"preset {preset}")
    put("loop", spec.loop, f"method {method}")
    put("loop", spec.preset_loop.get(preset, {}), f"method {method}")
    put("loop", {"offline_steps": 0} if spec.offline is None else {}, f"method {method}")
    if offline_steps is not None and spec.offline is not None:
        put("loop", {"offline_steps": offline_steps}, "argument")
    if online_steps is not None:
        put("loop", {"online_steps": online_steps}, "argument")
    for source, settings in (("checkpoint", checkpoint), ("--set", overrides)):
        for key, raw in (settings or {}).items():
            side, name, value = _override(key, raw, method, learner, spec.offline is not None)
            for one in ("offline", "online") if side == "both" else (side,):
                put(one, {name: value}, source)
    _put_derived(layers, spec)
    fields, sources = layers.fields, layers.sources
    offline, online, loop = fields["offline"], fields["online"], fields["loop"]
    assert online is not None and loop is not None  # only the offline side is ever None
    run = RunConfig(
        method=method,
        preset=preset,
        env_id=env_id,
        dataset=dataset if spec.offline is not None or dataset else None,
        seed=seed,
        offline=learner.config_type(**offline) if offline is not None else None,
        online=learner.config_type(**online),
        **loop,
    )
    run.validate()
    return run, sources


def _put_derived(layers: "_Layers", spec: Method) -> None:
    """The two values that follow from others unless ``--set`` gave them: ``random_steps: None``
    becomes ``learning_starts``, and a ``decay_actor_lr_offline`` method's offline
    ``actor_lr_decay_steps`` the offline steps."""
    loop, sources = layers.fields["loop"], layers.sources
    assert loop is not None  # only the offline side is ever None
    if spec.decay_actor_lr_offline and "offline.actor_lr_decay_steps" not in sources:
        layers.put("offline", {"actor_lr_decay_steps": loop["offline_steps"]}, "derived")
    if loop.get("random_steps", 0) is None:
        layers.put("loop", {"random_steps": loop["learning_starts"]}, "derived")


class _Layers:
    """The settings of the offline learner (None without an offline phase), the online learner
    and the loop as the layers of :func:`resolve` stack them, and the layer each came from."""

    def __init__(self, pretrained: bool):
        self.fields: dict[str, dict | None] = {"offline": {} if pretrained else None, "online": {}, "loop": {}}
        self.sources: dict[str, str] = {}

    def put(self, side: str, values: dict[str, Any], source: str) -> None:
        settings = self.fields[side]
        if settings is None:
            return
        settings.update(values)
        self.sources.update({(k if side == "loop" else f"{side}.{k}"): source for k in values})


def _override(key: str, raw: Any, method: str, learner, pretrained: bool) -> tuple[str, str, Any]:
    """A ``--set`` item as (offline | online | both | loop, field, coerced value)."""
    agent_names = {f.name: f for f in dataclasses.fields(learner.config_type)}
    run_names = {f.name: f for f in dataclasses.fields(RunConfig)}
    scope, _, name = key.rpartition(".")
    if scope in ("offline", "online") and name in agent_names:
        if scope == "offline" and not pretrained:
            raise EnotoError(f"override '{key}': method '{method}' has no offline phase")
        return scope, name, _coerce(key, raw, agent_names[name], learner.config_type)
    if not scope and name in agent_names:
        return "both", name, _coerce(key, raw, agent_names[name], learner.config_type)
    if not scope and name in run_names and name not in NOT_OVERRIDABLE:
        return "loop", name, _coerce(key, raw, run_names[name])
    fields = [
        *agent_names,
        *(f"{p}.{n}" for p in ("offline", "online") for n in agent_names),
        *(n for n in run_names if n not in NOT_OVERRIDABLE),
    ]
    hint = did_you_mean(key, fields)
    if hint:
        raise EnotoError(f"unknown setting '{key}'{hint}")
    raise EnotoError(
        f"unknown setting '{key}'; expected a {learner.name} learner field ({', '.join(agent_names)}), "
        f"optionally prefixed offline./online., or a run field "
        f"({', '.join(n for n in run_names if n not in NOT_OVERRIDABLE)})"
    )


def explained(run: RunConfig, sources: dict[str, str]) -> list[str]:
    """``--print-config``'s lines: every setting of the run, ``KEY = VALUE  # SOURCE``, learner
    fields under ``offline.`` / ``online.``; a value no layer set is the learner's or RunConfig's
    default."""
    lines = [f"{k} = {getattr(run, k)!r}" for k in ("method", "preset", "env_id", "dataset", "seed")]
    for f in dataclasses.fields(RunConfig):
        if f.name not in NOT_OVERRIDABLE:
            lines.append(f"{f.name} = {getattr(run, f.name)!r}  # {sources.get(f.name, 'default')}")
    for side in ("offline", "online"):
        cfg = getattr(run, side)
        if cfg is not None:
            lines.append(f"{side}.learner = {learners.learner_for(cfg).name!r}")
            lines += [
                f"{side}.{f.name} = {getattr(cfg, f.name)!r}  # {sources.get(f'{side}.{f.name}', 'default')}"
                for f in dataclasses.fields(cfg)
            ]
    return lines

"""Named methods (docs/algorithms.md, "Methods") and presets, resolved into one :class:`RunConfig`.

Every method is a preset of the same code path: an optional offline learner config, an online
learner config, and the loop settings. Presets size the networks and the loops:
``paper`` (the paper's settings, for a GPU), ``cpu`` (this 2-core machine), ``smoke`` (tests).
"""

from __future__ import annotations

import dataclasses
import json
import typing
from typing import Any, Literal

from enoto.agents import learner as learners
from enoto.envs import task_family
from enoto.errors import EnotoError


SHAPE_FIELDS = ("num_critics", "num_agents", "hidden_dims", "actor_hidden_dims", "latent_dim", "compute_dtype")
"""Learner fields that shape the networks: the offline and online learners must agree on them."""


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """An offline → online experiment: everything ``enoto run`` uses, written to config.json."""

    method: str
    """Named method (``enoto.methods.METHODS``)."""
    preset: str
    """``paper``, ``cpu`` or ``smoke``."""
    env_id: str
    """Gymnasium id of the online environment, also used for evaluation."""
    dataset: str | None
    """Path or name of the offline dataset (None for methods without an offline phase)."""
    seed: int
    """Seeds the networks, the replay sampling and the environments."""
    offline: Any
    """Offline learner's config (CQL-N, IQL, …); None for methods trained from scratch."""
    online: Any
    """Online learner's config (SAC-N, IQL, …)."""
    offline_steps: int
    """Offline gradient steps."""
    online_steps: int
    """Online environment steps."""
    learning_starts: int = 1000
    """Online updates start after this many environment steps."""
    random_steps: int = 0
    """Uniform random actions for the first online steps. 0 for pre-trained runs, whose first
    steps are the pre-trained policy's (d3rlpy's ``fit_online``); learning_starts for the methods
    without pre-training (SAC's usual warm-up)."""
    switch_optimizers: Literal["restore", "reset"] = "restore"
    """At the offline → online switch: keep the pre-trained optimiser states (the reference code,
    d3rlpy's ``load_model``) or start them fresh ("reset", enoto before this field existed)."""
    utd_ratio: int = 1
    """Gradient updates per online environment step."""
    online_buffer: Literal["empty", "offline"] = "empty"
    """Initial content of the online replay buffer: empty (paper) or the whole offline dataset."""
    offline_ratio: float = 0.0
    """Fraction of every online batch drawn from the offline dataset (0: online buffer only)."""
    buffer_capacity: int = 1_000_000
    """Online replay capacity."""
    offline_eval_interval: int = 5000
    """Evaluate every this many offline gradient steps (and at the end of the phase)."""
    online_eval_interval: int = 5000
    """Evaluate every this many online environment steps (and at the end of the phase)."""
    eval_episodes: int = 10
    """Episodes per evaluation, deterministic policy."""
    eval_seed_stride: int = 1000
    """Evaluation episode e of training seed s resets with seed 10,000 + s · stride + e, so that
    the seeds' evaluation episodes do not overlap while eval_episodes <= stride (1 before this
    field existed: seeds 0, 1, 2 then shared most start states)."""
    log_interval: int = 1000
    """Log training metrics every this many steps (offline updates are fused in chunks of it)."""

    @property
    def pretrained(self) -> bool:
        return self.offline is not None

    @property
    def eval_seed(self) -> int:
        """Reset seed of this run's first evaluation episode (episode e uses eval_seed + e)."""
        return 10_000 + self.seed * self.eval_seed_stride

    def to_json(self) -> dict[str, Any]:
        """Every field; each learner config carries its ``learner`` name."""
        d = dataclasses.asdict(self)
        for side in ("offline", "online"):
            if d[side] is not None:
                d[side] = {"learner": learners.learner_for(getattr(self, side)).name, **d[side]}
        return d

    def validate(self) -> None:
        for name, cfg in (("offline", self.offline), ("online", self.online)):
            if cfg is not None:
                try:
                    cfg.validate()
                except ValueError as e:
                    raise EnotoError(f"{name} learner: {e}") from None
        if self.offline is not None:
            if type(self.offline) is not type(self.online):
                raise EnotoError(f"method '{self.method}': offline and online learners must be the same learner")
            mismatched = [f for f in SHAPE_FIELDS if getattr(self.offline, f, None) != getattr(self.online, f, None)]
            if mismatched:
                raise EnotoError(f"offline and online learners must share {', '.join(mismatched)} to load the pre-trained networks")
            if self.dataset is None:
                raise EnotoError(f"method '{self.method}' pre-trains offline: it needs --dataset")
        if self.online_buffer not in ("empty", "offline"):
            raise EnotoError(f"online_buffer {self.online_buffer!r}: expected 'empty' or 'offline'")
        if not 0.0 <= self.offline_ratio <= 1.0:
            raise EnotoError(f"offline_ratio must be in [0, 1], got {self.offline_ratio}")
        if min(self.offline_eval_interval, self.online_eval_interval, self.log_interval, self.eval_episodes, self.utd_ratio) < 1:
            raise EnotoError("eval intervals, log_interval, eval_episodes and utd_ratio must be at least 1")
        if self.switch_optimizers not in ("restore", "reset"):
            raise EnotoError(f"switch_optimizers {self.switch_optimizers!r}: expected 'restore' or 'reset'")
        if self.eval_seed_stride < 1 or (self.eval_seed_stride > 1 and self.eval_episodes > self.eval_seed_stride):
            raise EnotoError(f"eval_seed_stride ({self.eval_seed_stride}) must be at least eval_episodes "
                             f"({self.eval_episodes}), or the seeds' evaluation episodes overlap")
        if self.offline_steps < 0 or self.online_steps < 0:
            raise EnotoError("offline_steps and online_steps must be non-negative")


# ---------------------------------------------------------------------------------------------
# Methods: (offline learner, online learner, loop overrides), before the preset's sizes.

CQL = dict(target_rule="min", conservative_weight=5.0, backup="deterministic")
"""CQL as the reference code runs it: β = 5, the penalty averaged over members (the field's
default), the deterministic backup."""
CQL_N = dict(CQL, num_critics=10)
ENOTO_ONLINE = dict(num_critics=10, target_rule="weighted_min_pair", sunrise_weighting="sample", exploration="ucb")

IQL = dict(num_critics=2, reward_normalization="return_range")
"""IQL as its official code runs locomotion (τ = 0.7, β = 3 are the config's defaults)."""

CAL_QL = dict(target_rule="min", num_critics=2, conservative_weight=5.0, conservative_reduction="sum", backup="max",
              cql_lower_bound="returns_to_go", actor_lr=1e-4, temperature_order="last")
"""Cal-QL as its official code runs it: CQL with each member's penalty weighted β = 5 (its
critics are separate losses), the max backup, policy lr 1e-4, the returns-to-go lower bound,
and α from before its step in the actor loss (CORL's order)."""

PEX = dict(num_critics=2, expectile=0.9, advantage_temperature=10.0, inv_temperature=10.0)
"""PEX as its official code runs its locomotion example: IQL with τ = 0.9, β = 10, rewards as
they are, and β' = 10 for the choice between the policies."""

BR_OFFLINE = dict(conservative_weight=5.0, backup="deterministic", actor_lr=1e-4)
"""BR's offline agents: CQL (β = 5 averaged over each agent's two critics, the deterministic
backup) with CQL's official policy lr 1e-4; the official BR code has no offline part."""

LAPO_N_ONLINE = dict(num_critics=10, target_rule="weighted_min_pair", sunrise_weighting="sample", exploration="ucb")
"""ENOTO-LAPO online: LAPO-N's losses with WeightedMinPair inside V's λ-mix, SUNRISE's weights,
UCB over candidates decoded from the latent policy."""

SPARSE_GOAL_IQL = dict(reward_normalization="none", reward_shift=-1.0, expectile=0.9, advantage_temperature=10.0)
"""IQL's and PEX's official AntMaze settings: rewards r − 1, τ = 0.9, β = 10."""

TASK_SETTINGS: dict[str, dict[str, dict[str, Any]]] = {
    "antmaze": {"iql": SPARSE_GOAL_IQL, "pex": SPARSE_GOAL_IQL,
                "lapo": dict(reward_normalization="antmaze", value_lambda=0.7)},
    "pointmaze": {"iql": SPARSE_GOAL_IQL, "pex": SPARSE_GOAL_IQL, "lapo": dict(kl_weight=0.3)},
}
"""Per task family (``enoto.envs.task_family``) and learner, the settings each method's official
code uses there, applied over the method's and under ``--set``. AntMaze: IQL's and PEX's
configs, LAPO's AntMaze script (rewards × 100 with V in [0, 100], λ = 0.7). PointMaze: LAPO's
maze2d script (KL weight 0.3, λ = 1, rewards / max r); IQL and PEX never ran maze2d, so they get
their AntMaze settings, the other sparse goal task (an enoto choice, docs/algorithms.md)."""

METHODS: dict[str, dict[str, Any]] = {
    "enoto-cql": {"offline": CQL_N, "online": ENOTO_ONLINE},
    "cqln-sacn": {"offline": CQL_N, "online": dict(num_critics=10, target_rule="min")},
    "cql-sac": {"offline": dict(CQL, num_critics=2), "online": dict(num_critics=2, target_rule="min")},
    "cql-cql": {"offline": dict(CQL, num_critics=2), "online": dict(CQL, num_critics=2)},
    "scratch": {"offline": None, "online": ENOTO_ONLINE, "loop": {"random_steps": None}},
    "sac": {"offline": None, "online": dict(num_critics=2, target_rule="min"), "loop": {"random_steps": None}},
    "iql": {"learner": "iql", "offline": IQL, "online": IQL, "decay_actor_lr_offline": True,
            "loop": {"online_buffer": "offline", "buffer_capacity": 2_000_000}},
    "awac": {"learner": "awac", "offline": {}, "online": {},
             "loop": {"online_buffer": "offline", "buffer_capacity": 2_000_000}},
    "calql": {"offline": CAL_QL, "online": CAL_QL, "loop": {"offline_ratio": 0.5}},
    "pex": {"learner": "pex", "offline": PEX, "online": dict(PEX, expand=True), "decay_actor_lr_offline": True,
            "loop": {"offline_ratio": 0.5, "switch_optimizers": "reset"}},
    "br": {"learner": "br", "offline": BR_OFFLINE, "online": {}, "loop": {"switch_optimizers": "reset"}},
    "lapo": {"learner": "lapo", "offline": {}, "online": {},
             "loop": {"online_buffer": "offline", "buffer_capacity": 2_000_000}},
    "enoto-lapo": {"learner": "lapo", "offline": dict(num_critics=10), "online": LAPO_N_ONLINE,
                   "loop": {"online_buffer": "offline", "buffer_capacity": 2_000_000}},
}
"""``learner`` names the learner (``enoto.agents``; "sacn" where absent). ``decay_actor_lr_offline``
sets the offline ``actor_lr_decay_steps`` to the run's offline steps (IQL's official cosine
schedule), unless an override sets it. ``random_steps: None``
means "as many as learning_starts" (SAC's usual warm-up); the other methods keep RunConfig's
default, 0: a pre-trained agent acts with its own policy from step 1."""

BF16_LEARNERS = {"sacn": dict(compute_dtype="bfloat16")}
"""Where the ``paper`` and ``cpu`` presets compute in bfloat16: the SAC-N / CQL-N / Cal-QL learner,
whose returns matched float32's seed for seed (CQL N = 2 and N = 10 offline, SAC from scratch
online; docs/benchmarks.md, "bfloat16 parity on returns"). The other learners stay float32
until theirs are checked; ``--set compute_dtype=float32`` restores the reference's dtype."""

PRESETS: dict[str, dict[str, Any]] = {
    "paper": {
        "agent": {},
        "sacn": dict(BF16_LEARNERS["sacn"]),
        "awac": dict(actor_hidden_dims=(256, 256, 256, 256)),  # the official AWAC actor
        "loop": dict(offline_steps=1_000_000, online_steps=250_000, learning_starts=1000, offline_eval_interval=5000,
                     online_eval_interval=5000, eval_episodes=10, log_interval=1000, buffer_capacity=1_000_000),
    },
    "cpu": {
        # actor_lr: at a few thousand offline steps the paper's 3e-5 leaves the actor near its
        # initialisation (CQL-N on hopper-medium-v5, 2,000 steps: normalised 5.3 / 4.1 / 14.9 over
        # three seeds); 1e-4 reaches the data's level (28.5 at 3,000 steps, the data's mean 29.2).
        "agent": dict(hidden_dims=(128, 128)),
        "sacn": dict(actor_lr=1e-4, **BF16_LEARNERS["sacn"]),
        "loop": dict(offline_steps=5000, online_steps=20_000, learning_starts=1000, offline_eval_interval=1000,
                     online_eval_interval=2000, eval_episodes=5, log_interval=500, buffer_capacity=200_000),
    },
    "smoke": {
        "agent": dict(hidden_dims=(32, 32), batch_size=32),
        "sacn": dict(cql_num_samples=4),
        "br": dict(cql_num_samples=4),
        "loop": dict(offline_steps=40, online_steps=300, learning_starts=100, offline_eval_interval=20,
                     online_eval_interval=150, eval_episodes=1, log_interval=20, buffer_capacity=10_000),
    },
}


NOT_OVERRIDABLE = ("offline", "online", "method", "preset", "env_id", "dataset", "seed")
"""RunConfig fields that have their own arguments (--method, --env, --seed, …) instead of --set."""


def build_run_config(
    method: str,
    env_id: str,
    dataset: str | None,
    seed: int = 0,
    preset: str = "cpu",
    offline_steps: int | None = None,
    online_steps: int | None = None,
    overrides: dict[str, Any] | None = None,
) -> RunConfig:
    """Resolve a method and a preset into a RunConfig. ``overrides`` maps field names to values:
    ``offline.<field>`` / ``online.<field>`` for one learner, a bare learner field for both, or a
    RunConfig field (``eval_episodes``, ``offline_ratio``, …)."""
    if method not in METHODS:
        raise EnotoError(f"unknown method '{method}'; expected one of {', '.join(METHODS)}")
    if preset not in PRESETS:
        raise EnotoError(f"unknown preset '{preset}'; expected one of {', '.join(PRESETS)}")
    spec, sizes = METHODS[method], PRESETS[preset]
    learner = learners.get(spec.get("learner", "sacn"))
    preset_fields = {**sizes["agent"], **sizes.get(learner.name, {})}
    task = TASK_SETTINGS.get(task_family(env_id), {}).get(learner.name, {})
    offline_fields = {**preset_fields, **spec["offline"], **task} if spec["offline"] is not None else None
    online_fields = {**preset_fields, **spec["online"], **task}
    loop = dict(sizes["loop"])
    loop.update(spec.get("loop", {}))
    if spec["offline"] is None:
        loop["offline_steps"] = 0
    if offline_steps is not None and spec["offline"] is not None:
        loop["offline_steps"] = offline_steps
    if online_steps is not None:
        loop["online_steps"] = online_steps
    agent_names = {f.name: f for f in dataclasses.fields(learner.config_type)}
    run_names = {f.name: f for f in dataclasses.fields(RunConfig)}
    for key, raw in (overrides or {}).items():
        scope, _, name = key.rpartition(".")
        if scope in ("offline", "online") and name in agent_names:
            value = _coerce(key, raw, agent_names[name], learner.config_type)
            if scope == "offline" and offline_fields is None:
                raise EnotoError(f"override '{key}': method '{method}' has no offline phase")
            (offline_fields if scope == "offline" else online_fields)[name] = value
        elif not scope and name in agent_names:
            value = _coerce(key, raw, agent_names[name], learner.config_type)
            online_fields[name] = value
            if offline_fields is not None:
                offline_fields[name] = value
        elif not scope and name in run_names and name not in NOT_OVERRIDABLE:
            loop[name] = _coerce(key, raw, run_names[name])
        else:
            raise EnotoError(f"unknown setting '{key}'; expected a {learner.name} learner field ({', '.join(agent_names)}), "
                             f"optionally prefixed offline./online., or a run field "
                             f"({', '.join(n for n in run_names if n not in NOT_OVERRIDABLE)})")
    if spec.get("decay_actor_lr_offline") and not any(k.rpartition(".")[2] == "actor_lr_decay_steps"
                                                      for k in (overrides or {})):
        offline_fields["actor_lr_decay_steps"] = loop["offline_steps"]
    if "random_steps" in loop and loop["random_steps"] is None:
        loop["random_steps"] = loop["learning_starts"]
    run = RunConfig(
        method=method, preset=preset, env_id=env_id, dataset=dataset if spec["offline"] is not None or dataset else None,
        seed=seed, offline=learner.config_type(**offline_fields) if offline_fields is not None else None,
        online=learner.config_type(**online_fields), **loop,
    )
    run.validate()
    return run


LEGACY_RUN_DEFAULTS = {"switch_optimizers": "reset", "eval_seed_stride": 1}
"""RunConfig fields added after config.json files were first written, read as the behaviour
such a file was made with (``random_steps`` was always written, so its warm-up is kept too)."""


def as_written_before_new_fields(d: dict[str, Any]) -> dict[str, Any]:
    """A RunConfig dict as enoto wrote it before the fields of ``LEGACY_RUN_DEFAULTS`` and
    ``sacn.LEGACY_DEFAULTS`` existed, warm-up included (``random_steps = learning_starts`` for
    every method): for files that hold no run of their own, and for tests of the legacy path."""
    legacy = learners.get("sacn").legacy_defaults
    d = {k: v for k, v in d.items() if k not in LEGACY_RUN_DEFAULTS}
    d["random_steps"] = d["learning_starts"]
    for side in ("offline", "online"):
        if d.get(side) is not None:
            d[side] = {k: v for k, v in d[side].items() if k not in legacy and k != "learner"}
    return d


def run_config_from_json(d: dict[str, Any]) -> RunConfig:
    d = {**LEGACY_RUN_DEFAULTS, **d}
    from enoto.checkpoints import config_from_dict

    for k in ("offline", "online"):
        if d.get(k) is not None:
            cfg = dict(d[k])
            d[k] = config_from_dict(cfg, source=f"config.json '{k}'", learner=cfg.pop("learner", "sacn"))
    return RunConfig(**d)


def parse_overrides(items: list[str] | tuple[str, ...]) -> dict[str, str]:
    """['online.ucb_lambda=0', 'eval_episodes=3'] -> {'online.ucb_lambda': '0', 'eval_episodes': '3'}."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise EnotoError(f"--set '{item}': expected KEY=VALUE, e.g. --set online.ucb_lambda=0")
        out[key.strip()] = value.strip()
    return out


def _coerce(key: str, raw: Any, field: dataclasses.Field, owner: type | None = None) -> Any:
    if not isinstance(raw, str):
        return raw
    hint = typing.get_type_hints(owner or RunConfig)[field.name]
    text = raw.strip()
    try:
        origin = typing.get_origin(hint)
        args = typing.get_args(hint)
        if text.lower() == "none" and type(None) in args:
            return None
        if hint is bool:
            return text.lower() in ("1", "true", "yes")
        if hint is int or (int in args and float not in args):
            return int(text)
        if hint is float or float in args:
            return float(text)
        if origin is tuple or any(typing.get_origin(a) is tuple for a in args):
            return tuple(int(x) for x in text.strip("()[] ").split(",") if x.strip())
        if origin is Literal:
            if text not in args:
                raise ValueError(f"expected one of {', '.join(map(str, args))}")
            return text
        return json.loads(text) if text[:1] in "[{" else text
    except ValueError as e:
        raise EnotoError(f"setting '{key}={raw}': {e}") from None


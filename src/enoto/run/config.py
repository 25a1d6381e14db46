"""The run configuration schema (:class:`RunConfig`, written to config.json), its checks and the
coercion of ``--set`` values; the
methods and presets that fill it are :mod:`enoto.run.methods`."""

from __future__ import annotations

import dataclasses
import json
import typing
from typing import Any, Literal

from enoto.agents import learner as learners
from enoto.choices import check_choices
from enoto.errors import EnotoError

SHAPE_FIELDS = (
    "num_critics",
    "num_agents",
    "hidden_dims",
    "actor_hidden_dims",
    "critic_hidden_layers",
    "latent_dim",
    "compute_dtype",
    "normalize_observations",
    "policy_distribution",
)
"""Learner fields that shape the networks, what they read (normalised observations) or what their
outputs mean (AWAC's policy distribution): the offline and online learners must agree on them, and
a pre-trained checkpoint fixes them for its fine-tuning."""


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """An offline → online experiment: everything ``enoto run`` uses, written to config.json."""

    method: str
    """Named method (``enoto.run.methods.METHODS``)."""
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
    d3rlpy's ``load_model``) or start them fresh ("reset")."""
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
    the seeds' evaluation episodes do not overlap while eval_episodes <= stride (with 1, seeds
    0, 1, 2 share most start states)."""
    log_interval: int = 1000
    """Log training metrics every this many steps (offline updates are fused in chunks of it)."""
    keep_offline_checkpoints: int = 0
    """Keep the offline checkpoints of the last this many evaluations beside ``offline_latest``, as
    ``checkpoints/offline_step<N>.ckpt`` (0: none): the agents around the switch, to score them
    again with more episodes (a switch taken at a peak of a swinging curve shows there)."""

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
        try:
            check_choices(self)  # online_buffer, switch_optimizers
        except ValueError as e:
            raise EnotoError(str(e)) from None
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
                raise EnotoError(
                    f"offline and online learners must share {', '.join(mismatched)} to load the pre-trained networks"
                )
            if self.dataset is None and self.offline_steps > 0:  # 0: fine-tuning a given checkpoint
                raise EnotoError(f"method '{self.method}' pre-trains offline: it needs --dataset")
        if not self.dataset and (self.offline_ratio > 0 or self.online_buffer == "offline"):
            raise EnotoError(
                f"method '{self.method}' draws online batches from the offline dataset (offline_ratio "
                f"{self.offline_ratio}, online_buffer '{self.online_buffer}'): it needs --dataset"
            )
        if not 0.0 <= self.offline_ratio <= 1.0:
            raise EnotoError(f"offline_ratio must be in [0, 1], got {self.offline_ratio}")
        if (
            min(
                self.offline_eval_interval,
                self.online_eval_interval,
                self.log_interval,
                self.eval_episodes,
                self.utd_ratio,
            )
            < 1
        ):
            raise EnotoError("eval intervals, log_interval, eval_episodes and utd_ratio must be at least 1")
        if self.keep_offline_checkpoints < 0:
            raise EnotoError(f"keep_offline_checkpoints must be >= 0, got {self.keep_offline_checkpoints}")
        if self.eval_seed_stride < 1 or (self.eval_seed_stride > 1 and self.eval_episodes > self.eval_seed_stride):
            raise EnotoError(
                f"eval_seed_stride ({self.eval_seed_stride}) must be at least eval_episodes "
                f"({self.eval_episodes}), or the seeds' evaluation episodes overlap"
            )
        for name in ("offline_steps", "online_steps"):
            if getattr(self, name) < 0:
                raise EnotoError(f"--{name.replace('_', '-')} {getattr(self, name)}: expected 0 or more")


def run_config_from_json(d: dict[str, Any]) -> RunConfig:
    """A RunConfig from its current-format dict (``to_json``'s; a file's goes through
    ``enoto.run.migration.run_json`` first)."""
    d = dict(d)
    for k in ("offline", "online"):
        if d.get(k) is not None:
            cfg = dict(d[k])
            d[k] = learners.config_from_dict(cfg, source=f"config.json '{k}'", learner=cfg.pop("learner", "sacn"))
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
        if origin is tuple or any(typing.get_origin(a) is tuple for a in args):  # before int: tuple[int, ...]
            return tuple(int(x) for x in text.strip("()[] ").split(",") if x.strip())
        if hint is int or (int in args and float not in args):
            return int(text)
        if hint is float or float in args:
            return float(text)
        if origin is Literal:
            if text not in args:
                raise ValueError(f"expected one of {', '.join(map(str, args))}")
            return text
        return json.loads(text) if text[:1] in "[{" else text
    except ValueError as e:
        raise EnotoError(f"setting '{key}={raw}': {e}") from None

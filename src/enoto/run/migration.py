"""Files written by an older enoto, upgraded to the current format in one step.

A run folder's ``config.json`` carries ``"format": RUN_FORMAT`` and a checkpoint's metadata
``"format": CHECKPOINT_FORMAT``. **Format 1** is every file enoto wrote before these numbers
existed (``config.json`` without ``format``, checkpoints of ``enoto-checkpoint-v1``). A format-1
file may lack settings that were added while it was current; it was made with the behaviour each
had before it existed, which the ``FORMAT1_*`` tables below record, and it may name
``ucb_num_candidates``, now ``num_candidates``. **Format 2** files hold every setting of their
time; AWAC's ``policy_distribution``, added with format 3, reads as the Gaussian they were made
with (``FORMAT2_LEARNERS``). **Format 3** files hold every setting and are read as they are.

Upgrading is :func:`run_json` (a ``config.json``'s run) and :func:`checkpoint_meta` (a
checkpoint's metadata, the learner config and the run an ``Agent.save`` file keeps), one step a
format, run in turn; nothing else in enoto knows about older files. A later format adds its own
step here, run after the others, and bumps the two numbers.
"""

from __future__ import annotations

import copy
import json
from typing import Any

from enoto.errors import EnotoError

RUN_FORMAT = 3
"""``config.json``'s ``format``."""
CHECKPOINT_FORMAT = "enoto-checkpoint-v3"
"""A checkpoint's metadata ``format``."""
FORMAT1_CHECKPOINT = "enoto-checkpoint-v1"
FORMAT2_CHECKPOINT = "enoto-checkpoint-v2"

FORMAT1_RUN = {"switch_optimizers": "reset", "eval_seed_stride": 1}
"""Run settings a format-1 ``config.json`` may lack: fresh Adam states at the switch, and
evaluation seeds 10,000 + seed + e (the seeds shared most start states)."""

FORMAT1_DROPPED = ("offline_step_keys",)
"""Run settings of format 1 that format 2 no longer has. ``offline_step_keys``: format 2 draws
update t's keys as fold_in(seed key, t) (format 1's ``per_step``). A format-1 run made with
``per_chunk`` keys (every run written before that setting existed) continues its offline
phase, if resumed there, with per-step keys, so its updates after the resume differ from those
the older enoto would have made; a finished pre-training, fine-tuned or evaluated, is unchanged."""

FORMAT1_LEARNERS: dict[str, dict[str, Any]] = {
    "sacn": {
        "conservative_reduction": "sum",
        "backup": "soft",
        "ucb_std_ddof": 0,
        "temperature_order": "last",
        "sunrise_batch_samples": 0,
        "normalize_observations": False,
        "critic_hidden_layers": None,
        "temperature_loss_form": "alpha",
        "actor_q_params": "updated",
    },
    "iql": {"advantage_value": "updated", "clip_sample": True, "switch_target": "keep"},
    "pex": {"advantage_value": "updated", "clip_sample": True, "switch_target": "keep"},
    "awac": {"backup": "plain", "actor_loss_reduction": "mean", "clip_value_actions": False, "reward_shift": 0.0},
    "br": {"temperature_loss_form": "alpha", "switch_target": "keep", "temperature_order": "last"},
    "lapo": {"losses": "main"},
}
"""Per learner, the settings a format-1 learner config may lack, as the behaviour it was made
with: SAC-N / CQL-N's penalty summed over members, the soft backup, the α step last, the UCB
std with ddof 0, SUNRISE's batch weight from the backup's own samples; IQL's and PEX's V after
its step with sampled actions clipped, target critics kept at the switch; AWAC's rlkit-style
update; BR's α loss and order as SAC-N's were, target critics kept; LAPO's ``main`` losses in
both phases."""

FORMAT2_LEARNERS: dict[str, dict[str, Any]] = {"awac": {"policy_distribution": "gaussian"}}
"""Per learner, the settings a format-2 learner config lacks, as the behaviour it was made with:
AWAC's Gaussian N(tanh m(s), σ²) (d3rlpy 2.x's; E2O's tanh Gaussian is the default since format 3).
Its ``backup`` is in every format-2 file, so it keeps the target it was made with."""

FORMAT1_RENAMED = {"ucb_num_candidates": "num_candidates"}
"""Learner settings renamed during format 1: old name -> new name."""


def learner_config(cfg: dict[str, Any], learner: str) -> dict[str, Any]:
    """A format-1 learner config dict in format 2 (``learner`` is its learner's name)."""
    renamed = {FORMAT1_RENAMED.get(k, k): v for k, v in cfg.items()}
    return {**FORMAT1_LEARNERS.get(learner, {}), **renamed}


def learner_config_2(cfg: dict[str, Any], learner: str) -> dict[str, Any]:
    """A format-2 learner config dict in format 3."""
    return {**FORMAT2_LEARNERS.get(learner, {}), **cfg}


def _sides(d: dict[str, Any], step: Any) -> dict[str, Any]:
    """``d`` with each phase's learner config passed through ``step(cfg, learner)``."""
    out = dict(d)
    for side in ("offline", "online"):
        if out.get(side) is not None:
            cfg = dict(out[side])
            learner = cfg.pop("learner", "sacn")  # files written before a second learner hold SAC-N / CQL-N
            out[side] = {"learner": learner, **step(cfg, learner)}
    return out


def run_json(d: dict[str, Any], version: int) -> dict[str, Any]:
    """A ``config.json`` run of format ``version`` in the current format."""
    if version == RUN_FORMAT:
        return d
    if version not in (1, 2):
        raise EnotoError(
            f"config.json has format {version}; this enoto reads formats 1 to {RUN_FORMAT} (written by a newer enoto?)"
        )
    if version == 1:
        d = _sides({**FORMAT1_RUN, **{k: v for k, v in d.items() if k not in FORMAT1_DROPPED}}, learner_config)
    return _sides(d, learner_config_2)


def run_format(config_json: dict[str, Any]) -> int:
    """The format of a parsed ``config.json``."""
    return int(config_json.get("format", 1))


def checkpoint_meta(meta: dict[str, Any], source: str) -> dict[str, Any]:
    """A checkpoint's metadata in the current format: its learner config and the run an
    ``Agent.save`` file keeps in ``extra`` upgraded (a saved agent without a run of its own gets
    :func:`saved_agent_run`'s at load)."""
    version = {FORMAT1_CHECKPOINT: 1, FORMAT2_CHECKPOINT: 2, CHECKPOINT_FORMAT: RUN_FORMAT}.get(str(meta.get("format")))
    if version == RUN_FORMAT:
        return meta
    if version is None:
        raise EnotoError(
            f"checkpoint '{source}' has format {meta.get('format')!r}, expected {CHECKPOINT_FORMAT!r} "
            "(or an older one this enoto upgrades)"
        )
    meta = copy.deepcopy(meta)
    meta["learner"] = meta.get("learner", "sacn")
    if version == 1:
        meta["config"] = learner_config(meta["config"], meta["learner"])
    meta["config"] = learner_config_2(meta["config"], meta["learner"])
    extra = meta.setdefault("extra", {})
    run = extra.get("run")
    if isinstance(run, str):
        run = json.loads(run)
    if isinstance(run, dict):
        extra["run"] = run_json(run, version)
    meta["format"] = CHECKPOINT_FORMAT
    return meta


def saved_agent_run(current: dict[str, Any], phase: str, config: dict[str, Any]) -> dict[str, Any]:
    """The run of a format-1 ``Agent.save`` file that kept only its method, preset and seed:
    the method's run as format 1 wrote it (warm-up included: ``random_steps`` was
    ``learning_starts`` for every method then), with the saved learner config in its phase."""
    old = {**current, **FORMAT1_RUN, "random_steps": current["learning_starts"]}
    for side in ("offline", "online"):
        if old.get(side) is not None:
            learner = old[side]["learner"]
            old[side] = {**old[side], **FORMAT1_LEARNERS.get(learner, {}), **FORMAT2_LEARNERS.get(learner, {})}
    old[phase] = {"learner": old[phase]["learner"] if old.get(phase) else "sacn", **config}
    return old

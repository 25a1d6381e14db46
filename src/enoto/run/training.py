"""Training loops: offline pre-training on a dataset, online fine-tuning in an environment.

Both loops are plain Python around jitted pure steps. Offline, ``log_interval`` updates are
fused into one ``lax.scan`` on the device-resident dataset. Online, each environment step is
followed (after ``learning_starts`` steps) by ``utd_ratio`` jitted updates on batches drawn
on the host from the learner's replay (``Learner.make_replay``: what it stores, how it draws,
what it learns back from an update); no loop names a learner's protocol.

Each phase evaluates every ``*_eval_interval`` steps and at its end, checkpoints the agent
at every evaluation (``checkpoints/<phase>_latest.ckpt``, plus the online replay buffer) and at
the end (``<phase>_final.ckpt``), and stops with :class:`DivergedError` as soon as a loss or a
parameter is NaN or infinite, leaving the last good checkpoint in place.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from enoto.agents import learner as learners
from enoto.data import Dataset
from enoto.errors import DivergedError, EnotoError, write_or_explain
from enoto.replay.buffer import Replay
from enoto.run import checkpoints, interrupts
from enoto.run.evaluation import evaluate
from enoto.run.folder import RunFolder
from enoto.run.logger import CallbackLogger, MetricsLogger
from enoto.run.methods import RunConfig


@dataclasses.dataclass
class PhaseContext:
    """What both loops share: where to write, how to evaluate, whether to show progress."""

    run: RunConfig
    logger: MetricsLogger | CallbackLogger | None
    folder: RunFolder | None
    """Where checkpoints go (none for an in-memory API run)."""
    eval_env: gym.Env
    dataset: Dataset | None
    progress: bool | str = True
    """True: bars on a terminal, lines elsewhere; "lines": one line per log interval and
    evaluation; False: silent (:class:`_Progress`)."""
    dataset_metadata: dict | None = None
    last_eval: dict | None = None
    """The latest evaluation of either loop (each phase ends with one)."""

    def evaluate(self, state: Any, phase: str, step: int, total_step: int) -> dict:
        result = evaluate(
            state,
            self.eval_env,
            self.run.eval_episodes,
            seed=self.run.eval_seed,
            env_id=self.run.env_id,
            metadata=self.dataset_metadata,
        )
        self.last_eval = result
        if self.logger is not None:
            self.logger.log("eval", phase, step, result, total_step=total_step)
        return result

    def save(self, name: str, state: Any, config: Any, extra: dict) -> Path | None:
        if self.folder is None:
            return None
        return checkpoints.save(self.folder.checkpoint(name), state, config, extra)


def _diverged(phase: str, step: int, ctx: PhaseContext) -> DivergedError:
    folder = ctx.folder
    kept = [p for p in sorted(folder.checkpoints.glob("*.ckpt"))] if folder and folder.checkpoints.is_dir() else []
    where = (
        f"; the last good checkpoints: {', '.join(p.name for p in kept)} in {folder.checkpoints}"
        if folder and kept
        else "; no checkpoint was written before it"
        if folder
        else ""
    )
    return DivergedError(f"{phase} phase diverged at step {step}: a loss or parameter became NaN or infinite{where}")


def _fixed_dataset_batch(dataset: Dataset | None, seed: int, size: int = 1024) -> dict | None:
    if dataset is None:
        return None
    idx = np.random.default_rng(seed).choice(len(dataset), size=min(size, len(dataset)), replace=False)
    return {k: jnp.asarray(v[idx]) for k, v in dataset.transitions().items()}


def pretrain(state: Any, config: Any, ctx: PhaseContext, start_step: int = 0) -> Any:
    """Offline phase of one seed (:func:`pretrain_seeds` with K = 1)."""
    return learners.unstack(pretrain_seeds(learners.stack([state]), config, [ctx], start_step), 0)


def finetune(
    state: Any, config: Any, env: gym.Env, ctx: PhaseContext, start_step: int = 0, saved_replay: dict | None = None
) -> Any:
    """Online phase of one seed (:func:`finetune_seeds` with K = 1)."""
    saved = None if saved_replay is None else [saved_replay]
    return learners.unstack(
        finetune_seeds(
            learners.stack([state]), config, [env], [ctx], start_step, saved, evaluate_start=scores_the_start(ctx.run)
        ),
        0,
    )


def scores_the_start(run: RunConfig, from_checkpoint: bool = False) -> bool:
    """Whether the online phase scores its starting agent as online step 0: when no offline
    evaluation of that agent is in the run's records, i.e. a run without pre-training, or a
    fine-tuning from a given checkpoint (a run that pre-trained ends its offline phase with one)."""
    return from_checkpoint or not run.pretrained


def _seed_keys(ctxs: list[PhaseContext], phase: int) -> jax.Array:
    return jnp.stack([jax.random.fold_in(jax.random.PRNGKey(c.run.seed), phase) for c in ctxs])  # (K, 2)


_fold_in_seeds = jax.jit(learners.fold_in_seeds)


def _per_seed(values: dict, k: int) -> dict:
    return {name: float(np.asarray(v)[k]) for name, v in values.items()}


def pretrain_seeds(states: Any, config: Any, ctxs: list[PhaseContext], start_step: int = 0) -> Any:
    """Offline phase: ``run.offline_steps`` gradient steps on the dataset, for K seeds stacked
    along the state's leading axis (one context each; the loop settings are shared). Updates
    run in fused chunks of ``log_interval`` that end at every evaluation; update t's batch and
    noise come from fold_in(seed key, t), so the chunks change
    nothing but when the host looks."""
    run, dataset = ctxs[0].run, ctxs[0].dataset
    assert dataset is not None  # the offline phase trains on one
    learner = learners.learner_for(config)
    data = {k: jnp.asarray(v) for k, v in learner.dataset_arrays(config, dataset).items()}
    probes = learners.stack([_fixed_dataset_batch(dataset, c.run.seed) for c in ctxs])
    base_keys = _seed_keys(ctxs, 1)
    total, step = run.offline_steps, start_step
    bar = _Progress("offline", ctxs, total, step, "upd")
    meter = _Rate(step)
    with interrupts.deferred():
        states, step = _offline_loop(learner, states, data, probes, base_keys, config, ctxs, step, bar, meter)
    bar.close()
    _save_final(states, config, ctxs, "offline", step)
    return states


def _offline_loop(learner, states, data, probes, base_keys, config, ctxs, step: int, bar, meter):
    """:func:`pretrain_seeds`' chunks of fused updates, from ``step`` to the run's offline steps;
    a SIGTERM or Ctrl-C stops it after the chunk in flight, saved there (:mod:`enoto.run.interrupts`)."""
    run = ctxs[0].run
    total = run.offline_steps
    while step < total:
        next_eval = (step // run.offline_eval_interval + 1) * run.offline_eval_interval
        to_log = run.log_interval - step % run.log_interval
        chunk = min(to_log, total - step, next_eval - step)  # ends at every log step and every evaluation
        states, info = learners.update_many_seeds(learner, states, data, base_keys, config, chunk, step)
        step += chunk
        info = jax.device_get(info)
        _check_finite(np.asarray(info.pop("finite")), "offline", step, ctxs, bar)
        bar.update(chunk)
        if step % run.log_interval == 0 or step == total:
            info.update(jax.device_get(learners.diagnostics_seeds(learner, states, probes)))
            _log_train(ctxs, "offline", step, step - total, info, {"updates_per_sec": meter.rate(step)}, bar)
        if step % run.offline_eval_interval == 0 or step == total:
            _evaluate_and_save(states, config, ctxs, "offline", step, step - total, bar)
        if _stop_if_asked(states, config, ctxs, "offline", step, bar):
            break
    return states, step


@dataclasses.dataclass
class _Stream:
    """One seed's side of the online loop: its environment, replay, RNG and episode in flight."""

    ctx: PhaseContext
    env: gym.Env
    replay: Replay
    rng: np.random.Generator
    obs: np.ndarray
    head: int
    """The member Bootstrapped DQN follows in the current episode."""
    episode_return: float = 0.0
    episode_length: int = 0
    last_return: float | None = None


def finetune_seeds(
    states: Any,
    config: Any,
    envs: list[gym.Env],
    ctxs: list[PhaseContext],
    start_step: int = 0,
    saved_replays: list[dict] | None = None,
    evaluate_start: bool = False,
) -> Any:
    """Online phase: ``run.online_steps`` environment steps, updating after ``learning_starts``,
    for K seeds stacked along the state's leading axis, each with its own environment, replay
    and context; acting and updating are one vmapped call for all seeds. Each step: act
    (:func:`_act`), step the environments and store (:func:`_step_envs`), update and feed back
    (:func:`_update`), log and evaluate-and-save on their intervals. ``saved_replays``: each
    seed's replay as its last checkpoint saved it (a resume). ``evaluate_start``: evaluate the
    starting agent as online step 0 (:func:`scores_the_start` says when)."""
    run, dataset = ctxs[0].run, ctxs[0].dataset
    learner = learners.learner_for(config)
    states = jax.tree_util.tree_map(lambda x: x.copy(), states)  # the loop donates its state: keep the caller's
    arrays = learner.dataset_arrays(config, dataset) if dataset is not None else None  # once, for every seed
    probes = learners.stack([_fixed_dataset_batch(dataset, c.run.seed) for c in ctxs]) if dataset is not None else None
    streams = _open_streams(states, config, learner, envs, ctxs, start_step, saved_replays, arrays)
    base_keys = _seed_keys(ctxs, 2)
    bar = _Progress("online", ctxs, run.online_steps, start_step, "step")
    if start_step == 0 and evaluate_start:
        for k, st in enumerate(streams):
            st.ctx.evaluate(learners.unstack(states, k), "online", 0, 0)
    with interrupts.deferred():
        states, end = _online_loop(learner, states, streams, probes, base_keys, config, ctxs, start_step, bar)
    bar.close()
    _save_final(states, config, ctxs, "online", end, streams)
    return states


def _online_loop(learner, states, streams: list["_Stream"], probes, base_keys, config, ctxs, start_step: int, bar):
    """:func:`finetune_seeds`' environment steps after ``start_step``; a SIGTERM or Ctrl-C stops
    it after the step in flight, saved there with the replays (:mod:`enoto.run.interrupts`); a
    callback's ``False`` ends it there. Returns the states and the last step made."""
    run = ctxs[0].run
    meter, updates, actions, infos, step = _Rate(start_step), 0, None, [], start_step
    for step in range(start_step + 1, run.online_steps + 1):
        if actions is None:  # else the previous step's update call computed them
            actions = _act(learner, states, streams, step, _fold_in_seeds(base_keys, step), config)
        _step_envs(streams, actions, config, step)
        actions = None
        if step > run.learning_starts and all(st.replay.ready() for st in streams):
            act_next = step < run.online_steps and step + 1 > run.random_steps
            states, new, actions = _update(learner, states, streams, base_keys, config, step, bar, act_next)
            infos += new
            updates += len(new)
        bar.update(1)
        if step % run.log_interval == 0 or step == run.online_steps:
            means = _mean_infos(infos)
            infos = []
            if probes is not None:
                means.update(jax.device_get(learners.diagnostics_seeds(learner, states, probes)))
            extra = [
                {
                    "updates": updates,
                    "buffer_size": len(st.replay),
                    "env_steps_per_sec": meter.rate(step),
                    **({"train_return": st.last_return} if st.last_return is not None else {}),
                }
                for st in streams
            ]
            _log_train(ctxs, "online", step, step, means, extra, bar)
        if step % run.online_eval_interval == 0 or step == run.online_steps:
            _evaluate_and_save(
                states, config, ctxs, "online", step, step, bar, streams=streams if step < run.online_steps else None
            )
        if step < run.online_steps and _stop_if_asked(states, config, ctxs, "online", step, bar, streams):
            break
    return states, step


def _open_streams(states, config, learner, envs, ctxs, start_step, saved_replays, arrays) -> list[_Stream]:
    """Each seed's stream: the learner's replay (new, or as saved for a resume), the environment
    reset with the seed."""
    streams = []
    for k, (ctx, env) in enumerate(zip(ctxs, envs)):
        rng = np.random.default_rng([ctx.run.seed, 2, start_step])
        saved = None if saved_replays is None else saved_replays[k]
        try:
            replay = learner.make_replay(config, ctx.run, states.observation_dim, states.action_dim, arrays, rng, saved)
        except ValueError as e:
            raise EnotoError(f"method '{ctx.run.method}': {e}") from None
        obs, _ = env.reset(seed=ctx.run.seed + start_step)
        streams.append(_Stream(ctx, env, replay, rng, obs, int(rng.integers(config.num_critics))))
    return streams


def _act(learner, states, streams: list[_Stream], step: int, keys: jax.Array, config) -> np.ndarray:
    """(K, act) actions: uniform during the ``random_steps`` warm-up, else the learner's
    exploring actions (UCB, OAC, Bootstrapped DQN's head, or the policy's sample)."""
    if step <= streams[0].ctx.run.random_steps:
        return np.stack([st.rng.uniform(-1.0, 1.0, size=states.action_dim).astype(np.float32) for st in streams])
    obs = jnp.asarray(np.stack([st.obs for st in streams]), jnp.float32)
    heads = jnp.asarray([st.head for st in streams])
    return np.asarray(learners.explore_actions(learner, states, obs, keys, heads, config))


def _step_envs(streams: list[_Stream], actions: np.ndarray, config, step: int) -> None:
    """One environment step per seed, stored in its replay; a truncation bootstraps (d = 0). Each
    finished exploration episode is one ``episode`` record (its return, length and how it ended)."""
    for st, action in zip(streams, actions):
        next_obs, reward, terminated, truncated, _ = st.env.step(action)
        st.replay.add(st.obs, action, reward, next_obs, terminated)
        st.episode_return += float(reward)
        st.episode_length += 1
        st.obs = next_obs
        if terminated or truncated:
            st.replay.end_episode()
            if st.ctx.logger is not None:
                st.ctx.logger.log(
                    "episode",
                    "online",
                    step,
                    {"return": st.episode_return, "length": st.episode_length, "terminated": bool(terminated)},
                    total_step=step,
                )
            st.episode_length = 0
            st.last_return, st.episode_return = st.episode_return, 0.0
            st.obs, _ = st.env.reset()
            st.head = int(st.rng.integers(config.num_critics))


def _update(
    learner, states, streams: list[_Stream], base_keys, config, step: int, bar, act_next: bool
) -> tuple[Any, list, np.ndarray | None]:
    """``utd_ratio`` updates, each on one batch per seed drawn by its replay, whose
    ``feedback_keys`` outputs of the update go back to it (Balanced Replay's priorities);
    returns the new states, each update's diagnostics and, when ``act_next``, the next step's
    (K, act) exploring actions, computed in the last update's call
    (``learners.update_and_explore_seeds``: one call and one transfer back per step)."""
    run, infos, actions = streams[0].ctx.run, [], None
    obs = np.stack([st.obs for st in streams]).astype(np.float32)  # the next step's, for the last update's call
    heads = np.asarray([st.head for st in streams])
    feedback_keys = streams[0].replay.feedback_keys
    for u in range(run.utd_ratio):
        batches, handles = zip(*[st.replay.sample(config.batch_size) for st in streams])
        batch = {key: np.stack([b[key] for b in batches]) for key in batches[0]}
        explore = u == run.utd_ratio - 1  # also when ``act_next`` is not: one compiled variant fewer
        states, info, actions = learners.update_and_explore_seeds(
            learner, states, batch, base_keys, step, u, obs, heads, config, explore
        )
        outputs = {key: info.pop(key) for key in feedback_keys}
        finite, actions, outputs = jax.device_get((info.pop("finite"), actions if act_next else None, outputs))
        _check_finite(np.asarray(finite), "online", step, [st.ctx for st in streams], bar)
        for k, (st, handle) in enumerate(zip(streams, handles)):
            if feedback_keys:
                st.replay.feedback(handle, {key: np.asarray(v)[k] for key, v in outputs.items()})
        infos.append(info)
    return states, infos, actions


# --- steps both loops share -------------------------------------------------------------------


class _Progress:
    """A phase's progress, as the context's ``progress`` asks: True draws a tqdm bar on a terminal
    (losses and the last score together) and prints lines elsewhere; "lines" prints one line per
    log interval and per evaluation (phase, step, losses, score, steps/s, time left), readable in
    a log file; False prints nothing. The first seed's values stand for a vmapped group's."""

    def __init__(self, phase: str, ctxs: list[PhaseContext], total: int, initial: int, unit: str):
        mode = ctxs[0].progress
        self.lines = mode == "lines" or (mode is True and not sys.stderr.isatty())
        self.phase, self.total, self.unit, self.seeds = phase, total, unit, len(ctxs)
        self.shown: dict[str, str]
        self.rate, self.step, self.shown = _Rate(initial), initial, {}
        desc = phase if len(ctxs) == 1 else f"{phase} ×{len(ctxs)} seeds"
        self.bar = tqdm(
            total=total,
            initial=initial,
            desc=desc,
            unit=unit,
            disable=mode is not True or self.lines,
            dynamic_ncols=True,
        )
        self.started = False
        """Whether the first chunk or step is done: its time is mostly XLA compiling, which the rate
        (and the time left) leaves out."""
        if initial < total:
            self.bar.set_postfix_str("compiling…")
            if self.lines:
                first = "updates wait" if unit == "upd" else "steps wait"
                print(
                    f"{desc}: compiling (the first {first} for XLA; later runs of these sizes read the "
                    "compilation cache)",
                    file=sys.stderr,
                    flush=True,
                )

    def update(self, n: int) -> None:
        self.step += n
        self.bar.update(n)
        if not self.started:
            self.started, self.rate = True, _Rate(self.step)  # steps/s and time left after compilation

    def train(self, record: dict) -> None:
        shown = {"critic": record.get("critic_loss"), "actor": record.get("actor_loss"), "q": record.get("dataset_q")}
        self.shown.update({k: f"{v:.3g}" for k, v in shown.items() if v is not None})
        self._show()

    def evaluated(self, result: dict) -> None:
        self.shown["score"] = _fmt(result["normalized_score"])
        self._show(evaluation=True)

    def _show(self, evaluation: bool = False) -> None:
        if not self.lines:
            self.bar.set_postfix(self.shown)
            return
        rate = self.rate.rate(self.step)
        left = (self.total - self.step) / rate if rate > 0 else float("nan")
        seeds = f" ×{self.seeds} seeds" if self.seeds > 1 else ""
        values = " ".join(f"{k} {self.shown[k]}" for k in ("critic", "actor", "q", "score") if k in self.shown)
        speed = f"{rate:.1f} {self.unit}/s" if rate > 0 else f"- {self.unit}/s"  # nothing timed past compiling yet
        print(
            f"{self.phase}{seeds} {'eval' if evaluation else 'step'} {self.step}/{self.total} | {values} | "
            f"{speed} | {_duration(left)} left",
            file=sys.stderr,
            flush=True,
        )

    def close(self) -> None:
        self.bar.close()


def _duration(seconds: float) -> str:
    if not np.isfinite(seconds):
        return "?"
    minutes = int(round(seconds / 60))
    return f"{minutes // 60}h{minutes % 60:02d}m" if minutes >= 60 else f"{minutes}m" if minutes else f"{int(seconds)}s"


class _Rate:
    """Steps per second since the loop (re)started."""

    def __init__(self, step: int):
        self.t0, self.step0 = time.perf_counter(), step

    def rate(self, step: int) -> float:
        return (step - self.step0) / max(time.perf_counter() - self.t0, 1e-9)


def _check_finite(finite: np.ndarray, phase: str, step: int, ctxs: list[PhaseContext], bar) -> None:
    """Stop with :class:`DivergedError` naming the first seed whose loss or parameters left the reals."""
    if not finite.all():
        bar.close()
        raise _diverged(phase, step, ctxs[int(np.argmin(finite))])


def _mean_infos(infos: list[dict]) -> dict:
    if not infos:
        return {}
    stacked = jax.device_get(infos)
    return {name: np.mean([i[name] for i in stacked], axis=0) for name in stacked[0] if name != "finite"}


def _log_train(ctxs, phase: str, step: int, total_step: int, values: dict, extra: dict | list[dict], bar) -> None:
    """One train record per seed: the (K,) diagnostics' k-th entries, with ``extra`` (shared or per seed)."""
    for k, ctx in enumerate(ctxs):
        record = {**(extra[k] if isinstance(extra, list) else extra), **_per_seed(values, k)}
        if k == 0:
            bar.train(record)
        if ctx.logger:
            ctx.logger.log("train", phase, step, record, total_step=total_step)


def _evaluate_and_save(
    states, config, ctxs, phase: str, step: int, total_step: int, bar, streams: list[_Stream] | None = None
) -> None:
    """Evaluate every seed and save its ``<phase>_latest`` checkpoint (and, online, its buffer
    replay's files: ``streams`` is None at the phase's end, which only the final checkpoint records)."""
    for k, ctx in enumerate(ctxs):
        result = ctx.evaluate(learners.unstack(states, k), phase, step, total_step)
        if k == 0:
            bar.evaluated(result)
    if phase == "offline" or streams is not None:
        _save_latest(states, config, ctxs, phase, step, streams)
    if phase == "offline" and ctxs[0].run.keep_offline_checkpoints:
        for ctx in ctxs:
            if ctx.folder is not None:
                ctx.folder.keep_checkpoint(step, ctxs[0].run.keep_offline_checkpoints)


def _save_latest(states, config, ctxs, phase: str, step: int, streams: list[_Stream] | None = None) -> None:
    """Each seed's ``<phase>_latest`` checkpoint at ``step`` and, online (``streams``), its
    replay's files beside it: where ``--resume`` picks up."""
    for k, ctx in enumerate(ctxs):
        if streams is not None and ctx.folder is not None:  # the replay first: a stop between the two leaves
            _save_replay(ctx.folder, streams[k].replay, step=step)  # steps that disagree, refused on resume
        ctx.save(f"{phase}_latest", learners.unstack(states, k), config, {"phase": phase, "step": step})


def _stop_if_asked(states, config, ctxs, phase: str, step: int, bar, streams: list[_Stream] | None = None) -> bool:
    """After a step: when a SIGTERM or Ctrl-C came (:func:`enoto.run.interrupts.requested`), save
    there (:func:`_save_latest`), say so, and stop with ``KeyboardInterrupt``. True when a
    callback returned ``False`` (:class:`enoto.run.logger.CallbackLogger`): the loop ends the phase
    there, as after its last step."""
    signal_name = interrupts.requested()
    if signal_name is None:
        return any(getattr(c.logger, "stop_requested", False) for c in ctxs)
    bar.close()
    _save_latest(states, config, ctxs, phase, step, streams)
    where = f" in {ctxs[0].folder.checkpoints}" if ctxs[0].folder is not None else " (no run folder: nothing saved)"
    print(f"enoto: {signal_name} at {phase} step {step:,}: {phase}_latest saved{where}", file=sys.stderr)
    raise KeyboardInterrupt


def _save_final(states, config, ctxs, phase: str, step: int, streams: list[_Stream] | None = None) -> None:
    """Each seed's ``<phase>_final`` checkpoint and, online, its replay beside it (so that a
    longer ``--online-steps`` can extend the finished run)."""
    for k, ctx in enumerate(ctxs):
        if streams is not None and ctx.folder is not None:
            _save_replay(ctx.folder, streams[k].replay, "final", step=step)
        ctx.save(f"{phase}_final", learners.unstack(states, k), config, {"phase": phase, "step": step})


def _save_arrays(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write an .npz atomically (a crash leaves the previous file)."""
    columns: dict[str, Any] = arrays  # Any: mypy would match ** against savez's allow_pickle: bool too
    write_or_explain(path, lambda tmp: np.savez(tmp, **columns))


SAVED_AT = "saved_at_step"
"""The key of a saved replay part that holds the online step it was saved at, which its checkpoint
must record too."""


def _save_replay(folder: RunFolder, replay: Replay, at: str = "latest", step: int | None = None) -> None:
    """A replay's parts beside the ``online_<at>`` checkpoint (what :func:`load_replay` reads),
    each with the online ``step`` it was saved at."""
    for name, arrays in replay.state_dict().items():
        _save_arrays(folder.replay_file(name, at), arrays if step is None else {**arrays, SAVED_AT: np.asarray(step)})


def load_replay(folder: RunFolder, at: str = "latest") -> dict[str, dict[str, np.ndarray]]:
    """A run folder's online replay saved beside its ``online_<at>`` checkpoint (file name ->
    arrays), as :meth:`Replay.state_dict` wrote it. A part saved at another step than the
    checkpoint (a run stopped between the two writes, or a file copied from elsewhere) is refused
    with one line; parts written before the step was stored are taken as they are."""
    checkpoint = folder.checkpoint(f"online_{at}")
    if not folder.replay_names(at):
        raise EnotoError(
            f"--resume: '{folder.path}' has {checkpoint.name} without its replay (it stopped while "
            f"saving); delete {checkpoint} to go on from the previous checkpoint's phase, or start anew"
        )
    step = int(checkpoints.read_meta(checkpoint)["extra"]["step"]) if checkpoint.exists() else None
    out = {}
    for name in folder.replay_names(at):
        with np.load(folder.replay_file(name, at)) as f:
            arrays = dict(f)
        saved = arrays.pop(SAVED_AT, None)
        if saved is not None and step is not None and int(saved) != step:
            raise EnotoError(
                f"--resume: '{folder.replay_file(name, at)}' was saved at online step {int(saved):,}, "
                f"{checkpoint.name} at step {step:,} (a stop while saving, or a file from another run); "
                f"delete {checkpoint} and the replay beside it to go on from the previous checkpoint's phase"
            )
        out[name] = arrays
    return out


def _fmt(score: float | None) -> str:
    return "n/a" if score is None else f"{score:.1f}"

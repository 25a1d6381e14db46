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
from pathlib import Path
from typing import Any, Sequence

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np

from enoto.agents import learner as learners
from enoto.data import Dataset
from enoto.errors import DivergedError, EnotoError
from enoto.replay.buffer import Replay
from enoto.run import checkpoints, interrupts
from enoto.run.evaluation import evaluate
from enoto.run.folder import RunFolder
from enoto.run.logger import CallbackLogger, MetricsLogger
from enoto.run.methods import RunConfig
from enoto.run.progress import Progress, Rate
from enoto.run.replay_files import save_replay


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
    evaluation; False: silent (:class:`enoto.run.progress.Progress`)."""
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
    loop = _OfflineLoop(states, config, ctxs, start_step)
    with interrupts.deferred():
        loop.run()
    loop.bar.close()
    loop.save_final()
    return loop.states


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
    (:meth:`_OnlineLoop.act`), step the environments and store (:meth:`_OnlineLoop.step_envs`),
    update and feed back (:meth:`_OnlineLoop.update`), log and evaluate-and-save on their
    intervals. ``saved_replays``: each seed's replay as its last checkpoint saved it (a resume).
    ``evaluate_start``: evaluate the starting agent as online step 0 (:func:`scores_the_start`
    says when)."""
    states = jax.tree_util.tree_map(lambda x: x.copy(), states)  # the loop donates its state: keep the caller's
    loop = _OnlineLoop(states, config, envs, ctxs, start_step, saved_replays)
    if start_step == 0 and evaluate_start:
        for k, ctx in enumerate(ctxs):
            ctx.evaluate(learners.unstack(loop.states, k), "online", 0, 0)
    with interrupts.deferred():
        loop.run()
    loop.bar.close()
    loop.save_final()
    return loop.states


class _Loop:
    """What both phases' loops hold and do alike: the learner, its config and the K seeds'
    stacked states and contexts, the progress bar; logging, evaluating, saving and stopping."""

    phase: str
    streams: Sequence[_Stream] = ()
    """The online loop's seeds' environments and replays (none offline)."""

    def __init__(self, states: Any, config: Any, ctxs: list[PhaseContext], step: int, total: int, unit: str):
        self.states, self.config, self.ctxs, self.step = states, config, ctxs, step
        self.run_config: RunConfig = ctxs[0].run
        self.learner = learners.learner_for(config)
        dataset = ctxs[0].dataset
        self.probes = (
            learners.stack([_fixed_dataset_batch(dataset, c.run.seed) for c in ctxs]) if dataset is not None else None
        )
        self.bar = Progress(self.phase, ctxs, total, step, unit)
        self.meter = Rate(step)

    def check_finite(self, finite: np.ndarray) -> None:
        """Stop with :class:`DivergedError` naming the first seed whose loss or parameters left the reals."""
        if not finite.all():
            self.bar.close()
            raise _diverged(self.phase, self.step, self.ctxs[int(np.argmin(finite))])

    def diagnostics(self) -> dict:
        """The (K,) diagnostics on each seed's fixed dataset batch (none without a dataset)."""
        if self.probes is None:
            return {}
        return jax.device_get(learners.diagnostics_seeds(self.learner, self.states, self.probes))

    def log_train(self, total_step: int, values: dict, extra: dict | list[dict]) -> None:
        """One train record per seed: the (K,) diagnostics' k-th entries, with ``extra`` (shared or per seed)."""
        for k, ctx in enumerate(self.ctxs):
            record = {**(extra[k] if isinstance(extra, list) else extra), **_per_seed(values, k)}
            if k == 0:
                self.bar.train(record)
            if ctx.logger:
                ctx.logger.log("train", self.phase, self.step, record, total_step=total_step)

    def evaluate_and_save(self, total_step: int, with_replay: bool) -> None:
        """Evaluate every seed and save its ``<phase>_latest`` checkpoint (and, online, its
        replay's files; not at the phase's end, which only the final checkpoint records)."""
        for k, ctx in enumerate(self.ctxs):
            result = ctx.evaluate(learners.unstack(self.states, k), self.phase, self.step, total_step)
            if k == 0:
                self.bar.evaluated(result)
        if self.phase == "offline" or with_replay:
            self.save("latest")
        if self.phase == "offline" and self.run_config.keep_offline_checkpoints:
            for ctx in self.ctxs:
                if ctx.folder is not None:
                    ctx.folder.keep_checkpoint(self.step, self.run_config.keep_offline_checkpoints)

    def save(self, at: str) -> None:
        """Each seed's ``<phase>_<at>`` checkpoint at this step and, online, its replay's files
        beside it, the replay first (a stop between the two leaves steps that disagree, refused on
        resume): "latest" is where ``--resume`` picks up; "final" lets a longer ``--online-steps``
        extend a finished run."""
        for k, ctx in enumerate(self.ctxs):
            if self.streams and ctx.folder is not None:
                save_replay(ctx.folder, self.streams[k].replay, at, step=self.step)
            extra = {"phase": self.phase, "step": self.step}
            ctx.save(f"{self.phase}_{at}", learners.unstack(self.states, k), self.config, extra)

    def save_final(self) -> None:
        self.save("final")

    def stop_if_asked(self) -> bool:
        """After a step: when a SIGTERM or Ctrl-C came (:func:`enoto.run.interrupts.requested`),
        save there, say so, and stop with ``KeyboardInterrupt``. True when a callback returned
        ``False`` (:class:`enoto.run.logger.CallbackLogger`): the loop ends the phase there, as
        after its last step."""
        signal_name = interrupts.requested()
        if signal_name is None:
            return any(getattr(c.logger, "stop_requested", False) for c in self.ctxs)
        self.bar.close()
        self.save("latest")
        folder = self.ctxs[0].folder
        where = f" in {folder.checkpoints}" if folder is not None else " (no run folder: nothing saved)"
        print(
            f"enoto: {signal_name} at {self.phase} step {self.step:,}: {self.phase}_latest saved{where}",
            file=sys.stderr,
        )
        raise KeyboardInterrupt


class _OfflineLoop(_Loop):
    """:func:`pretrain_seeds`' chunks of fused updates on the device-resident dataset."""

    phase = "offline"

    def __init__(self, states: Any, config: Any, ctxs: list[PhaseContext], start_step: int):
        super().__init__(states, config, ctxs, start_step, ctxs[0].run.offline_steps, "upd")
        dataset = ctxs[0].dataset
        assert dataset is not None  # the offline phase trains on one
        self.data = {k: jnp.asarray(v) for k, v in self.learner.dataset_arrays(config, dataset).items()}
        self.base_keys = _seed_keys(ctxs, 1)

    def run(self) -> None:
        """From the start step to the run's offline steps, in chunks that end at every log step
        and every evaluation; a SIGTERM or Ctrl-C stops it after the chunk in flight, saved there
        (:mod:`enoto.run.interrupts`)."""
        run, total = self.run_config, self.run_config.offline_steps
        self.meter = Rate(self.step)
        while self.step < total:
            next_eval = (self.step // run.offline_eval_interval + 1) * run.offline_eval_interval
            to_log = run.log_interval - self.step % run.log_interval
            chunk = min(to_log, total - self.step, next_eval - self.step)
            self.states, info = learners.update_many_seeds(
                self.learner, self.states, self.data, self.base_keys, self.config, chunk, self.step
            )
            self.step += chunk
            info = jax.device_get(info)
            self.check_finite(np.asarray(info.pop("finite")))
            self.bar.update(chunk)
            if self.step % run.log_interval == 0 or self.step == total:
                info.update(self.diagnostics())
                self.log_train(self.step - total, info, {"updates_per_sec": self.meter.rate(self.step)})
            if self.step % run.offline_eval_interval == 0 or self.step == total:
                self.evaluate_and_save(self.step - total, with_replay=False)
            if self.stop_if_asked():
                break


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


class _OnlineLoop(_Loop):
    """:func:`finetune_seeds`' environment steps: each seed's stream (environment, replay, RNG),
    the vmapped act and update calls for all seeds."""

    phase = "online"

    def __init__(
        self,
        states: Any,
        config: Any,
        envs: list[gym.Env],
        ctxs: list[PhaseContext],
        start_step: int,
        saved_replays: list[dict] | None,
    ):
        super().__init__(states, config, ctxs, start_step, ctxs[0].run.online_steps, "step")
        dataset = ctxs[0].dataset
        arrays = self.learner.dataset_arrays(config, dataset) if dataset is not None else None  # once, for every seed
        self.streams = [
            self._open_stream(k, ctx, env, arrays, saved_replays) for k, (ctx, env) in enumerate(zip(ctxs, envs))
        ]
        self.base_keys = _seed_keys(ctxs, 2)

    def _open_stream(self, k: int, ctx: PhaseContext, env: gym.Env, arrays, saved_replays) -> _Stream:
        """Seed k's stream: the learner's replay (new, or as saved for a resume), the environment
        reset with the seed."""
        rng = np.random.default_rng([ctx.run.seed, 2, self.step])
        saved = None if saved_replays is None else saved_replays[k]
        dims = self.states.observation_dim, self.states.action_dim
        try:
            replay = self.learner.make_replay(self.config, ctx.run, *dims, arrays, rng, saved)
        except ValueError as e:
            raise EnotoError(f"method '{ctx.run.method}': {e}") from None
        except KeyError as e:  # a saved replay with one of its parts gone (a stop while saving, a file removed)
            where = ctx.folder.path if ctx.folder is not None else "the run"
            raise EnotoError(
                f"--resume: the replay saved in '{where}' lacks its part {e}; delete its online_latest.ckpt "
                "and the replay beside it to go on from the previous checkpoint's phase"
            ) from None
        obs, _ = env.reset(seed=ctx.run.seed + self.step)
        return _Stream(ctx, env, replay, rng, obs, int(rng.integers(self.config.num_critics)))

    def run(self) -> None:
        """The environment steps after the start step; a SIGTERM or Ctrl-C stops it after the step
        in flight, saved there with the replays (:mod:`enoto.run.interrupts`); a callback's
        ``False`` ends it there."""
        run = self.run_config
        self.meter = Rate(self.step)  # after the start's evaluation: env steps/s of the loop alone
        updates, actions, infos = 0, None, []
        for step in range(self.step + 1, run.online_steps + 1):
            self.step = step
            if actions is None:  # else the previous step's update call computed them
                actions = self.act(_fold_in_seeds(self.base_keys, step))
            self.step_envs(actions)
            actions = None
            if step > run.learning_starts and all(st.replay.ready() for st in self.streams):
                act_next = step < run.online_steps and step + 1 > run.random_steps
                new, actions = self.update(act_next)
                infos += new
                first_update, updates = updates == 0, updates + len(new)
            else:
                first_update = False
            self.bar.update(1)
            if first_update:
                self.bar.restart()
            if step % run.log_interval == 0 or step == run.online_steps:
                self.log(infos, updates)
                infos = []
            if step % run.online_eval_interval == 0 or step == run.online_steps:
                self.evaluate_and_save(step, with_replay=step < run.online_steps)
            if step < run.online_steps and self.stop_if_asked():
                break

    def log(self, infos: list[dict], updates: int) -> None:
        """The train records of a log interval: the updates' mean diagnostics, each seed's counts."""
        means = _mean_infos(infos)
        means.update(self.diagnostics())
        extra = [
            {
                "updates": updates,
                "buffer_size": len(st.replay),
                "env_steps_per_sec": self.meter.rate(self.step),
                **({"train_return": st.last_return} if st.last_return is not None else {}),
            }
            for st in self.streams
        ]
        self.log_train(self.step, means, extra)

    def act(self, keys: jax.Array) -> np.ndarray:
        """(K, act) actions: uniform during the ``random_steps`` warm-up, else the learner's
        exploring actions (UCB, OAC, Bootstrapped DQN's head, or the policy's sample)."""
        if self.step <= self.run_config.random_steps:
            dim = self.states.action_dim
            return np.stack([st.rng.uniform(-1.0, 1.0, size=dim).astype(np.float32) for st in self.streams])
        obs = jnp.asarray(np.stack([st.obs for st in self.streams]), jnp.float32)
        heads = jnp.asarray([st.head for st in self.streams])
        return np.asarray(learners.explore_actions(self.learner, self.states, obs, keys, heads, self.config))

    def step_envs(self, actions: np.ndarray) -> None:
        """One environment step per seed, stored in its replay; a truncation bootstraps (d = 0).
        Each finished exploration episode is one ``episode`` record (its return, length and how it
        ended)."""
        for st, action in zip(self.streams, actions):
            next_obs, reward, terminated, truncated, _ = st.env.step(action)
            st.replay.add(st.obs, action, reward, next_obs, terminated)
            st.episode_return += float(reward)
            st.episode_length += 1
            st.obs = next_obs
            if terminated or truncated:
                st.replay.end_episode()
                if st.ctx.logger is not None:
                    record = {"return": st.episode_return, "length": st.episode_length, "terminated": bool(terminated)}
                    st.ctx.logger.log("episode", "online", self.step, record, total_step=self.step)
                st.episode_length = 0
                st.last_return, st.episode_return = st.episode_return, 0.0
                st.obs, _ = st.env.reset()
                st.head = int(st.rng.integers(self.config.num_critics))

    def update(self, act_next: bool) -> tuple[list, np.ndarray | None]:
        """``utd_ratio`` updates, each on one batch per seed drawn by its replay, whose
        ``feedback_keys`` outputs of the update go back to it (Balanced Replay's priorities);
        returns each update's diagnostics and, when ``act_next``, the next step's (K, act)
        exploring actions, computed in the last update's call
        (``learners.update_and_explore_seeds``: one call and one transfer back per step)."""
        streams, infos, actions = self.streams, [], None
        obs = np.stack([st.obs for st in streams]).astype(np.float32)  # the next step's, for the last update's call
        heads = np.asarray([st.head for st in streams])
        feedback_keys = streams[0].replay.feedback_keys
        utd = self.run_config.utd_ratio
        for u in range(utd):
            batches, handles = zip(*[st.replay.sample(self.config.batch_size) for st in streams])
            batch = {key: np.stack([b[key] for b in batches]) for key in batches[0]}
            explore = u == utd - 1  # also when ``act_next`` is not: one compiled variant fewer
            self.states, info, actions = learners.update_and_explore_seeds(
                self.learner, self.states, batch, self.base_keys, self.step, u, obs, heads, self.config, explore
            )
            outputs = {key: info.pop(key) for key in feedback_keys}
            finite, actions, outputs = jax.device_get((info.pop("finite"), actions if act_next else None, outputs))
            self.check_finite(np.asarray(finite))
            for k, (st, handle) in enumerate(zip(streams, handles)):
                if feedback_keys:
                    st.replay.feedback(handle, {key: np.asarray(v)[k] for key, v in outputs.items()})
            infos.append(info)
        return infos, actions


def _mean_infos(infos: list[dict]) -> dict:
    if not infos:
        return {}
    stacked = jax.device_get(infos)
    return {name: np.mean([i[name] for i in stacked], axis=0) for name in stacked[0] if name != "finite"}

"""Training loops: offline pre-training on a dataset, online fine-tuning in an environment.

Both loops are plain Python around jitted pure steps. Offline, ``log_interval`` updates are
fused into one ``lax.scan`` on the device-resident dataset. Online, each environment step is
followed (after ``learning_starts`` steps) by ``utd_ratio`` jitted updates on batches sampled
from the replay buffer on the host.

Each phase evaluates every ``*_eval_interval`` steps and at its end, checkpoints the agent
at every evaluation (``checkpoints/<phase>_latest.ckpt``, plus the online replay buffer) and at
the end (``<phase>_final.ckpt``), and stops with :class:`DivergedError` as soon as a loss or a
parameter is NaN or infinite, leaving the last good checkpoint in place.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from enoto import checkpoints
from enoto.agents import learner as learners
from enoto.balanced_replay import BalancedReplay
from enoto.data import Dataset
from enoto.data.dataset import returns_to_go
from enoto.errors import DivergedError, EnotoError
from enoto.evaluation import evaluate
from enoto.exploration import bootstrap_masks
from enoto.logger import MetricsLogger
from enoto.methods import RunConfig
from enoto.replay import ReplayBuffer, sample_mixed
from enoto.run_folder import RunFolder

@dataclasses.dataclass
class PhaseContext:
    """What both loops share: where to write, how to evaluate, whether to show progress."""

    run: RunConfig
    logger: MetricsLogger | None
    folder: RunFolder | None
    """Where checkpoints go (none for an in-memory API run)."""
    eval_env: gym.Env
    dataset: Dataset | None
    progress: bool = True
    dataset_metadata: dict | None = None
    last_eval: dict | None = None
    """The latest evaluation of either loop (each phase ends with one)."""

    def evaluate(self, state: Any, phase: str, step: int, total_step: int) -> dict:
        result = evaluate(state, self.eval_env, self.run.eval_episodes, seed=self.run.eval_seed,
                          env_id=self.run.env_id, metadata=self.dataset_metadata)
        self.last_eval = result
        if self.logger is not None:
            self.logger.log("eval", phase, step, result, total_step=total_step)
        return result

    def save(self, name: str, state: Any, config: Any, extra: dict) -> Path | None:
        if self.folder is None:
            return None
        return checkpoints.save(self.folder.checkpoint(name), state, config, extra)


def _diverged(phase: str, step: int, ctx: PhaseContext) -> DivergedError:
    where = f"; last good checkpoint in {ctx.folder.checkpoints}" if ctx.folder else ""
    return DivergedError(f"{phase} phase diverged at step {step}: a loss or parameter became NaN or infinite{where}")


def _fixed_dataset_batch(dataset: Dataset | None, seed: int, size: int = 1024) -> dict | None:
    if dataset is None:
        return None
    idx = np.random.default_rng(seed).choice(len(dataset), size=min(size, len(dataset)), replace=False)
    return {k: jnp.asarray(v[idx]) for k, v in dataset.transitions().items()}


def pretrain(state: Any, config: Any, ctx: PhaseContext, start_step: int = 0) -> Any:
    """Offline phase of one seed (:func:`pretrain_seeds` with K = 1)."""
    return learners.unstack(pretrain_seeds(learners.stack([state]), config, [ctx], start_step), 0)


def finetune(state: Any, config: Any, env: gym.Env, ctx: PhaseContext, start_step: int = 0,
             buffer: ReplayBuffer | None = None) -> Any:
    """Online phase of one seed (:func:`finetune_seeds` with K = 1)."""
    buffers = None if buffer is None else [buffer]
    return learners.unstack(finetune_seeds(learners.stack([state]), config, [env], [ctx], start_step, buffers), 0)


def _seed_keys(ctxs: list[PhaseContext], phase: int) -> jax.Array:
    return jnp.stack([jax.random.fold_in(jax.random.PRNGKey(c.run.seed), phase) for c in ctxs])  # (K, 2)


_fold_in_seeds = jax.jit(learners.fold_in_seeds)


def _per_seed(values: dict, k: int) -> dict:
    return {name: float(np.asarray(v)[k]) for name, v in values.items()}


def pretrain_seeds(states: Any, config: Any, ctxs: list[PhaseContext],
                   start_step: int = 0) -> Any:
    """Offline phase: ``run.offline_steps`` gradient steps on the dataset, for K seeds stacked
    along the state's leading axis (one context each; the loop settings are shared). Updates
    run in fused chunks of ``log_interval`` that end at every evaluation."""
    run, dataset = ctxs[0].run, ctxs[0].dataset
    learner = learners.learner_for(config)
    data = {k: jnp.asarray(v) for k, v in dataset_arrays(dataset, learner, config).items()}
    probes = learners.stack([_fixed_dataset_batch(dataset, c.run.seed) for c in ctxs])
    base_keys = _seed_keys(ctxs, 1)
    total, step = run.offline_steps, start_step
    bar = _bar("offline", ctxs, total, step, "upd")
    meter = _Rate(step)
    while step < total:
        next_eval = (step // run.offline_eval_interval + 1) * run.offline_eval_interval
        chunk = min(run.log_interval, total - step, next_eval - step)
        states, info = learners.update_many_seeds(learner, states, data, _fold_in_seeds(base_keys, step), config, chunk)
        step += chunk
        info = jax.device_get(info)
        _check_finite(np.asarray(info.pop("finite")), "offline", step, ctxs, bar)
        bar.update(chunk)
        if step % run.log_interval == 0 or step == total:
            info.update(jax.device_get(learners.diagnostics_seeds(learner, states, probes)))
            _log_train(ctxs, "offline", step, step - total, info, {"updates_per_sec": meter.rate(step)}, bar)
        if step % run.offline_eval_interval == 0 or step == total:
            _evaluate_and_save(states, config, ctxs, "offline", step, step - total, bar)
    bar.close()
    _save_final(states, config, ctxs, "offline", step)
    return states


@dataclasses.dataclass
class _Stream:
    """One seed's side of the online loop: its environment, buffer, RNG and episode in flight."""

    ctx: PhaseContext
    env: gym.Env
    buffer: ReplayBuffer
    rng: np.random.Generator
    obs: np.ndarray
    head: int
    """The member Bootstrapped DQN follows in the current episode."""
    episode_return: float = 0.0
    last_return: float | None = None
    pending: list = dataclasses.field(default_factory=list)
    """The episode in flight, for learners that store it whole (with its returns-to-go)."""
    balanced: BalancedReplay | None = None
    """Balanced Replay's priorities over the dataset and this buffer, for learners that use it."""


def finetune_seeds(
    states: Any,
    config: Any,
    envs: list[gym.Env],
    ctxs: list[PhaseContext],
    start_step: int = 0,
    buffers: list[ReplayBuffer] | None = None,
) -> Any:
    """Online phase: ``run.online_steps`` environment steps, updating after ``learning_starts``,
    for K seeds stacked along the state's leading axis, each with its own environment, replay
    buffer and context; acting and updating are one vmapped call for all seeds. Each step:
    act (:func:`_act`), step the environments (:func:`_step_envs`), update (:func:`_update`),
    log and evaluate-and-save on their intervals."""
    run, dataset = ctxs[0].run, ctxs[0].dataset
    learner = learners.learner_for(config)
    states = jax.tree_util.tree_map(lambda x: x.copy(), states)  # the loop donates its state: keep the caller's
    arrays = dataset_arrays(dataset, learner, config) if dataset is not None else None  # once, for every seed
    offline_data = arrays if run.offline_ratio > 0 else None
    probes = learners.stack([_fixed_dataset_batch(dataset, c.run.seed) for c in ctxs]) if dataset is not None else None
    streams = _open_streams(states, config, learner, envs, ctxs, start_step, buffers, arrays)
    base_keys = _seed_keys(ctxs, 2)
    infos: list[dict] = []
    bar = _bar("online", ctxs, run.online_steps, start_step, "step")
    if start_step == 0 and not run.pretrained:
        for k, st in enumerate(streams):
            st.ctx.evaluate(learners.unstack(states, k), "online", 0, 0)
    meter, updates, actions = _Rate(start_step), 0, None
    for step in range(start_step + 1, run.online_steps + 1):
        if actions is None:  # else the previous step's update call computed them
            actions = _act(learner, states, streams, step, _fold_in_seeds(base_keys, step), config)
        _step_envs(streams, actions, learner, config)
        actions = None
        if step > run.learning_starts and (offline_data is not None or all(len(st.buffer) for st in streams)):
            act_next = step < run.online_steps and step + 1 > run.random_steps
            states, new, actions = _update(learner, states, streams, offline_data, base_keys, config, step, bar, act_next)
            infos += new
            updates += len(new)
        bar.update(1)
        if step % run.log_interval == 0 or step == run.online_steps:
            means = _mean_infos(infos)
            infos = []
            if probes is not None:
                means.update(jax.device_get(learners.diagnostics_seeds(learner, states, probes)))
            extra = [{"updates": updates, "buffer_size": len(st.buffer), "env_steps_per_sec": meter.rate(step),
                      **({"train_return": st.last_return} if st.last_return is not None else {})} for st in streams]
            _log_train(ctxs, "online", step, step, means, extra, None)
        if step % run.online_eval_interval == 0 or step == run.online_steps:
            _evaluate_and_save(states, config, ctxs, "online", step, step, bar,
                               streams=streams if step < run.online_steps else None)
    bar.close()
    _save_final(states, config, ctxs, "online", run.online_steps)
    return states


def _open_streams(states, config, learner, envs, ctxs, start_step, buffers, arrays) -> list[_Stream]:
    """Each seed's stream: the given buffer (a resume), or a new one that holds the dataset when
    ``online_buffer`` is "offline"; the environment reset with the seed."""
    run = ctxs[0].run
    num_masks, extra_keys = learner.num_masks(config), learner.extra_keys(config)
    streams = []
    for k, (ctx, env) in enumerate(zip(ctxs, envs)):
        rng = np.random.default_rng([ctx.run.seed, 2, start_step])
        if buffers is not None:
            buffer = buffers[k]
        else:
            buffer = ReplayBuffer(run.buffer_capacity, states.observation_dim, states.action_dim, num_masks, extra_keys)
            if run.online_buffer == "offline" and arrays is not None:
                seed_data = dict(arrays)
                if num_masks:
                    seed_data["masks"] = bootstrap_masks(rng, len(arrays["rewards"]), num_masks)
                buffer.extend(seed_data)
        obs, _ = env.reset(seed=ctx.run.seed + start_step)
        streams.append(_Stream(ctx, env, buffer, rng, obs, int(rng.integers(config.num_critics)),
                               balanced=_balanced_replay(learner, config, ctx, arrays, buffer, resumed=buffers is not None)))
    return streams


def _balanced_replay(learner, config, ctx: PhaseContext, arrays, buffer: ReplayBuffer, resumed: bool):
    """The stream's Balanced Replay when the learner draws its batches that way (priorities
    restored from the run folder on a resume)."""
    if learner.replay(config) != "balanced":
        return None
    if arrays is None:
        raise EnotoError(f"method '{ctx.run.method}' samples with Balanced Replay, which needs the offline dataset")
    replay = BalancedReplay(arrays, buffer, config.init_online_fraction)
    if resumed and ctx.folder is not None and ctx.folder.priorities.exists():
        with np.load(ctx.folder.priorities) as f:
            replay.load_state_dict(dict(f))
    return replay


def _act(learner, states, streams: list[_Stream], step: int, keys: jax.Array, config) -> np.ndarray:
    """(K, act) actions: uniform during the ``random_steps`` warm-up, else the learner's
    exploring actions (UCB, OAC, Bootstrapped DQN's head, or the policy's sample)."""
    if step <= streams[0].ctx.run.random_steps:
        return np.stack([st.rng.uniform(-1.0, 1.0, size=states.action_dim).astype(np.float32) for st in streams])
    obs = jnp.asarray(np.stack([st.obs for st in streams]), jnp.float32)
    heads = jnp.asarray([st.head for st in streams])
    return np.asarray(learners.explore_actions(learner, states, obs, keys, heads, config))


def _step_envs(streams: list[_Stream], actions: np.ndarray, learner, config) -> None:
    """One environment step per seed, stored in its buffer (a whole episode at its end, with its
    returns-to-go, for learners that read them); a truncation bootstraps (d = 0)."""
    num_masks, whole_episodes = learner.num_masks(config), "returns_to_go" in learner.extra_keys(config)
    for st, action in zip(streams, actions):
        next_obs, reward, terminated, truncated, _ = st.env.step(action)
        mask = bootstrap_masks(st.rng, 1, num_masks)[0] if num_masks else None
        if whole_episodes:
            st.pending.append((st.obs, action, reward, next_obs, float(terminated), mask))
        else:
            slot = st.buffer.cursor
            st.buffer.add(st.obs, action, reward, next_obs, terminated, mask)
            if st.balanced is not None:
                st.balanced.added(slot)
        st.episode_return += float(reward)
        st.obs = next_obs
        if terminated or truncated:
            if st.pending:
                st.buffer.extend(_episode_with_returns(st.pending, config.discount))
                st.pending = []
            st.last_return, st.episode_return = st.episode_return, 0.0
            st.obs, _ = st.env.reset()
            st.head = int(st.rng.integers(config.num_critics))


def _update(learner, states, streams: list[_Stream], offline_data, base_keys, config, step: int, bar,
            act_next: bool) -> tuple[Any, list, np.ndarray | None]:
    """``utd_ratio`` updates, each on one batch per seed (mixed with the dataset at
    ``offline_ratio``, or drawn by Balanced Replay, whose priorities the update returns);
    returns the new states, each update's diagnostics and, when ``act_next``, the next step's
    (K, act) exploring actions, computed in the last update's call
    (``learners.update_and_explore_seeds``: one call and one transfer back per step)."""
    run, infos, actions = streams[0].ctx.run, [], None
    obs = np.stack([st.obs for st in streams]).astype(np.float32)  # the next step's, for the last update's call
    heads = np.asarray([st.head for st in streams])
    for u in range(run.utd_ratio):
        if streams[0].balanced is not None:
            drawn = [st.balanced.sample(st.rng, config.batch_size) for st in streams]
            batches = [{**b, **st.balanced.ratio_batches(st.rng, config.batch_size)} for st, (b, _) in zip(streams, drawn)]
        else:
            batches = [sample_mixed(st.rng, st.buffer, offline_data, config.batch_size, run.offline_ratio) for st in streams]
        batch = {key: np.stack([b[key] for b in batches]) for key in batches[0]}
        explore = u == run.utd_ratio - 1  # also when ``act_next`` is not: one compiled variant fewer
        states, info, actions = learners.update_and_explore_seeds(learner, states, batch, base_keys, step, u, obs, heads,
                                                                  config, explore)
        finite, actions, priorities = jax.device_get((info.pop("finite"), actions if act_next else None,
                                                      info.pop("priorities", None)))
        _check_finite(np.asarray(finite), "online", step, [st.ctx for st in streams], bar)
        if priorities is not None:  # (K, B)
            for k, (st, (_, leaves)) in enumerate(zip(streams, drawn)):
                st.balanced.update(leaves, priorities[k])
        infos.append(info)
    return states, infos, actions


# --- steps both loops share -------------------------------------------------------------------


def _bar(phase: str, ctxs: list[PhaseContext], total: int, initial: int, unit: str):
    desc = phase if len(ctxs) == 1 else f"{phase} ×{len(ctxs)} seeds"
    return tqdm(total=total, initial=initial, desc=desc, unit=unit, disable=not ctxs[0].progress, dynamic_ncols=True)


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
        if k == 0 and bar is not None and "critic_loss" in record:
            bar.set_postfix(critic=f"{record['critic_loss']:.3g}", q=f"{record.get('dataset_q', float('nan')):.3g}")
        if ctx.logger:
            ctx.logger.log("train", phase, step, record, total_step=total_step)


def _evaluate_and_save(states, config, ctxs, phase: str, step: int, total_step: int, bar,
                       streams: list[_Stream] | None = None) -> None:
    """Evaluate every seed and save its ``<phase>_latest`` checkpoint (and, online, its buffer
    and priorities: ``streams`` is None at the phase's end, which only the final checkpoint records)."""
    for k, ctx in enumerate(ctxs):
        state = learners.unstack(states, k)
        result = ctx.evaluate(state, phase, step, total_step)
        if phase == "offline" or streams is not None:
            ctx.save(f"{phase}_latest", state, config, {"phase": phase, "step": step})
        if streams is not None and ctx.folder is not None:
            _save_arrays(ctx.folder.buffer, streams[k].buffer.state_dict())
            if streams[k].balanced is not None:
                _save_arrays(ctx.folder.priorities, streams[k].balanced.state_dict())
    bar.set_postfix(score=_fmt(result["normalized_score"]), ret=f"{result['return']:.0f}")


def _save_final(states, config, ctxs, phase: str, step: int) -> None:
    for k, ctx in enumerate(ctxs):
        ctx.save(f"{phase}_final", learners.unstack(states, k), config, {"phase": phase, "step": step})


def dataset_arrays(dataset: Dataset, learner: learners.Learner, config: Any) -> dict[str, np.ndarray]:
    """The dataset's transitions with the extra columns the learner reads: ``returns_to_go``
    computed along the dataset's own episodes (docs/algorithms.md, "Cal-QL")."""
    arrays = dataset.transitions()
    if "returns_to_go" in learner.extra_keys(config):
        arrays["returns_to_go"] = returns_to_go(dataset.rewards, dataset.terminals, dataset.episode_ids, config.discount)
    return arrays


def _episode_with_returns(steps: list, discount: float) -> dict[str, np.ndarray]:
    """An ended online episode as buffer columns, with its returns-to-go (no bootstrap at a
    timeout, as for the dataset)."""
    obs, actions, rewards, next_obs, terminals, masks = zip(*steps)
    rewards, terminals = np.asarray(rewards, np.float32), np.asarray(terminals, np.float32)
    out = {"observations": np.asarray(obs, np.float32), "actions": np.asarray(actions, np.float32), "rewards": rewards,
           "next_observations": np.asarray(next_obs, np.float32), "terminals": terminals,
           "returns_to_go": returns_to_go(rewards, terminals, np.zeros(len(rewards), np.int64), discount)}
    if masks[0] is not None:
        out["masks"] = np.asarray(masks, np.float32)
    return out


def _save_arrays(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write an .npz atomically (a crash leaves the previous file)."""
    tmp = path.with_name(path.stem + ".partial.npz")
    np.savez(tmp, **arrays)
    tmp.replace(path)


def load_buffer(path: Path, capacity: int, obs_dim: int, act_dim: int) -> ReplayBuffer:
    with np.load(path) as f:
        state = dict(f)
    buffer = ReplayBuffer(capacity, obs_dim, act_dim, state["masks"].shape[1] if "masks" in state else 0)
    buffer.load_state_dict(state)
    return buffer


def _fmt(score: float | None) -> str:
    return "n/a" if score is None else f"{score:.1f}"

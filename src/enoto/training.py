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

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from enoto import checkpoints
from enoto.agents import sacn
from enoto.data import Dataset
from enoto.errors import DivergedError
from enoto.evaluation import evaluate
from enoto.exploration import bootstrap_masks
from enoto.logger import MetricsLogger
from enoto.methods import RunConfig
from enoto.replay import ReplayBuffer, sample_mixed

@dataclasses.dataclass
class PhaseContext:
    """What both loops share: where to write, how to evaluate, whether to show progress."""

    run: RunConfig
    logger: MetricsLogger | None
    checkpoint_dir: Path | None
    eval_env: gym.Env
    dataset: Dataset | None
    progress: bool = True
    dataset_metadata: dict | None = None
    last_eval: dict | None = None
    """The latest evaluation of either loop (each phase ends with one)."""

    def evaluate(self, state: sacn.AgentState, phase: str, step: int, total_step: int) -> dict:
        result = evaluate(state, self.eval_env, self.run.eval_episodes, seed=10_000 + self.run.seed,
                          env_id=self.run.env_id, metadata=self.dataset_metadata)
        self.last_eval = result
        if self.logger is not None:
            self.logger.log("eval", phase, step, result, total_step=total_step)
        return result

    def save(self, name: str, state: sacn.AgentState, config: sacn.SACNConfig, extra: dict) -> Path | None:
        if self.checkpoint_dir is None:
            return None
        return checkpoints.save(self.checkpoint_dir / f"{name}.ckpt", state, config, extra)


def _diverged(phase: str, step: int, ctx: PhaseContext) -> DivergedError:
    where = f"; last good checkpoint in {ctx.checkpoint_dir}" if ctx.checkpoint_dir else ""
    return DivergedError(f"{phase} phase diverged at step {step}: a loss or parameter became NaN or infinite{where}")


def _fixed_dataset_batch(dataset: Dataset | None, seed: int, size: int = 1024) -> dict | None:
    if dataset is None:
        return None
    idx = np.random.default_rng(seed).choice(len(dataset), size=min(size, len(dataset)), replace=False)
    return {k: jnp.asarray(v[idx]) for k, v in dataset.transitions().items()}


def pretrain(state: sacn.AgentState, config: sacn.SACNConfig, ctx: PhaseContext, start_step: int = 0) -> sacn.AgentState:
    """Offline phase: ``run.offline_steps`` gradient steps on ``ctx.dataset``."""
    run, dataset = ctx.run, ctx.dataset
    data = {k: jnp.asarray(v) for k, v in dataset.transitions().items()}
    probe = _fixed_dataset_batch(dataset, run.seed)
    base_key = jax.random.fold_in(jax.random.PRNGKey(run.seed), 1)
    total = run.offline_steps
    step = start_step
    bar = tqdm(total=total, initial=step, desc="offline", unit="upd", disable=not ctx.progress, dynamic_ncols=True)
    t0, steps0 = time.perf_counter(), step
    while step < total:
        next_eval = (step // run.offline_eval_interval + 1) * run.offline_eval_interval
        chunk = min(run.log_interval, total - step, next_eval - step)
        state, info = sacn.update_many(state, data, jax.random.fold_in(base_key, step), config, chunk)
        step += chunk
        info = jax.device_get(info)
        if not bool(info.pop("finite")):
            bar.close()
            raise _diverged("offline", step, ctx)
        bar.update(chunk)
        if step % run.log_interval == 0 or step == total:
            values = {**info, **jax.device_get(sacn.diagnostics(state, probe)),
                      "updates_per_sec": (step - steps0) / max(time.perf_counter() - t0, 1e-9)}
            bar.set_postfix(critic=f"{values['critic_loss']:.3g}", q=f"{values['dataset_q']:.3g}")
            if ctx.logger:
                ctx.logger.log("train", "offline", step, values, total_step=step - total)
        if step % run.offline_eval_interval == 0 or step == total:
            result = ctx.evaluate(state, "offline", step, step - total)
            bar.set_postfix(score=_fmt(result["normalized_score"]), ret=f"{result['return']:.0f}")
            ctx.save("offline_latest", state, config, {"phase": "offline", "step": step})
    bar.close()
    ctx.save("offline_final", state, config, {"phase": "offline", "step": step})
    return state


def finetune(
    state: sacn.AgentState,
    config: sacn.SACNConfig,
    env: gym.Env,
    ctx: PhaseContext,
    start_step: int = 0,
    buffer: ReplayBuffer | None = None,
) -> sacn.AgentState:
    """Online phase: ``run.online_steps`` environment steps, updating after ``learning_starts``."""
    run, dataset = ctx.run, ctx.dataset
    obs_dim, act_dim = state.observation_dim, state.action_dim
    num_masks = config.num_critics if config.bootstrap_masks else 0
    rng = np.random.default_rng([run.seed, 2, start_step])
    if buffer is None:
        buffer = ReplayBuffer(run.buffer_capacity, obs_dim, act_dim, num_masks)
        if run.online_buffer == "offline" and dataset is not None:
            seed_data = dataset.transitions()
            if num_masks:
                seed_data["masks"] = bootstrap_masks(rng, len(dataset), num_masks)
            buffer.extend(seed_data)
    offline_data = dataset.transitions() if (dataset is not None and run.offline_ratio > 0) else None
    probe = _fixed_dataset_batch(dataset, run.seed)
    base_key = jax.random.fold_in(jax.random.PRNGKey(run.seed), 2)
    obs, _ = env.reset(seed=run.seed + start_step)
    head = int(rng.integers(config.num_critics))  # the member Bootstrapped DQN follows this episode
    episode_return, episode_len, last_return = 0.0, 0, None
    infos: list[dict] = []
    bar = tqdm(total=run.online_steps, initial=start_step, desc="online", unit="step", disable=not ctx.progress,
               dynamic_ncols=True)
    if start_step == 0 and not run.pretrained:
        ctx.evaluate(state, "online", 0, 0)
    t0, step0, updates = time.perf_counter(), start_step, 0
    for step in range(start_step + 1, run.online_steps + 1):
        key = jax.random.fold_in(base_key, step)
        if step <= run.random_steps:
            action = rng.uniform(-1.0, 1.0, size=act_dim).astype(np.float32)
        else:
            action = sacn.explore_action(state, obs, key, config, head)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        mask = bootstrap_masks(rng, 1, num_masks)[0] if num_masks else None
        buffer.add(obs, action, reward, next_obs, terminated, mask)  # truncation bootstraps: d = 0
        episode_return += float(reward)
        episode_len += 1
        obs = next_obs
        if terminated or truncated:
            last_return, episode_return, episode_len = episode_return, 0.0, 0
            obs, _ = env.reset()
            head = int(rng.integers(config.num_critics))
        if step > run.learning_starts:
            for u in range(run.utd_ratio):
                batch = sample_mixed(rng, buffer, offline_data, config.batch_size, run.offline_ratio)
                state, info = sacn.update_jit(state, batch, jax.random.fold_in(key, 1000 + u), config)
                if not bool(info["finite"]):
                    bar.close()
                    raise _diverged("online", step, ctx)
                infos.append(info)
                updates += 1
        bar.update(1)
        if step % run.log_interval == 0 or step == run.online_steps:
            values = {"updates": updates, "buffer_size": len(buffer),
                      "env_steps_per_sec": (step - step0) / max(time.perf_counter() - t0, 1e-9)}
            if last_return is not None:
                values["train_return"] = last_return
            if infos:
                stacked = jax.device_get(infos)
                values.update({k: float(np.mean([i[k] for i in stacked])) for k in stacked[0] if k != "finite"})
                infos = []
            if probe is not None:
                values.update(jax.device_get(sacn.diagnostics(state, probe)))
            if ctx.logger:
                ctx.logger.log("train", "online", step, values, total_step=step)
        if step % run.online_eval_interval == 0 or step == run.online_steps:
            result = ctx.evaluate(state, "online", step, step)
            bar.set_postfix(score=_fmt(result["normalized_score"]), ret=f"{result['return']:.0f}")
            if step < run.online_steps:
                ctx.save("online_latest", state, config, {"phase": "online", "step": step})
                if ctx.checkpoint_dir is not None:
                    _save_buffer(ctx.checkpoint_dir / "online_buffer.npz", buffer)
    bar.close()
    ctx.save("online_final", state, config, {"phase": "online", "step": run.online_steps})
    return state


def _save_buffer(path: Path, buffer: ReplayBuffer) -> None:
    tmp = path.with_name(path.stem + ".partial.npz")
    np.savez(tmp, **buffer.state_dict())
    tmp.replace(path)


def load_buffer(path: Path, capacity: int, obs_dim: int, act_dim: int) -> ReplayBuffer:
    with np.load(path) as f:
        state = dict(f)
    buffer = ReplayBuffer(capacity, obs_dim, act_dim, state["masks"].shape[1] if "masks" in state else 0)
    buffer.load_state_dict(state)
    return buffer


def _fmt(score: float | None) -> str:
    return "n/a" if score is None else f"{score:.1f}"

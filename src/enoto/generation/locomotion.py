"""D4RL-style datasets generated on Gymnasium v5 tasks, by D4RL's own recipe (docs/algorithms.md, "Datasets").

One SAC behaviour-training run per task and seed keeps policy snapshots (each with its
evaluated return) and its replay buffer; from it:
- ``expert``: stochastic-policy samples of the final snapshot;
- ``medium``: stochastic-policy samples of the snapshot whose return is nearest one third of
  the expert's;
- ``medium-replay``: the behaviour run's replay buffer up to the medium snapshot;
- ``medium-expert``: medium followed by expert;
- ``random``: a uniform policy.
Episodes cap at 1,000 steps; the last step of a capped episode is a timeout, never a terminal.
Files are written in the D4RL HDF5 layout with the recipe in ``metadata/*``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from enoto.agents import learner as learners
from enoto.choices import DATASET_KINDS
from enoto.data.d4rl import from_arrays, write_hdf5
from enoto.ensemble.networks import tanh_gaussian_sample
from enoto.envs import TASKS, make_env, normalized_score
from enoto.errors import DATA_GO_ON, EnotoError, write_or_explain, write_text
from enoto.generation.provenance import versions
from enoto.machine.cores import usable_cores
from enoto.replay.buffer import ReplayBuffer
from enoto.run import checkpoints
from enoto.run.evaluation import evaluate

KINDS = DATASET_KINDS


@dataclasses.dataclass(frozen=True)
class GenerationConfig:
    """Sizes of the behaviour run and of the sampled datasets."""

    behaviour_steps: int
    """Environment steps of the SAC behaviour-training run."""
    snapshot_interval: int
    """Keep (and evaluate) a policy snapshot every this many steps."""
    transitions: int
    """Transitions sampled for random, medium and expert (medium-expert has twice as many)."""
    hidden_dims: tuple[int, ...] = (256, 256)
    """Behaviour SAC's hidden layers."""
    learning_starts: int = 5000
    """Uniform random actions (and no updates) for the first steps of the behaviour run."""
    eval_episodes: int = 5
    """Episodes evaluating each snapshot."""


GENERATION_PRESETS = {
    "smoke": GenerationConfig(
        behaviour_steps=600,
        snapshot_interval=200,
        transitions=500,
        hidden_dims=(32, 32),
        learning_starts=200,
        eval_episodes=1,
    ),
    "demo": GenerationConfig(behaviour_steps=60_000, snapshot_interval=5000, transitions=40_000),
    "cpu": GenerationConfig(behaviour_steps=300_000, snapshot_interval=10_000, transitions=200_000),
    "paper": GenerationConfig(
        behaviour_steps=1_000_000,
        snapshot_interval=50_000,
        transitions=1_000_000,
        hidden_dims=(256, 256),
        learning_starts=10_000,
        eval_episodes=10,
    ),
}


def parse_name(name: str) -> tuple[str, str, str]:
    """'hopper-medium-replay-v5' -> ('hopper', 'medium-replay', 'Hopper-v5')."""
    m = re.fullmatch(r"([a-z0-9]+)-(random|medium|medium-replay|expert|medium-expert)-v5", name)
    if not m or m.group(1) not in TASKS:
        from enoto.data import download

        if name in download.d4rl_urls():
            raise EnotoError(
                f"'{name}' is D4RL's dataset, which enoto does not generate: use --dataset "
                f"{download.D4RL_PREFIX}{name} (downloaded once); `data make` makes the -v5 names"
            )
        raise EnotoError(
            f"unknown dataset name '{name}'; expected {{{','.join(TASKS)}}}-{{{','.join(KINDS)}}}-v5 "
            "or pointmaze-{umaze,medium,large}-v3"
        )
    return m.group(1), m.group(2), TASKS[m.group(1)]


BEHAVIOUR_LEARNER = "sacn"
"""The behaviour run's learner (N = 2, MinQ: SAC), reached through the registry."""


@jax.jit
def _sample_with_log_prob(state: Any, obs: jax.Array, key: jax.Array):
    mean, log_std = state.actor.apply_fn(state.actor.params, obs)
    return tanh_gaussian_sample(key, mean, log_std)


class _Recorder:
    """Per-step arrays in the D4RL layout."""

    def __init__(self) -> None:
        self.rows: dict[str, list] = {
            k: []
            for k in (
                "observations",
                "actions",
                "rewards",
                "next_observations",
                "terminals",
                "timeouts",
                "infos/qpos",
                "infos/qvel",
                "infos/action_log_probs",
            )
        }

    def add(self, env, obs, action, log_prob, reward, next_obs, terminated, truncated):
        data = env.unwrapped.data
        r = self.rows
        r["observations"].append(obs)
        r["actions"].append(action)
        r["rewards"].append(reward)
        r["next_observations"].append(next_obs)
        r["terminals"].append(bool(terminated))
        r["timeouts"].append(bool(truncated and not terminated))
        r["infos/qpos"].append(np.array(data.qpos))
        r["infos/qvel"].append(np.array(data.qvel))
        r["infos/action_log_probs"].append(log_prob)

    def __len__(self):
        return len(self.rows["rewards"])

    def arrays(self) -> dict[str, np.ndarray]:
        out = {k: np.asarray(v) for k, v in self.rows.items()}
        if len(out["timeouts"]):
            _cut_ends_episode(out)
        for k, v in out.items():
            if v.dtype == np.float64:
                out[k] = v.astype(np.float32)
        return out


def train_behaviour(env_id: str, cfg: GenerationConfig, seed: int, progress: bool = True) -> dict[str, Any]:
    """SAC (N = 2, MinQ, the paper's learning rates but 3e-4 for the actor as in standard SAC)
    on the task; returns the snapshots, their returns, and the replay buffer as a recorder."""
    env, eval_env = make_env(env_id, seed=seed), make_env(env_id)
    obs_dim, act_dim = _box(env.observation_space).shape[0], _box(env.action_space).shape[0]
    sac = learners.get(BEHAVIOUR_LEARNER)
    config = sac.config_type(
        num_critics=2, hidden_dims=cfg.hidden_dims, actor_lr=3e-4, temperature_lr=3e-4, temperature_order="last"
    )  # as the files were first made (rlkit's order too)
    state = sac.create(jax.random.PRNGKey(seed), obs_dim, act_dim, config)
    rng = np.random.default_rng(seed)
    key = jax.random.PRNGKey(seed + 1)
    recorder = _Recorder()  # the D4RL-layout record of every step (medium-replay is cut from it)
    replay = ReplayBuffer(cfg.behaviour_steps, obs_dim, act_dim)  # what the learner samples from
    snapshots: list[dict[str, Any]] = []
    obs, _ = env.reset(seed=seed)
    for step in tqdm(
        range(1, cfg.behaviour_steps + 1),
        desc=f"behaviour SAC {env_id}",
        disable=not progress,
        dynamic_ncols=True,
        mininterval=1.0,
    ):
        key, k_act, k_upd = jax.random.split(key, 3)
        if step <= cfg.learning_starts:
            action = rng.uniform(-1, 1, act_dim).astype(np.float32)
            log_prob = act_dim * math.log(0.5)
        else:
            a, lp = _sample_with_log_prob(state, jnp.asarray(obs, jnp.float32), k_act)
            action, log_prob = np.asarray(a), float(lp)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        recorder.add(env, obs, action, log_prob, reward, next_obs, terminated, truncated)
        replay.add(obs, action, reward, next_obs, terminated)
        obs = next_obs
        if terminated or truncated:
            obs, _ = env.reset()
        if step > cfg.learning_starts:
            state, _ = learners.update(sac, state, replay.sample(rng, config.batch_size), k_upd, config)
        if step % cfg.snapshot_interval == 0:
            snapshots.append(
                {
                    "step": step,
                    "state": state,
                    "return": evaluate(state, eval_env, cfg.eval_episodes, 50_000 + seed, env_id)["return"],
                }
            )
    env.close()
    eval_env.close()
    return {"snapshots": snapshots, "buffer": recorder, "config": config}


def _box(space: gym.Space) -> gym.spaces.Box:
    """A task's observation or action space: a Box (the tasks are continuous control)."""
    return cast(gym.spaces.Box, space)


def rollout(env_id: str, state: Any, transitions: int, seed: int, progress: bool, desc: str):
    """Stochastic-policy samples (uniform actions when ``state`` is None)."""
    env = make_env(env_id, seed=seed)
    act_dim = _box(env.action_space).shape[0]
    rng, key = np.random.default_rng(seed), jax.random.PRNGKey(seed)
    recorder = _Recorder()
    obs, _ = env.reset(seed=seed)
    for _ in tqdm(range(transitions), desc=desc, disable=not progress, dynamic_ncols=True, mininterval=1.0):
        if state is None:
            action, log_prob = rng.uniform(-1, 1, act_dim).astype(np.float32), act_dim * math.log(0.5)
        else:
            key, k = jax.random.split(key)
            a, lp = _sample_with_log_prob(state, jnp.asarray(obs, jnp.float32), k)
            action, log_prob = np.asarray(a), float(lp)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        recorder.add(env, obs, action, log_prob, reward, next_obs, terminated, truncated)
        obs = next_obs
        if terminated or truncated:
            obs, _ = env.reset()
    env.close()
    return recorder.arrays()


class BehaviourRun:
    """A behaviour-training run cached on disk, so that every kind of one task, seed and preset
    comes from the same run: ``<ENOTO_DATA_DIR>/behaviour/<task>-seed<S>-<preset>/`` holds each
    snapshot's checkpoint, the replay record (``buffer.npz``), the policy samples drawn so far
    (``samples-<which>.npz``) and, written last, ``run.json``. A run interrupted before
    ``run.json`` exists is redone from the start; files are renamed into place when complete."""

    def __init__(self, folder: Path, env_id: str, cfg: GenerationConfig, seed: int, progress: bool):
        self.folder, self.env_id, self.cfg, self.seed, self.progress = folder, env_id, cfg, seed, progress
        self.info_path = folder / "run.json"
        if self.info_path.exists():
            info = json.loads(self.info_path.read_text())
            if info.get("generation_config") != _jsonable(dataclasses.asdict(cfg)):
                raise EnotoError(
                    f"{self.info_path}: cached behaviour run used other settings; delete {folder} to redo it"
                )
        else:
            self._train()
            info = json.loads(self.info_path.read_text())
        self.snapshots = info["snapshots"]  # [{"step", "return"}], in training order
        self.expert = self.snapshots[-1]
        self.medium = min(self.snapshots, key=lambda s: abs(s["return"] - self.expert["return"] / 3.0))

    def _train(self) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        run = train_behaviour(self.env_id, self.cfg, self.seed, self.progress)
        for snap in run["snapshots"]:
            checkpoints.save(
                self.folder / f"snapshot-{snap['step']}.ckpt",
                snap["state"],
                run["config"],
                {"step": snap["step"], "return": snap["return"]},
            )
        _save_npz(self.folder / "buffer.npz", run["buffer"].arrays())
        info = {
            "env_id": self.env_id,
            "seed": self.seed,
            "generation_config": _jsonable(dataclasses.asdict(self.cfg)),
            "snapshots": [{"step": s["step"], "return": s["return"]} for s in run["snapshots"]],
            "cores": len(usable_cores()),  # XLA's threads, which reach the numbers (machine.cores)
        }
        write_text(self.info_path, json.dumps(info, indent=2), DATA_GO_ON)

    def policy(self, snapshot: dict) -> Any:
        return checkpoints.load(self.folder / f"snapshot-{snapshot['step']}.ckpt")[0]

    def samples(self, which: str) -> dict[str, np.ndarray]:
        """Stochastic-policy samples of the medium or expert snapshot, drawn once and cached."""
        path = self.folder / f"samples-{which}.npz"
        if path.exists():
            return _load_npz(path)
        snapshot, offset = (self.medium, 1) if which == "medium" else (self.expert, 2)
        arrays = rollout(
            self.env_id,
            self.policy(snapshot),
            self.cfg.transitions,
            self.seed + offset,
            self.progress,
            f"{which} samples",
        )
        _save_npz(path, arrays)
        return arrays

    def replay(self, end: int) -> dict[str, np.ndarray]:
        """The behaviour run's record up to environment step ``end``, the cut ending an episode."""
        return _cut_ends_episode({k: v[:end].copy() for k, v in _load_npz(self.folder / "buffer.npz").items()})


def make(
    name: str,
    preset: str = "cpu",
    out: str | Path | None = None,
    seed: int = 0,
    progress: bool = True,
    force: bool = False,
) -> Path:
    """Generate dataset ``name`` (e.g. 'hopper-medium-v5'; 'pointmaze-umaze-v3' by
    :mod:`enoto.generation.maze`) and write it; returns the path. The default file is
    ``data.preset_name(name, preset)`` in the cache; an existing file is refused unless ``force``.

    The behaviour run of (task, seed, preset) is trained once and reused by every kind. Its
    numbers depend on XLA's thread count, so ``enoto data make`` starts XLA on one core
    (:func:`enoto.machine.cores.one_core_before_xla`); a caller in a process whose XLA already
    runs on more cores gets another file than the command (docs/datasets.md)."""
    from enoto.data import cache_dir, output_path

    if name.startswith("pointmaze-"):
        from enoto.generation import maze as maze_generation

        return maze_generation.make(name, preset=preset, out=out, seed=seed, progress=progress, force=force)
    task, kind, env_id = parse_name(name)
    if preset not in GENERATION_PRESETS:
        raise EnotoError(f"unknown preset '{preset}'; expected one of {', '.join(GENERATION_PRESETS)}")
    cfg = GENERATION_PRESETS[preset]
    out = output_path(name, preset, out, force)
    meta: dict[str, Any] = {
        "task": env_id,
        "env_id": env_id,
        "kind": kind,
        "seed": seed,
        "preset": preset,
        "generation_config": dataclasses.asdict(cfg),
        "versions": versions(),
        "recipe": "D4RL: SAC behaviour run; medium = snapshot nearest 1/3 of the expert's return",
    }
    if kind == "random":
        arrays = rollout(env_id, None, cfg.transitions, seed, progress, "random policy")
    else:
        run = BehaviourRun(cache_dir() / "behaviour" / f"{task}-seed{seed}-{preset}", env_id, cfg, seed, progress)
        medium, expert = run.medium, run.expert
        meta.update(
            {
                "expert_return": expert["return"],
                "expert_step": expert["step"],
                "medium_return": medium["return"],
                "medium_step": medium["step"],
                "snapshot_returns": [[s["step"], s["return"]] for s in run.snapshots],
            }
        )
        if kind == "medium":
            arrays = run.samples("medium")
        elif kind == "expert":
            arrays = run.samples("expert")
        elif kind == "medium-replay":
            arrays = run.replay(end=medium["step"])
        else:
            med, exp = run.samples("medium"), run.samples("expert")
            arrays = {k: np.concatenate([med[k], exp[k]]) for k in med}
        meta["snapshot_step"] = medium["step"] if kind in ("medium", "medium-replay") else expert["step"]
    meta["random_return"] = float(np.mean(_episode_returns(rollout(env_id, None, 3000, seed + 3, False, ""))))
    meta["normalized_return_reference"] = "d4rl"
    ep = _episode_returns(arrays)
    meta["mean_return"] = float(np.mean(ep))
    score = normalized_score(env_id, float(np.mean(ep)))
    meta["mean_normalized_return"] = float(score) if score is not None else float("nan")
    write_hdf5(out, arrays, meta)
    return out


def _cut_ends_episode(arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The cut ends the last episode: unless it terminated there, its last step is a timeout."""
    arrays["timeouts"][-1] |= ~arrays["terminals"][-1]
    return arrays


def _save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    columns: dict[str, Any] = {k.replace("/", "__"): v for k, v in arrays.items()}  # Any: as training's savez
    write_or_explain(path, lambda tmp: np.savez(tmp, **columns), DATA_GO_ON)


def _load_npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as f:
        return {k.replace("__", "/"): f[k] for k in f.files}


def _jsonable(d: dict) -> dict:
    return json.loads(json.dumps(d))


def _episode_returns(arrays: dict[str, np.ndarray]) -> np.ndarray:
    return from_arrays(arrays).episode_returns

"""Python API mirroring the CLI, in the shape of d3rlpy's ``fit`` / ``fit_online``::

    agent = enoto.Agent("enoto-cql", env_id="Hopper-v5", preset="smoke")
    agent.fit(enoto.data.load("hopper-medium-v5-demo"))   # offline phase (CQL-N)
    agent.fit_online()                                     # switch, then SAC-N + WMP + SUNRISE
    agent.evaluate(episodes=5); agent.save("agent.ckpt")

``fit`` and ``fit_online`` take ``callback=``, a function called with each record the loops log
(:class:`enoto.run.logger.CallbackLogger`); ``Agent.load`` reads any checkpoint enoto writes.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from enoto import data, zoo
from enoto.agents import learner as learners
from enoto.envs import env_spec, make_env, task_kwargs
from enoto.errors import EnotoError
from enoto.run import checkpoints, migration
from enoto.run.evaluation import evaluate
from enoto.run.experiment import prepare_run, switch_to_online
from enoto.run.folder import RunFolder
from enoto.run.logger import CallbackLogger, MetricsLogger
from enoto.run.methods import build_run_config, run_config_from_json
from enoto.run.training import PhaseContext, finetune, pretrain
from enoto.views.video import recording_env

Callback = Callable[[dict[str, Any]], Any]
"""Called after each log interval, each evaluation and each finished exploration episode with the
record the loop logged: ``kind`` ("train", "eval" or "episode"), ``phase``, ``step``, ``total_step``
and the values (losses, or ``return``, ``normalized_score``, …), as plain Python numbers. Returning
``False`` ends the phase after the step in flight (Stable-Baselines3's convention), its final
checkpoint at that step; any other value goes on."""


class Agent:
    """An ENOTO agent for one environment. ``overrides`` are the same KEY=VALUE settings as the
    CLI's ``--set`` (``online.ucb_lambda=0``, ``eval_episodes=3``, …), given as keywords with
    ``__`` for the dot: ``Agent(..., online__ucb_lambda=0.0)``."""

    def __init__(
        self, method: str = "enoto-cql", env_id: str = "Hopper-v5", preset: str = "cpu", seed: int = 0, **overrides: Any
    ):
        self.method, self.env_id, self.preset, self.seed = method, env_id, preset, seed
        self.loaded_from: Path | None = None
        """The checkpoint :meth:`load` read (None for an agent built here)."""
        self.overrides = {k.replace("__", "."): v for k, v in overrides.items()}
        self.run = build_run_config(method, env_id, "<in-memory>", seed=seed, preset=preset, overrides=self.overrides)
        env = make_env(env_id)
        self.spec = env_spec(env)
        env.close()
        first = self.run.offline if self.run.pretrained else self.run.online
        self.state = learners.learner_for(first).create(
            jax.random.PRNGKey(seed), self.spec.observation_dim, self.spec.action_dim, first
        )
        self.phase = "offline" if self.run.pretrained else "online"
        self.dataset: data.Dataset | None = None
        self.task: dict[str, Any] = {}
        """``gym.make`` settings of the dataset's evaluation task (:func:`enoto.envs.task_kwargs`)."""

    def _make_env(self, seed: int | None = None):
        """The environment; after :meth:`fit`, the task of the dataset's evaluation (a maze's fixed
        goal), which :meth:`save` keeps."""
        return make_env(self.env_id, seed=seed, kwargs=self.task)

    def _context(
        self,
        out: str | Path | None,
        progress: bool,
        dataset: data.Dataset | None,
        callback: Callback | None = None,
        **run_changes,
    ):
        run = dataclasses.replace(self.run, **run_changes)
        out = Path(out) if out else None
        files = MetricsLogger(out, append=True) if out else None
        logger: MetricsLogger | CallbackLogger | None = files if callback is None else CallbackLogger(callback, files)
        return PhaseContext(
            run,
            logger,
            RunFolder(out) if out else None,
            self._make_env(),
            dataset,
            progress,
            dataset_metadata=dataset.metadata if dataset is not None else None,
        )

    def fit(
        self,
        dataset: data.Dataset | str,
        steps: int | None = None,
        out: str | Path | None = None,
        progress: bool = False,
        callback: Callback | None = None,
    ) -> dict | None:
        """Offline phase on ``dataset`` for ``steps`` gradient steps (default: the preset's).
        ``callback`` gets each train and eval record (:data:`Callback`)."""
        if not self.run.pretrained:
            raise ValueError(f"method '{self.method}' has no offline phase")
        dataset = data.load(dataset) if isinstance(dataset, (str, Path)) else dataset
        data.check_compatible(dataset, self.spec)
        self.dataset, self.task = dataset, task_kwargs(dataset.metadata, self.env_id)
        ctx = self._context(out, progress, dataset, callback, offline_steps=_steps(steps, self.run.offline_steps))
        self.state = pretrain(self.state, prepare_run(self.run, dataset).offline, ctx)
        return self._close(ctx)

    def fit_online(
        self,
        steps: int | None = None,
        out: str | Path | None = None,
        progress: bool = False,
        callback: Callback | None = None,
    ) -> dict | None:
        """Online phase in a fresh environment; the first call after :meth:`fit` makes the switch.
        ``callback`` gets each train and eval record (:data:`Callback`)."""
        if self.phase == "offline":
            self.state = switch_to_online(self.state, self.run.online, self.run.switch_optimizers)
            self.phase = "online"
        env = self._make_env(seed=self.seed)
        ctx = self._context(out, progress, self.dataset, callback, online_steps=_steps(steps, self.run.online_steps))
        try:
            self.state = finetune(self.state, prepare_run(self.run, self.dataset).online, env, ctx)
        finally:
            env.close()
        return self._close(ctx)

    def _close(self, ctx: PhaseContext) -> dict | None:
        result = ctx.last_eval  # the loop's final evaluation (None when a callback stopped it before one)
        if ctx.logger:
            ctx.logger.close()
        ctx.eval_env.close()
        return result

    def evaluate(self, episodes: int = 10, seed: int | None = None, video: str | Path | None = None) -> dict:
        """Mean return and normalised score of the deterministic policy, by the training loops'
        evaluation; episode e resets with ``seed + e`` (default: the run's evaluation seed).
        ``video``: an mp4 of the first episode (the ``video`` extra, :mod:`enoto.views.video`)."""
        env = self._make_env() if video is None else recording_env(self.env_id, video, self.task)
        try:
            meta = self.dataset.metadata if self.dataset is not None else None
            return evaluate(
                self.state,
                env,
                episodes,
                seed=self.run.eval_seed if seed is None else seed,
                env_id=self.env_id,
                metadata=meta,
            )
        finally:
            env.close()

    def predict(self, observations: np.ndarray) -> np.ndarray:
        """The deterministic policy's actions for observations (obs,) or (B, obs)."""
        return np.asarray(learners.eval_action(self.state, jnp.asarray(observations, jnp.float32)))

    def save(self, path: str | Path) -> Path:
        config = self.run.offline if self.phase == "offline" else self.run.online
        return checkpoints.save(
            path,
            self.state,
            config,
            {
                "phase": self.phase,
                "method": self.method,
                "env_id": self.env_id,
                "preset": self.preset,
                "seed": self.seed,
                "overrides": self.overrides,
                "run": self.run.to_json(),
                "task": self.task,
            },
        )

    @classmethod
    def load(cls, path: str | Path, env_id: str | None = None) -> "Agent":
        """Restore an agent from any checkpoint enoto writes: a file saved with :meth:`save` (the
        same method, preset, phase and settings), or a run folder's ``checkpoints/*.ckpt``
        (``offline_final``, ``online_latest``, …; the run read from the folder's config.json, the
        evaluation task from its dataset card). ``env_id``: act in another environment of the
        same dimensions (the dataset's task left out). A file of an older format is upgraded
        first (:mod:`enoto.run.migration`). ``zoo:NAME``: that
        zoo entry's final checkpoint (:mod:`enoto.zoo`). A run folder: its last checkpoint
        (:func:`enoto.run.folder.RunFolder.last_checkpoint`)."""
        path = zoo.resolve(path)
        if path.is_dir():
            path = RunFolder(path).last_checkpoint()
        state, config, meta = checkpoints.load(path)
        extra = meta["extra"]
        agent = cls._saved(extra, config, env_id) if "method" in extra else cls._in_run_folder(Path(path), env_id)
        if (state.observation_dim, state.action_dim) != (agent.spec.observation_dim, agent.spec.action_dim):
            raise EnotoError(
                f"checkpoint '{path}' was trained for observation/action dimensions {state.observation_dim}/"
                f"{state.action_dim}, expected {agent.spec.observation_dim}/{agent.spec.action_dim} "
                f"for {agent.env_id}"
            )
        agent.state, agent.phase = state, extra.get("phase", agent.phase)
        agent = agent._moved_to(env_id)
        agent.loaded_from = Path(path)
        return agent

    @classmethod
    def _saved(cls, extra: dict, config: Any, env_id: str | None) -> "Agent":
        """The agent of a file :meth:`save` wrote, its state still fresh."""
        agent = cls(
            extra["method"],
            env_id or extra["env_id"],
            extra["preset"],
            extra["seed"],
            **{k.replace(".", "__"): v for k, v in extra.get("overrides", {}).items()},
        )
        if "run" in extra:
            agent.run = run_config_from_json(extra["run"])
        else:  # a format-1 save that kept only its method, preset and seed
            agent.run = run_config_from_json(
                migration.saved_agent_run(agent.run.to_json(), extra["phase"], dataclasses.asdict(config))
            )
        agent.task = dict(extra.get("task") or {})
        return agent

    @classmethod
    def _in_run_folder(cls, path: Path, env_id: str | None) -> "Agent":
        """The agent of a checkpoint in ``RUN/checkpoints/``, its state still fresh: the run of
        ``RUN/config.json``, the task of its dataset card, and the dataset itself where its own
        references normalise the scores (Minari's)."""
        folder = RunFolder(checkpoints.run_folder_of(path))
        run = folder.stored_run()
        if run is None:
            raise EnotoError(
                f"checkpoint '{path}' names no run and '{folder.config}' does not exist; expected a file "
                "saved by Agent.save or one in a run folder's checkpoints/"
            )
        card = folder.stored_card() or {}
        agent = cls(run.method, env_id or run.env_id, run.preset, run.seed)
        agent.run, agent.task = run, dict(card.get("task_kwargs") or {})
        if card.get("reference") == "dataset" and run.dataset and env_id in (None, run.env_id):
            agent.dataset = data.load(run.dataset)
        return agent

    def _moved_to(self, env_id: str | None) -> "Agent":
        """The agent acting in ``env_id`` instead of its run's environment (None: no change)."""
        if env_id is None or env_id == self.run.env_id:
            return self
        self.run, self.task, self.dataset = dataclasses.replace(self.run, env_id=env_id), {}, None
        return self


def _steps(steps: int | None, default: int) -> int:
    """``steps`` as given (0 means none), the preset's when None; negative is refused."""
    if steps is not None and steps < 0:
        raise ValueError(f"steps must be >= 0, got {steps}")
    return default if steps is None else steps

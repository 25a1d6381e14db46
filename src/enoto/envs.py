"""Environments (Gymnasium MuJoCo v5 tasks) and D4RL normalised scores."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import re
from typing import Any, cast

import gymnasium as gym
import numpy as np

from enoto.errors import EnotoError

D4RL_REFERENCE_SCORES: dict[str, tuple[float, float]] = {
    "hopper": (-20.272305, 3234.3),
    "halfcheetah": (-280.178953, 12135.0),
    "walker2d": (1.629008, 4592.3),
    "ant": (-325.6, 3879.7),
    "antmaze": (0.0, 1.0),
    "pointmaze": (0.0, 1.0),
}
"""(random, expert) returns of D4RL's ``infos.py``. Approximate on v5 tasks (v5 changed healthy
rewards, Walker2d-v5 its foot friction). The mazes: an evaluation episode ends at the goal with
return 1 (``continuing_task=False``), so the normalised score is the success rate × 100."""

MAZES = ("pointmaze", "antmaze")
"""Task families from gymnasium-robotics (the ``maze`` extra), whose observations are dicts."""

MAZE_SUCCESS_DISTANCE = 0.45
"""gymnasium-robotics' mazes reach their goal (sparse reward 1) within this distance of it."""


def flatten_goal_observation(observation: dict[str, np.ndarray]) -> np.ndarray:
    """A maze's dict observation (one step, or T steps stacked) as one vector per step:
    ``achieved_goal`` (x, y) followed by ``observation``, the goal left out, as D4RL's AntMaze
    observation. The one layout of the environments, the Minari loader and the generator."""
    return np.concatenate([observation["achieved_goal"], observation["observation"]], axis=-1)


class GoalObservation(gym.ObservationWrapper):
    """A maze's observation flattened by :func:`flatten_goal_observation`."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        spaces = cast(Any, env.observation_space).spaces  # a goal-conditioned maze's: a Dict of Boxes
        size = spaces["achieved_goal"].shape[0] + spaces["observation"].shape[0]
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (size,), np.float64)

    def observation(self, observation):
        return flatten_goal_observation(observation)


@dataclasses.dataclass(frozen=True)
class EnvSpec:
    env_id: str
    observation_dim: int
    action_dim: int
    action_low: np.ndarray
    action_high: np.ndarray
    max_episode_steps: int


TASKS = {"hopper": "Hopper-v5", "halfcheetah": "HalfCheetah-v5", "walker2d": "Walker2d-v5", "ant": "Ant-v5"}
"""Dataset task names (as in D4RL's file names) -> the Gymnasium environment they were made on."""


def make_env(env_id: str, seed: int | None = None, kwargs: dict[str, Any] | None = None) -> gym.Env:
    """Create a Gymnasium environment; an unknown id is an :class:`EnotoError`. ``kwargs`` go to
    ``gym.make`` (a dataset's evaluation task, :func:`task_kwargs`). A maze (PointMaze_*,
    AntMaze_*) ends its episodes at the goal and has its observation flattened
    (:class:`GoalObservation`)."""
    kwargs = dict(kwargs or {})
    maze = task_family(env_id) in MAZES
    if maze:
        try:
            with contextlib.redirect_stderr(io.StringIO()):  # its import prints a notice about Adroit tasks
                import gymnasium_robotics
        except ImportError:
            raise EnotoError(f"environment '{env_id}' needs gymnasium-robotics: pip install 'enoto[maze]'") from None
        gym.register_envs(gymnasium_robotics)
    _route_mujoco_warnings()
    try:
        env = (
            GoalObservation(gym.make(env_id, **{**kwargs, "continuing_task": False}))
            if maze
            else gym.make(env_id, **kwargs)
        )
        if maze:
            remove_maze_xml(env)
    except gym.error.Error as e:
        raise EnotoError(
            f"unknown environment '{env_id}' ({e.__class__.__name__}); expected a Gymnasium id such as Hopper-v5"
        ) from None
    except (TypeError, ValueError, AssertionError, IndexError) as e:
        if not kwargs:
            raise
        raise EnotoError(
            f"environment '{env_id}' rejects the dataset's evaluation settings {sorted(kwargs)}: "
            f"{e.__class__.__name__}: {e}"
        ) from None
    if not isinstance(env.action_space, gym.spaces.Box) or not isinstance(env.observation_space, gym.spaces.Box):
        env.close()
        raise EnotoError(f"environment '{env_id}' needs Box observations and actions for enoto's learners")
    if seed is not None:
        env.reset(seed=seed)
        env.action_space.seed(seed)
    return env


MUJOCO_WARNINGS_DROPPED = ("compiler attribute 'settotalmass' is deprecated",)
"""MuJoCo warnings about Gymnasium's own model files, not about anything a user did
(HalfCheetah-v5's XML sets ``settotalmass``); dropped instead of printed twice and appended to a
``MUJOCO_LOG.TXT`` in the working directory, which is what MuJoCo's default handler does."""


def _mujoco_warning(message: str) -> None:
    if not any(known in message for known in MUJOCO_WARNINGS_DROPPED):
        import warnings

        warnings.warn(f"MuJoCo: {message.strip()}", RuntimeWarning, stacklevel=2)


def _route_mujoco_warnings() -> None:
    """MuJoCo's warnings through Python's ``warnings`` (shown once each, nothing written to the
    working directory), the known harmless ones (:data:`MUJOCO_WARNINGS_DROPPED`) dropped."""
    import mujoco

    if mujoco.get_mju_user_warning() is not _mujoco_warning:
        mujoco.set_mju_user_warning(_mujoco_warning)


def remove_maze_xml(env: gym.Env) -> None:
    """gymnasium-robotics writes each maze's model to ``/tmp/ant_maze<time>.xml`` (PointMaze too)
    and never deletes it; the model is compiled once the environment exists, so the file goes."""
    path = getattr(env.unwrapped, "tmp_xml_file_path", None)
    if path:
        with contextlib.suppress(OSError):
            os.remove(path)


TASK_KWARGS_DROPPED = ("continuing_task", "reset_target", "render_mode")
"""Keys of a dataset's evaluation settings that enoto sets itself (a maze episode ends at the goal)."""


def task_kwargs(metadata: dict[str, Any] | None, env_id: str | None = None) -> dict[str, Any]:
    """The task a dataset's evaluation uses: its metadata's ``eval_env_kwargs`` (Minari's
    ``eval_env_spec`` kwargs; enoto's generated mazes), such as a maze map with a fixed goal
    cell ``"g"``; {} when it names none. Online training uses the same task, so the rewards it
    collects are those the dataset's were labelled with. With ``env_id``, settings made for
    another environment than the dataset's are an :class:`EnotoError`."""
    raw = (metadata or {}).get("eval_env_kwargs") or {}
    made_on = str((metadata or {}).get("env_id") or "")
    if raw and env_id and made_on and made_on != env_id:
        raise EnotoError(
            f"the dataset's evaluation task is defined on {made_on}, not on --env {env_id}; "
            f"leave --env out or give --env {made_on}"
        )
    if isinstance(raw, str):
        try:
            raw = json.loads(raw)
        except json.JSONDecodeError:
            raise EnotoError(f"dataset metadata 'eval_env_kwargs' is not JSON: {raw[:60]!r}") from None
    if not isinstance(raw, dict):
        raise EnotoError(
            f"dataset metadata 'eval_env_kwargs': expected a dict of gym.make keywords, got {type(raw).__name__}"
        )
    return {k: v for k, v in raw.items() if k not in TASK_KWARGS_DROPPED}


def goal_positions(env_id: str, kwargs: dict[str, Any]) -> np.ndarray | None:
    """(G, 2) centres of the goal cells ``"g"`` of a maze's map in ``kwargs``; None when the map
    marks none (the environment then draws its goal over every free cell)."""
    rows = kwargs.get("maze_map") or []
    cells = [(r, c) for r, row in enumerate(rows) for c, cell in enumerate(row) if str(cell).lower() == "g"]
    if not cells or task_family(env_id) not in MAZES:
        return None
    env = make_env(env_id, kwargs=kwargs)
    try:
        return np.stack(
            [np.asarray(cast(Any, env.unwrapped).maze.cell_rowcol_to_xy(np.array(cell)), np.float64) for cell in cells]
        )
    finally:
        env.close()


def env_spec(env: gym.Env) -> EnvSpec:
    space = cast(gym.spaces.Box, env.action_space)  # continuous control: a Box, as the observations
    max_steps = env.spec.max_episode_steps if env.spec and env.spec.max_episode_steps else 1000
    return EnvSpec(
        env_id=env.spec.id if env.spec else "?",
        observation_dim=int(np.prod(cast(gym.spaces.Box, env.observation_space).shape)),
        action_dim=int(np.prod(space.shape)),
        action_low=np.asarray(space.low, np.float32),
        action_high=np.asarray(space.high, np.float32),
        max_episode_steps=int(max_steps),
    )


def task_family(env_id: str) -> str:
    """'Hopper-v5' -> 'hopper', 'AntMaze_UMaze-v5' -> 'antmaze', 'hopper-medium-v2' -> 'hopper'."""
    name = env_id.split(":")[-1].lower()
    name = re.split(r"[-_]", name)[0]
    return name


def reference_scores(env_id: str, metadata: dict | None = None) -> tuple[float, float, str] | None:
    """(min, max, name of the reference): the dataset's own when its metadata has
    ``ref_min_score``/``ref_max_score`` (Minari), else D4RL's table; None if neither knows it."""
    metadata = metadata or {}
    if task_family(env_id) in MAZES:  # success rate, whatever a dataset's return-based references say
        return 0.0, 1.0, "success"
    if "ref_min_score" in metadata and "ref_max_score" in metadata:
        return float(metadata["ref_min_score"]), float(metadata["ref_max_score"]), "dataset"
    family = task_family(env_id)
    if family in D4RL_REFERENCE_SCORES:
        low, high = D4RL_REFERENCE_SCORES[family]
        return low, high, "d4rl"
    return None


def normalized_score(env_id: str, episode_return: float, metadata: dict | None = None) -> float | None:
    """100 · (R − min) / (max − min), or None for a task without reference scores."""
    ref = reference_scores(env_id, metadata)
    if ref is None:
        return None
    low, high, _ = ref
    return 100.0 * (episode_return - low) / (high - low)

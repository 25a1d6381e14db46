"""PointMaze datasets made by D4RL's maze2d recipe on gymnasium-robotics' PointMaze
(docs/algorithms.md, "Datasets": "PointMaze").

D4RL made ``maze2d-{umaze,medium,large}`` without any learning: a planner over the maze's cells
gives waypoints, a PD controller drives the point mass towards them with Gaussian noise on its
actions, a new random goal is drawn each time the current one is reached, and the one long
stream is cut into episodes by a time limit; the rewards are then relabelled against the maze's
single evaluation goal. The same here:

- **planner**: breadth-first step counts over the free cells to the goal's cell (on a grid of
  unit moves, the shortest paths D4RL's Q-iteration finds); the waypoints are the centres of
  the cells on that path after the point's own, then the goal itself;
- **controller** (:class:`WaypointController`, D4RL's): a = clip(p (w − x) + d ẋ, −1, 1) with
  D4RL's gains p = 10, d = −1 towards the current waypoint w, which advances once the point is
  within 0.1 of it and moved less than 0.1 in the last step; then a + N(0, 0.5²) clipped to
  [−1, 1] (D4RL's and Minari's ``noisy`` data);
- **goals while collecting**: the environment's own (``continuing_task=True``,
  ``reset_target=True``: a new random goal cell once the point is within 0.45 of the goal, as
  Minari's recreation of these datasets does); D4RL's script drew a new goal when its
  controller reached the goal (within 0.1, slowly) and at every time limit;
- **relabelling**: r = 1 where the next position lies within 0.45 (the environment's success
  threshold) of the evaluation goal's cell centre, else 0; such a step is also **terminal**,
  because enoto's maze episodes end at the goal (``enoto.envs.make_env``); D4RL's maze2d
  episodes did not end there, its evaluation summed the steps spent at the goal;
- **episodes**: a timeout every ``max_episode_steps`` steps (the environment's limit: 300, 600,
  800) and a new episode after each terminal; the point is never reset, as in D4RL;
- **steps at the goal are left out**: a step that starts within 0.45 of the evaluation goal
  (the point lingers there until the controller's own goal moves it on) is not recorded, since
  the task's episodes end on arriving and never hold such a state; the file still holds the
  transitions asked for, and ``metadata/steps_skipped_at_goal`` counts the steps left out.

The evaluation goal cells are those of the evaluation maps of Minari's ``D4RL/pointmaze``
datasets; the file's ``metadata/eval_env_kwargs`` carries that map, so evaluation and online
training use the task the rewards were labelled for (``enoto.envs.task_kwargs``). The
environment adds up to ±0.25 of noise to the goal's position at each evaluation reset; the
relabelling uses the cell's centre.
"""

from __future__ import annotations

import collections
import contextlib
import io
import re
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from enoto.data.d4rl import from_arrays, write_hdf5
from enoto.envs import MAZE_SUCCESS_DISTANCE, flatten_goal_observation, remove_maze_xml
from enoto.errors import EnotoError
from enoto.generation.provenance import versions

MAZES = {"umaze": "PointMaze_UMaze-v3", "medium": "PointMaze_Medium-v3", "large": "PointMaze_Large-v3"}
"""Dataset maze name -> the gymnasium-robotics environment."""

D4RL_TRANSITIONS = {"umaze": 1_000_000, "medium": 2_000_000, "large": 4_000_000}
"""The sizes of D4RL's maze2d-*-v1 files (the ``paper`` preset)."""

PRESET_FRACTION = {"smoke": None, "demo": 0.02, "cpu": 0.2, "paper": 1.0}
"""Share of D4RL's size per preset; ``smoke`` is 2,000 transitions on every maze."""

EVAL_GOAL_CELLS = {"umaze": (1, 1), "medium": (6, 6), "large": (7, 9)}
"""(row, column) of the fixed goal in the evaluation maps of Minari's D4RL/pointmaze datasets."""

P_GAIN, D_GAIN, ACTION_NOISE = 10.0, -1.0, 0.5


def parse_name(name: str) -> tuple[str, str]:
    """'pointmaze-umaze-v3' -> ('umaze', 'PointMaze_UMaze-v3')."""
    m = re.fullmatch(r"pointmaze-(umaze|medium|large)-v3", name)
    if not m:
        raise EnotoError(f"unknown dataset name '{name}'; expected pointmaze-{{{','.join(MAZES)}}}-v3")
    return m.group(1), MAZES[m.group(1)]


def transitions_for(maze: str, preset: str) -> int:
    if preset not in PRESET_FRACTION:
        raise EnotoError(f"unknown preset '{preset}'; expected one of {', '.join(PRESET_FRACTION)}")
    fraction = PRESET_FRACTION[preset]
    return 2000 if fraction is None else int(D4RL_TRANSITIONS[maze] * fraction)


def eval_maze_map(maze_map: list[list[int]], goal_cell: tuple[int, int]) -> list[list[Any]]:
    """The maze with its one goal cell marked "g" (gymnasium-robotics' notation)."""
    out: list[list[Any]] = [list(row) for row in maze_map]
    row, col = goal_cell
    if out[row][col] != 0:
        raise EnotoError(f"evaluation goal cell {goal_cell} is a wall")
    out[row][col] = "g"
    return out


def steps_to_goal(maze_map: list[list[Any]], goal: tuple[int, int]) -> np.ndarray:
    """Breadth-first step counts from every free cell to ``goal`` (−1 for walls and cut-off cells)."""
    free = np.array([[cell != 1 for cell in row] for row in maze_map])
    dist = np.full(free.shape, -1, np.int64)
    dist[goal] = 0
    queue = collections.deque([goal])
    while queue:
        r, c = queue.popleft()
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            nr, nc = r + dr, c + dc
            if 0 <= nr < free.shape[0] and 0 <= nc < free.shape[1] and free[nr, nc] and dist[nr, nc] < 0:
                dist[nr, nc] = dist[r, c] + 1
                queue.append((nr, nc))
    return dist


class WaypointController:
    """D4RL's maze2d expert (``d4rl/pointmaze/waypoint_controller.py``, rewritten): on a new
    target, the cell centres of a shortest path from the point's cell, then the target itself;
    PD control a = clip(p (w − x) + d ẋ, ±1) towards the current waypoint w, which advances once
    the point is within ``solve_distance`` of it and moved less than ``slow`` in the last step
    (D4RL's ``solve_thresh`` and ``vel_thresh``, both 0.1)."""

    def __init__(
        self, maze, p_gain: float = P_GAIN, d_gain: float = D_GAIN, solve_distance: float = 0.1, slow: float = 0.1
    ):
        self.maze, self.p_gain, self.d_gain = maze, p_gain, d_gain
        self.solve_distance, self.slow = solve_distance, slow
        self._plans: dict[tuple[int, int], np.ndarray] = {}
        self._target: np.ndarray | None = None
        self._waypoints: list[np.ndarray] = []
        self._index = 0
        self._previous: np.ndarray | None = None

    def _cell(self, xy: np.ndarray) -> tuple[int, int]:
        return cast(tuple[int, int], tuple(int(v) for v in self.maze.cell_xy_to_rowcol(xy)))  # (row, col)

    def plan(self, position: np.ndarray, target: np.ndarray) -> list[np.ndarray]:
        """Waypoints from ``position`` to ``target``: the centres of the cells on a shortest path
        after the point's own cell, the target's cell replaced by the target itself."""
        goal_cell, cell = self._cell(target), self._cell(position)
        if goal_cell not in self._plans:
            self._plans[goal_cell] = steps_to_goal(self.maze.maze_map, goal_cell)
        dist = self._plans[goal_cell]
        path = []
        while cell != goal_cell and dist[cell] > 0:
            for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):  # fixed order: ties break the same way every time
                nxt = (cell[0] + dr, cell[1] + dc)
                if 0 <= nxt[0] < dist.shape[0] and 0 <= nxt[1] < dist.shape[1] and dist[nxt] == dist[cell] - 1:
                    cell = nxt
                    break
            path.append(np.asarray(self.maze.cell_rowcol_to_xy(np.array(cell)), np.float64))
        return path[:-1] + [np.asarray(target, np.float64)]

    def action(self, position: np.ndarray, velocity: np.ndarray, target: np.ndarray) -> np.ndarray:
        if self._target is None or np.linalg.norm(target - self._target) > 1e-3:  # a new target: plan again
            self._target, self._index = np.array(target, np.float64), 0
            self._waypoints = self.plan(position, target)
            self._previous = np.array(position, np.float64)
        speed = float(np.linalg.norm(self._previous - position))
        solved = float(np.linalg.norm(position - target)) < self.solve_distance and speed < self.slow
        waypoint = self._target if solved else self._waypoints[self._index]
        if (
            not solved
            and float(np.linalg.norm(position - waypoint)) < self.solve_distance
            and speed < self.slow
            and self._index < len(self._waypoints) - 1
        ):
            self._index += 1
        self._previous = np.array(position, np.float64)
        return np.clip(self.p_gain * (waypoint - position) + self.d_gain * velocity, -1.0, 1.0)


def collect(
    env_id: str, transitions: int, goal_xy: np.ndarray, max_episode_steps: int, seed: int, progress: bool = True
) -> dict[str, np.ndarray]:
    """One noisy controller stream of ``transitions`` steps, relabelled against ``goal_xy``, in
    the D4RL layout with ``next_observations`` (observations as ``enoto.envs.GoalObservation``)."""
    env = gym.make(
        env_id, continuing_task=True, reset_target=True, max_episode_steps=10**12
    )  # never cut: the stream is cut into episodes here
    remove_maze_xml(env)
    controller = WaypointController(cast(Any, env.unwrapped).maze)  # gymnasium-robotics' Maze
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    rows = {
        k: np.zeros((transitions, d), np.float32)
        for k, d in (("observations", 6), ("next_observations", 6), ("actions", 2))
    }
    flags = {k: np.zeros(transitions, bool) for k in ("terminals", "timeouts")}
    rewards = np.zeros(transitions, np.float32)

    def at_goal(o):
        return float(np.linalg.norm(o["achieved_goal"] - goal_xy)) <= MAZE_SUCCESS_DISTANCE

    since_start, t, skipped = 0, 0, 0
    starts_at_goal = at_goal(obs)
    bar = tqdm(total=transitions, desc=f"{env_id} controller", disable=not progress, mininterval=1.0)
    while t < transitions:
        pos, vel = obs["observation"][:2], obs["observation"][2:]
        action = controller.action(pos, vel, obs["desired_goal"])
        action = np.clip(action + ACTION_NOISE * rng.standard_normal(2), -1.0, 1.0)
        next_obs, _, _, _, _ = env.step(action)
        success = at_goal(next_obs)
        if starts_at_goal:  # a state the task never holds: its episodes end on arriving
            skipped += 1
            obs, starts_at_goal = next_obs, success
            continue
        rows["observations"][t] = flatten_goal_observation(obs)
        rows["next_observations"][t] = flatten_goal_observation(next_obs)
        rows["actions"][t] = action
        rewards[t] = float(success)
        since_start += 1
        flags["terminals"][t] = success
        flags["timeouts"][t] = not success and (since_start >= max_episode_steps or t == transitions - 1)
        if success or flags["timeouts"][t]:
            since_start = 0
        obs, starts_at_goal = next_obs, success
        t += 1
        bar.update()
    bar.close()
    env.close()
    return {**rows, "rewards": rewards, **flags, "skipped_at_goal": np.asarray(skipped)}


def make(
    name: str,
    preset: str = "cpu",
    out: str | Path | None = None,
    seed: int = 0,
    progress: bool = True,
    force: bool = False,
) -> Path:
    """Generate ``pointmaze-{umaze,medium,large}-v3`` and write it; returns the path (the
    default file and ``force`` as :func:`enoto.generation.locomotion.make`)."""
    from enoto.data import output_path
    from enoto.envs import make_env

    maze, env_id = parse_name(name)
    transitions = transitions_for(maze, preset)
    out = output_path(name, preset, out, force)
    probe = make_env(env_id)  # registers gymnasium-robotics, or says to install it
    unwrapped = cast(Any, probe.unwrapped)  # a gymnasium-robotics maze environment, with its Maze
    maze_map = [list(row) for row in unwrapped.maze.maze_map]
    goal_cell = EVAL_GOAL_CELLS[maze]
    goal_xy = np.asarray(unwrapped.maze.cell_rowcol_to_xy(np.array(goal_cell)), np.float64)
    assert probe.spec is not None and probe.spec.max_episode_steps is not None  # registered with a limit
    max_steps = int(probe.spec.max_episode_steps)
    probe.close()
    with contextlib.redirect_stderr(io.StringIO()):
        arrays = collect(env_id, transitions, goal_xy, max_steps, seed, progress)
    skipped = int(arrays.pop("skipped_at_goal"))
    dataset = from_arrays(arrays)
    returns = dataset.episode_returns
    meta: dict[str, Any] = {
        "task": env_id,
        "env_id": env_id,
        "kind": "maze2d",
        "seed": seed,
        "preset": preset,
        "versions": versions(),
        "recipe": (
            "D4RL maze2d: BFS waypoints + PD controller (p 10, d -1), action noise N(0, 0.5^2), "
            "random goals while collecting, rewards relabelled to the evaluation goal (terminal there)"
        ),
        "p_gain": P_GAIN,
        "d_gain": D_GAIN,
        "action_noise": ACTION_NOISE,
        "success_distance": MAZE_SUCCESS_DISTANCE,
        "eval_goal_cell": list(goal_cell),
        "eval_goal_xy": [float(x) for x in goal_xy],
        "eval_env_kwargs": {
            "maze_map": eval_maze_map(maze_map, goal_cell),
            "reward_type": "sparse",
            "max_episode_steps": max_steps,
        },
        "normalized_return_reference": "success",
        "mean_return": float(np.mean(returns)),
        "mean_normalized_return": 100.0 * float(np.mean(returns)),
        "goal_arrivals": int(arrays["terminals"].sum()),
        "steps_skipped_at_goal": skipped,
    }
    write_hdf5(out, arrays, meta)
    return out

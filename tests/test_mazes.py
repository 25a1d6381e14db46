"""The mazes of gymnasium-robotics: flattened goal observations that match the Minari loader's,
episodes that end at the goal, success rates as scores, and a maze method end to end on a
dataset written by minari's DataCollector in the test itself."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest
from helpers import random_episodes

from enoto import data
from enoto.envs import env_spec, make_env, normalized_score

pytest.importorskip("gymnasium_robotics", reason="the maze extra is not installed")
minari = pytest.importorskip("minari", reason="the minari extra is not installed")


def test_maze_observations_are_flattened_like_d4rls_and_episodes_end_at_the_goal():
    point, ant = make_env("PointMaze_UMaze-v3"), make_env("AntMaze_UMaze-v4")
    assert env_spec(point).observation_dim == 2 + 4 and env_spec(ant).observation_dim == 2 + 27  # (x, y) first
    raw, _ = point.env.reset(seed=0)  # the dict under the wrapper
    obs = point.observation(raw)
    assert obs.shape == (6,) and np.allclose(obs[:2], raw["achieved_goal"]) and np.allclose(obs[2:], raw["observation"])
    assert point.unwrapped.continuing_task is False and ant.unwrapped.continuing_task is False
    assert normalized_score("PointMaze_UMaze-v3", 0.4, {"ref_min_score": 3.0, "ref_max_score": 200.0}) == pytest.approx(
        40.0
    )


@pytest.fixture
def pointmaze_dataset(tmp_path, monkeypatch):
    import gymnasium as gym
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    env = minari.DataCollector(gym.make("PointMaze_UMaze-v3", max_episode_steps=40))
    first = None
    for ep in range(4):
        obs, _ = env.reset(seed=ep)
        first = first if first is not None else obs
        env.action_space.seed(ep)
        while True:
            _, _, term, trunc, _ = env.step(env.action_space.sample())
            if term or trunc:
                break
    env.create_dataset("test/pointmaze-tiny-v0", algorithm_name="random")
    return "minari:test/pointmaze-tiny-v0", first


def test_a_minari_maze_dataset_matches_the_environments_observation(pointmaze_dataset):
    name, first = pointmaze_dataset
    ds = data.load(name)
    env = make_env("PointMaze_UMaze-v3")
    data.check_compatible(ds, env_spec(env))
    np.testing.assert_allclose(
        ds.observations[0], np.concatenate([first["achieved_goal"], first["observation"]]), rtol=1e-6
    )


def test_enoto_lapo_runs_on_a_maze_and_reports_success_rates(pointmaze_dataset, tmp_path):
    name, _ = pointmaze_dataset
    out = tmp_path / "run"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "enoto.cli",
            "run",
            "--method",
            "enoto-lapo",  # --env: the dataset's
            "--dataset",
            name,
            "--out",
            str(out),
            "--preset",
            "smoke",
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    evals = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines() if '"eval"' in line]
    assert {e["phase"] for e in evals} == {"offline", "online"}
    assert json.loads((out / "config.json").read_text())["run"]["env_id"] == "PointMaze_UMaze-v3"
    for e in evals:
        # an episode ends at the goal with return 1, else 0: the mean return is the success rate
        assert e["success_rate"] == pytest.approx(e["return"]) and e["normalized_score"] == pytest.approx(
            100 * e["return"]
        )
        assert e["success_rate"] in (0.0, 1.0)  # the smoke preset's one episode: reached or not
    with open(out / "evaluations.csv", newline="") as f:  # the table carries the same success rates
        assert [float(r["success_rate"]) for r in csv.DictReader(f)] == [e["success_rate"] for e in evals]


def test_enoto_lapo_on_a_minari_antmaze_dataset_takes_its_env_task_and_settings(tmp_path, monkeypatch):
    """The documented command, ``enoto run --method enoto-lapo --dataset minari:<antmaze>``, on a
    dataset the real AntMaze_UMaze-v4 wrote through minari's DataCollector: the environment comes
    from the dataset's spec, the fixed goal from its eval_env_spec, LAPO's AntMaze settings apply."""
    import gymnasium as gym

    from enoto.generation.maze import eval_maze_map

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    make_env("AntMaze_UMaze-v4").close()  # registers gymnasium-robotics
    env = random_episodes(minari.DataCollector(gym.make("AntMaze_UMaze-v4", max_episode_steps=30)), 2)
    goal_map = eval_maze_map(env.unwrapped.maze.maze_map, (1, 1))
    evaluation = gym.make(
        "AntMaze_UMaze-v4", maze_map=goal_map, continuing_task=True, reset_target=False, max_episode_steps=40
    )
    with pytest.warns(UserWarning):  # minari's notes on the missing author and permalink
        env.create_dataset("test/antmaze-tiny-v0", eval_env=evaluation, algorithm_name="random")
    out = tmp_path / "run"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "enoto.cli",
            "run",
            "--method",
            "enoto-lapo",
            "--dataset",
            "minari:test/antmaze-tiny-v0",
            "--out",
            str(out),
            "--preset",
            "smoke",
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    run = json.loads((out / "config.json").read_text())["run"]
    assert run["env_id"] == "AntMaze_UMaze-v4"
    assert (run["offline"]["value_lambda"], run["online"]["reward_normalization"]) == (0.7, "antmaze")
    evals = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines() if '"eval"' in line]
    assert {e["phase"] for e in evals} == {"offline", "online"}
    n = run["eval_episodes"]  # a success rate is a mean of n booleans: k / n for a whole k in [0, n]
    assert all(
        round(e["success_rate"] * n) in range(n + 1)
        and abs(e["success_rate"] * n - round(e["success_rate"] * n)) < 1e-9
        for e in evals
    )
    assert all(e["episode_length"] <= 40 for e in evals)  # the eval spec's limit

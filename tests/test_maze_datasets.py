"""PointMaze datasets by D4RL's maze2d recipe: the planner against a brute-force count, the
controller reaching its goals, the relabelled file's invariants, the evaluation task with its
fixed goal (from enoto's files and from Minari's eval_env_spec), the mazes' method settings, and
a method end to end on a generated file."""

import json
import subprocess
import sys
from itertools import product

import numpy as np
import pytest

from enoto import data
from enoto.envs import MAZE_SUCCESS_DISTANCE, make_env, task_kwargs
from enoto.errors import EnotoError
from enoto.generation import maze as maze_generation
from enoto.run.methods import TASK_SETTINGS, build_run_config

pytest.importorskip("gymnasium_robotics", reason="the maze extra is not installed")

UMAZE = [[1, 1, 1, 1, 1], [1, 0, 0, 0, 1], [1, 1, 1, 0, 1], [1, 0, 0, 0, 1], [1, 1, 1, 1, 1]]


def test_planner_step_counts_match_a_brute_force_relaxation():
    dist = maze_generation.steps_to_goal(UMAZE, (1, 1))
    brute = np.full((5, 5), 10**6)
    brute[1, 1] = 0
    for _ in range(25):  # Bellman-Ford over the free cells
        for r, c in product(range(5), range(5)):
            if UMAZE[r][c] == 0:
                for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                    if UMAZE[r + dr][c + dc] == 0:
                        brute[r, c] = min(brute[r, c], brute[r + dr, c + dc] + 1)
    free = np.array(UMAZE) == 0
    assert np.array_equal(dist[free], brute[free]) and (dist[~free] == -1).all()
    assert dist[3, 1] == 6  # the far end of the U


def test_controller_without_noise_reaches_every_goal_it_is_given():
    import gymnasium as gym

    make_env("PointMaze_Medium-v3").close()  # registers gymnasium-robotics
    env = gym.make("PointMaze_Medium-v3", continuing_task=True, reset_target=True, max_episode_steps=10**6)
    controller = maze_generation.WaypointController(env.unwrapped.maze)
    obs, _ = env.reset(seed=3)
    reached, since = 0, 0
    for _ in range(3000):
        action = controller.action(obs["observation"][:2], obs["observation"][2:], obs["desired_goal"])
        assert np.all(np.abs(action) <= 1.0)
        obs, _, _, _, info = env.step(action)
        since += 1
        if info["success"]:
            reached, since = reached + 1, 0
        assert since < 400, "the controller is stuck"
    assert reached >= 10


@pytest.fixture(scope="module")
def umaze_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("maze") / "pointmaze-umaze-v3.hdf5"
    maze_generation.make("pointmaze-umaze-v3", preset="smoke", out=path, seed=1, progress=False)
    return path


def test_a_generated_file_is_relabelled_against_its_fixed_goal(umaze_file):
    ds = data.load(umaze_file)
    meta = ds.metadata
    goal = np.asarray(meta["eval_goal_xy"])
    assert len(ds) == maze_generation.transitions_for("umaze", "smoke") and ds.observation_dim == 6
    near_next = np.linalg.norm(ds.next_observations[:, :2] - goal, axis=1) <= MAZE_SUCCESS_DISTANCE
    np.testing.assert_array_equal(ds.rewards, near_next.astype(np.float32))
    np.testing.assert_array_equal(ds.terminals.astype(bool), near_next)
    assert not (np.linalg.norm(ds.observations[:, :2] - goal, axis=1) <= MAZE_SUCCESS_DISTANCE).any()
    assert ds.episode_lengths.max() <= meta["eval_env_kwargs"]["max_episode_steps"] == 300
    np.testing.assert_allclose(ds.observations[:, :2], ds.observations[:, 2:4])  # achieved_goal, then (x, y, ẋ, ẏ)
    assert meta["eval_env_kwargs"]["maze_map"][1][1] == "g" and meta["p_gain"] == 10.0 and meta["d_gain"] == -1.0
    assert meta["goal_arrivals"] == int(ds.terminals.sum()) and meta["env_id"] == "PointMaze_UMaze-v3"


def test_generation_is_deterministic_for_a_seed(umaze_file, tmp_path):
    again = maze_generation.make(
        "pointmaze-umaze-v3", preset="smoke", out=tmp_path / "again.hdf5", seed=1, progress=False
    )
    a, b = data.load(umaze_file), data.load(again)
    np.testing.assert_array_equal(a.observations, b.observations)
    np.testing.assert_array_equal(a.actions, b.actions)


def test_the_evaluation_task_has_the_datasets_fixed_goal(umaze_file):
    meta = data.load(umaze_file).metadata
    env = make_env("PointMaze_UMaze-v3", kwargs=task_kwargs(meta))
    free = make_env("PointMaze_UMaze-v3")
    goal = np.asarray(meta["eval_goal_xy"])
    fixed = [np.linalg.norm(env.unwrapped.goal - goal) for s in range(8) if env.reset(seed=s)]
    drawn = [np.linalg.norm(free.unwrapped.goal - goal) for s in range(8) if free.reset(seed=s)]
    assert max(fixed) <= 0.25 * np.sqrt(2) + 1e-9  # the environment's position noise around the cell centre
    assert max(drawn) > 1.0  # without the dataset's task, goals are drawn over the maze
    assert env.unwrapped.continuing_task is False and env.spec.max_episode_steps == 300


def test_task_kwargs_reads_json_and_rejects_other_types():
    assert task_kwargs(None) == {} and task_kwargs(
        {"eval_env_kwargs": '{"maze_map": [[1]], "continuing_task": true}'}
    ) == {"maze_map": [[1]]}
    with pytest.raises(EnotoError, match="eval_env_kwargs"):
        task_kwargs({"eval_env_kwargs": [1, 2]})


def test_a_minari_maze_dataset_takes_its_eval_task_and_is_relabelled_to_its_goal(tmp_path, monkeypatch):
    minari = pytest.importorskip("minari", reason="the minari extra is not installed")
    import gymnasium as gym

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    make_env("PointMaze_UMaze-v3").close()  # registers gymnasium-robotics
    collecting = [list(row) for row in UMAZE]
    collecting[1][1], collecting[3][1] = "g", "r"  # recorded rewards are against (1, 1); the point starts in (3, 1)
    env = minari.DataCollector(gym.make("PointMaze_UMaze-v3", maze_map=collecting, max_episode_steps=10))
    for ep in range(3):
        env.reset(seed=ep)
        for _ in range(10):
            env.step(np.zeros(2))
    goal_map = maze_generation.eval_maze_map(UMAZE, (3, 1))
    evaluation = gym.make("PointMaze_UMaze-v3", maze_map=goal_map, continuing_task=True, reset_target=False)
    with pytest.warns(UserWarning):  # minari's notes on the missing author and permalink
        env.create_dataset("test/pointmaze-eval-v0", eval_env=evaluation, algorithm_name="random")
    recorded = minari.load_dataset("test/pointmaze-eval-v0")
    ds = data.load("minari:test/pointmaze-eval-v0")
    kwargs = task_kwargs(ds.metadata)
    assert kwargs["maze_map"] == goal_map and kwargs["max_episode_steps"] == 300 and "continuing_task" not in kwargs
    goal = np.asarray(ds.metadata["rewards_relabelled_to"][0])
    near = np.linalg.norm(ds.next_observations[:, :2] - goal, axis=1) <= 0.45
    assert near.any() and sum(float(np.sum(e.rewards)) for e in recorded.iterate_episodes()) == 0.0
    np.testing.assert_array_equal(ds.rewards, near.astype(np.float32))
    np.testing.assert_array_equal(ds.terminals.astype(bool), near)
    assert ds.num_episodes >= 3  # the recorded episodes' ends stay episode ends
    with pytest.raises(EnotoError, match="defined on PointMaze_UMaze-v3, not on --env PointMaze_Large-v3"):
        task_kwargs(ds.metadata, "PointMaze_Large-v3")


def test_the_online_and_evaluation_environments_are_made_with_the_datasets_task(umaze_file, tmp_path, monkeypatch):
    from enoto.run import experiment

    made = []
    real = experiment.make_env

    def recording(env_id, seed=None, kwargs=None):
        made.append(kwargs)
        return real(env_id, seed=seed, kwargs=kwargs)

    monkeypatch.setattr(experiment, "make_env", recording)
    # the environments are made before either phase runs; the phases' training is not what is tested here
    monkeypatch.setattr(experiment, "pretrain_seeds", lambda states, *args, **kwargs: states)
    monkeypatch.setattr(experiment, "finetune_seeds", lambda *args, **kwargs: None)
    run = build_run_config(
        "lapo",
        "PointMaze_UMaze-v3",
        str(umaze_file),
        preset="smoke",
        offline_steps=2,
        online_steps=4,
        overrides={"offline_eval_interval": 2, "online_eval_interval": 4},
    )
    experiment.run_experiment(run, tmp_path / "run", progress=False)
    expected = task_kwargs(data.load(umaze_file).metadata)
    assert len(made) == 2 and all(k == expected for k in made)  # the online environment and the evaluation one
    assert json.loads((tmp_path / "run" / "config.json").read_text())["dataset_card"]["task_kwargs"] == expected


def test_maze_tasks_get_each_methods_official_settings():
    iql = build_run_config("iql", "AntMaze_UMaze-v4", "x", preset="smoke")
    lapo = build_run_config("enoto-lapo", "AntMaze_UMaze-v4", "x", preset="smoke")
    point = build_run_config("lapo", "PointMaze_UMaze-v3", "x", preset="smoke")
    hopper = build_run_config("iql", "Hopper-v5", "x", preset="smoke")
    assert (iql.offline.reward_shift, iql.offline.expectile, iql.online.advantage_temperature) == (-1.0, 0.9, 10.0)
    assert iql.offline.reward_normalization == "none" and hopper.offline.reward_normalization == "none"
    assert (lapo.offline.value_lambda, lapo.online.reward_normalization, lapo.online.num_critics) == (
        0.7,
        "antmaze",
        10,
    )
    assert (point.offline.kl_weight, point.offline.value_lambda, point.offline.reward_normalization) == (
        0.3,
        1.0,
        "max_r",
    )
    assert build_run_config("pex", "PointMaze_UMaze-v3", "x", preset="smoke").online.reward_shift == -1.0
    overridden = build_run_config("lapo", "PointMaze_UMaze-v3", "x", preset="smoke", overrides={"kl_weight": "1.0"})
    assert overridden.offline.kl_weight == 1.0  # --set wins over the task's settings
    assert set(TASK_SETTINGS) == {"antmaze", "pointmaze"}


def test_bad_maze_names_are_one_line_errors():
    with pytest.raises(EnotoError, match="pointmaze-"):
        maze_generation.parse_name("pointmaze-huge-v3")
    proc = subprocess.run(
        [sys.executable, "-m", "enoto.cli", "data", "make", "pointmaze-tiny-v3", "--no-progress"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert (
        proc.returncode == 2 and "Traceback" not in proc.stderr and "pointmaze-{umaze,medium,large}-v3" in proc.stderr
    )


def test_lapo_trains_on_a_generated_maze_and_reports_success_rates(umaze_file, tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "enoto.cli",
            "run",
            "--method",
            "lapo",
            "--dataset",
            str(umaze_file),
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
    assert all(e["success_rate"] == pytest.approx(e["return"]) and e["success_rate"] in (0.0, 1.0) for e in evals)
    config = json.loads((out / "config.json").read_text())["run"]
    assert config["env_id"] == "PointMaze_UMaze-v3" and config["offline"]["kl_weight"] == 0.3

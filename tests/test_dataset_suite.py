"""Generation of the D4RL-style suite (smoke preset), Minari datasets, bad files from the CLI."""

import json
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from enoto import data
from enoto.errors import EnotoError
from enoto.generation import locomotion as generate
from enoto.machine.cores import usable_cores

# one pytest-xdist worker runs this file's tests, so its module fixture is built once (`make test`: --dist loadgroup)
pytestmark = pytest.mark.xdist_group("dataset-suite")

KINDS = ("medium", "medium-replay", "expert", "medium-expert", "random")


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    root = tmp_path_factory.mktemp("cache")
    mp = pytest.MonkeyPatch()
    mp.setenv("ENOTO_DATA_DIR", str(root))
    trainings = []
    real = generate.train_behaviour

    def counting(*a, **k):
        trainings.append(a)
        return real(*a, **k)

    mp.setattr(generate, "train_behaviour", counting)
    paths = {kind: generate.make(f"hopper-{kind}-v5", preset="smoke", progress=False) for kind in KINDS}
    mp.undo()
    return paths, trainings, root


def test_one_behaviour_run_serves_every_kind(suite):
    paths, trainings, root = suite
    assert len(trainings) == 1
    assert all(p.parent == root and p.exists() for p in paths.values())
    assert not list(root.rglob("*.partial*"))


def test_the_same_command_makes_the_same_bytes(suite, tmp_path, monkeypatch):
    # the docs give each file's sha256 with the command that makes it: a second behaviour run from
    # an empty cache must write an identical file
    import hashlib

    paths, _, _ = suite
    monkeypatch.setenv("ENOTO_DATA_DIR", str(tmp_path))
    again = generate.make("hopper-medium-replay-v5", preset="smoke", progress=False)
    digest = [hashlib.sha256(p.read_bytes()).hexdigest() for p in (paths["medium-replay"], again)]
    assert digest[0] == digest[1]


@pytest.mark.parametrize("kind", KINDS)
def test_generated_layout_caps_and_metadata(suite, kind):
    path = suite[0][kind]
    with h5py.File(path) as f:
        for key in (
            "observations",
            "actions",
            "rewards",
            "terminals",
            "timeouts",
            "next_observations",
            "infos/qpos",
            "infos/qvel",
            "infos/action_log_probs",
            "metadata/task",
            "metadata/seed",
            "metadata/random_return",
            "metadata/versions",
        ):
            assert key in f, key
        for key in ("observations", "actions", "rewards", "next_observations"):
            assert f[key].dtype == np.float32, key
        term, tout = f["terminals"][()], f["timeouts"][()]
        assert not np.any(term & tout) and (term[-1] or tout[-1])
        n = len(f["rewards"])
        assert all(len(f[k]) == n for k in ("observations", "actions", "infos/qpos"))
        if kind != "random":
            assert "metadata/expert_return" in f and "metadata/snapshot_step" in f
    ds = data.load(path)
    assert ds.episode_lengths.max() <= 1000
    # within an episode the stored successor is the next row's observation
    with h5py.File(path) as f:
        obs, nxt = f["observations"][()], f["next_observations"][()]
        cont = ~(f["terminals"][()] | f["timeouts"][()])[:-1]
        assert np.allclose(nxt[:-1][cont], obs[1:][cont])


def test_medium_expert_is_medium_followed_by_expert(suite):
    paths = suite[0]
    with h5py.File(paths["medium"]) as m, h5py.File(paths["expert"]) as e, h5py.File(paths["medium-expert"]) as me:
        np.testing.assert_array_equal(
            me["observations"][()], np.concatenate([m["observations"][()], e["observations"][()]])
        )
    with h5py.File(paths["medium-replay"]) as f:
        assert len(f["rewards"]) == f["metadata/medium_step"][()]


def test_names_resolve_through_the_cache(suite, monkeypatch):
    paths, _, root = suite
    monkeypatch.setenv("ENOTO_DATA_DIR", str(root))
    assert paths["medium"].name == "hopper-medium-v5-smoke.hdf5"  # a smoke file never takes the full-size name
    assert data.resolve("hopper-medium-v5-smoke") == paths["medium"]
    with pytest.raises(EnotoError, match="the cache holds hopper-medium-v5-smoke"):
        data.resolve("hopper-medium-v5")
    out = subprocess.run(
        [sys.executable, "-m", "enoto.cli", "data", "list"],
        capture_output=True,
        text=True,
        env={**os.environ, "ENOTO_DATA_DIR": str(root)},
    ).stdout
    assert "hopper-medium-replay-v5-smoke" in out and "hopper-medium-v5-demo" in out


def test_reads_rewards_shaped_n_and_n1(tmp_path):
    n = 6
    base = dict(
        observations=np.arange(n * 2, dtype=np.float32).reshape(n, 2),
        actions=np.zeros((n, 1), np.float32),
        terminals=np.zeros(n, bool),
        timeouts=np.array([0, 0, 1, 0, 0, 1], bool),
    )
    for shape in ((n,), (n, 1)):
        path = tmp_path / f"r{len(shape)}.hdf5"
        with h5py.File(path, "w") as f:
            for k, v in base.items():
                f[k] = v
            f["rewards"] = np.ones(shape)
        ds = data.load(path)
        assert ds.rewards.shape == (4,) and ds.num_episodes == 2


def test_inf_values_are_refused(tmp_path):
    path = tmp_path / "inf.hdf5"
    with h5py.File(path, "w") as f:
        f["observations"] = np.zeros((4, 2))
        f["actions"] = np.array([[0.0], [np.inf], [0.0], [0.0]])
        f["rewards"] = np.zeros(4)
        f["terminals"] = np.zeros(4)
    with pytest.raises(EnotoError, match="inf.hdf5: key 'actions' holds NaN or infinite values \\(first at row 1\\)"):
        data.load(path)


def test_antmaze_dict_observations_flatten_like_d4rl():
    from enoto.data.minari_source import flatten_observation

    obs = {"observation": np.ones((5, 27)), "achieved_goal": np.full((5, 2), 7.0), "desired_goal": np.zeros((5, 2))}
    flat = flatten_observation(obs)
    assert flat.shape == (5, 29) and np.all(flat[:, :2] == 7.0) and np.all(flat[:, 2:] == 1.0)


def test_minari_dataset_from_data_collector(tmp_path, monkeypatch):
    minari = pytest.importorskip("minari", reason="the minari extra is not installed")
    import gymnasium as gym

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    env = minari.DataCollector(gym.make("Hopper-v5", max_episode_steps=25))
    steps, terms, truncs = 0, 0, 0
    for ep in range(4):
        env.reset(seed=ep)
        env.action_space.seed(ep)
        while True:
            _, _, term, trunc, _ = env.step(env.action_space.sample())
            steps += 1
            if term or trunc:
                terms += int(term)
                truncs += int(trunc and not term)
                break
    env.create_dataset(
        "test/hopper-tiny-v0", eval_env="Hopper-v5", ref_min_score=-10.0, ref_max_score=50.0, algorithm_name="random"
    )
    ds = data.load("minari:test/hopper-tiny-v0")
    assert len(ds) == steps and ds.num_episodes == 4
    assert ds.terminals.sum() == terms and ds.timeouts.sum() == truncs
    assert ds.metadata["ref_min_score"] == -10.0
    card = data.summary(ds, "Hopper-v5")
    assert card["reference"] == "dataset"


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "enoto.cli", *map(str, args)], capture_output=True, text=True)


def test_data_info_refuses_actions_outside_the_action_space(tmp_path, hopper_file):
    path = tmp_path / "hopper-wide.hdf5"
    ds = data.load(hopper_file)
    arrays = {k: v for k, v in ds.transitions().items()}
    arrays["actions"] = arrays["actions"] * 3.0
    arrays["timeouts"] = ds.timeouts
    data.write_hdf5(path, arrays, {"env_id": "Hopper-v5"})
    plot = tmp_path / "hist.png"
    proc = _cli("data", "info", path, "--plot", plot)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "hopper-wide.hdf5: key 'actions'" in proc.stderr and "action space" in proc.stderr
    assert not plot.exists()


def test_data_info_plot_and_json(hopper_file, tmp_path):
    plot = tmp_path / "hist.png"
    card = json.loads(_cli("data", "info", hopper_file, "--json", "--plot", plot).stdout)
    assert plot.stat().st_size > 1000 and card["env_id"] == "Hopper-v5"
    assert {"length_min", "length_max", "normalized_return_min", "action_min", "reference"} <= set(card)


def test_an_interrupted_make_leaves_no_file_and_restarts(tmp_path, monkeypatch):
    monkeypatch.setenv("ENOTO_DATA_DIR", str(tmp_path))
    real_rollout = generate.rollout

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(generate, "rollout", interrupted)
    with pytest.raises(KeyboardInterrupt):
        generate.make("hopper-expert-v5", preset="smoke", progress=False)
    assert not list(tmp_path.glob("*.hdf5")) and not list(tmp_path.rglob("*.partial*"))
    assert (tmp_path / "behaviour" / "hopper-seed0-smoke" / "run.json").exists()  # the behaviour run is kept
    monkeypatch.setattr(generate, "rollout", real_rollout)
    monkeypatch.setattr(
        generate, "train_behaviour", lambda *a, **k: pytest.fail("the cached behaviour run must be reused")
    )
    path = generate.make("hopper-expert-v5", preset="smoke", progress=False)
    assert path.exists() and data.load(path).num_episodes >= 1


@pytest.mark.skipif(len(usable_cores()) < 2, reason="a one-core machine runs XLA on one thread anyway")
def test_data_make_runs_xla_on_one_core_whatever_the_machine_has(tmp_path):
    # XLA's thread count reaches a 256-wide behaviour run's numbers (docs/datasets.md), so the CLI
    # starts XLA on one core: the file is then the same on a 2-core and a 64-core machine
    proc = subprocess.run(
        [sys.executable, "-m", "enoto.cli", "data", "make", "hopper-medium-v5", "--preset", "smoke", "--no-progress"],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "ENOTO_DATA_DIR": str(tmp_path)},
    )
    assert proc.returncode == 0, proc.stderr
    assert len(data.load(json.loads(proc.stdout)["path"])) > 0
    run = json.loads((tmp_path / "behaviour" / "hopper-seed0-smoke" / "run.json").read_text())
    assert run["cores"] == 1

"""`enoto evaluate CHECKPOINT`: any checkpoint enoto writes, evaluated as training evaluates, one
JSON line; refusals in one line with exit 2; `--video` records the first episode."""

import importlib.util
import json
import sys

import gymnasium as gym
import pytest

from enoto import envs
from enoto.cli import main as cli
from enoto.run.logger import read_metrics
from enoto.views import video


def _evaluate(capsys, *args) -> dict:
    cli.main(["evaluate", *map(str, args)])
    [line] = capsys.readouterr().out.strip().splitlines()
    return json.loads(line)


def _refused(capsys, *args) -> str:
    with pytest.raises(SystemExit) as exit_:
        cli.main(["evaluate", *map(str, args)])
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_.value.code == 2 and len(err) == 1 and err[0].startswith("enoto: error: "), err
    return err[0]


@pytest.mark.parametrize(
    "name,phase", [("offline_final", "offline"), ("online_final", "online"), ("offline_latest", "offline")]
)
def test_a_run_folders_checkpoint_scores_what_its_last_evaluation_scored(smoke_run, capsys, name, phase):
    result = _evaluate(capsys, smoke_run / "checkpoints" / f"{name}.ckpt")
    last = [r for r in read_metrics(smoke_run / "metrics.jsonl") if r["kind"] == "eval" and r["phase"] == phase][-1]
    assert (result["method"], result["env_id"], result["phase"]) == ("enoto-cql", "Hopper-v5", phase)
    assert result["episodes"] == 1  # the smoke preset's eval_episodes
    assert result["return"] == last["return"] and result["normalized_score"] == last["normalized_score"]
    assert result["return_std"] == 0.0


def test_episodes_and_seed_and_an_agent_save_file(smoke_run, capsys, tmp_path):
    ckpt = smoke_run / "checkpoints" / "online_final.ckpt"
    result = _evaluate(capsys, ckpt, "--episodes", 3, "--seed", 7)
    assert (result["episodes"], result["seed"]) == (3, 7) and result["return_std"] > 0
    assert isinstance(result["normalized_score"], float)
    saved = enoto_agent_save(ckpt, tmp_path / "agent.ckpt")  # the API's own format
    again = _evaluate(capsys, saved, "--episodes", 3, "--seed", 7)
    assert (again["return"], again["return_std"], again["phase"]) == (result["return"], result["return_std"], "online")


def enoto_agent_save(ckpt, path):
    import enoto

    return enoto.Agent.load(ckpt).save(path)


def test_bad_checkpoints_are_refused_in_one_line(smoke_run, capsys, tmp_path):
    assert "missing.ckpt' not found" in _refused(capsys, tmp_path / "missing.ckpt")
    (tmp_path / "junk.ckpt").write_bytes(b"\x00" * 64)
    assert "is not an enoto checkpoint" in _refused(capsys, tmp_path / "junk.ckpt")
    lone = tmp_path / "lone.ckpt"  # a run folder's checkpoint copied away from its config.json
    lone.write_bytes((smoke_run / "checkpoints" / "online_final.ckpt").read_bytes())
    assert "config.json' does not exist" in _refused(capsys, lone)
    ckpt = smoke_run / "checkpoints" / "online_final.ckpt"
    assert "expected 17/6 for Walker2d-v5" in _refused(capsys, ckpt, "--env", "Walker2d-v5")
    assert "--episodes 0" in _refused(capsys, ckpt, "--episodes", 0)
    assert "ending in .mp4" in _refused(capsys, ckpt, "--video", tmp_path / "ep.gif")


def _short_episodes(monkeypatch, steps=15):
    """The recorded environment cut at ``steps`` steps: MuJoCo renders on the CPU here (~0.15 s a frame)."""
    monkeypatch.setattr(
        video,
        "make_env",
        lambda env_id, seed=None, kwargs=None: envs.make_env(
            env_id, seed, {**(kwargs or {}), "max_episode_steps": steps}
        ),
    )


def _unset(monkeypatch, name):
    monkeypatch.setenv(name, "")  # recorded, so that the test's end unsets what the command set
    monkeypatch.delenv(name)


@pytest.mark.skipif(importlib.util.find_spec("imageio_ffmpeg") is None, reason="the video extra is not installed")
@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")  # the test's reader starts ffmpeg (fork + exec)
def test_video_records_the_first_episode_to_an_mp4(smoke_run, capsys, tmp_path, monkeypatch):
    import ctypes.util

    import imageio.v2 as imageio

    if ctypes.util.find_library("EGL") is None:
        pytest.skip("no EGL library here for MuJoCo's off-screen rendering")
    _unset(monkeypatch, "MUJOCO_GL")  # off-screen EGL by default
    _unset(monkeypatch, "PYOPENGL_PLATFORM")
    _short_episodes(monkeypatch)
    out = tmp_path / "videos" / "first.mp4"
    result = _evaluate(capsys, smoke_run / "checkpoints" / "online_final.ckpt", "--episodes", 2, "--video", out)
    assert result["video"] == str(out) and result["episode_length"] == 15
    with imageio.get_reader(out) as reader:
        frames = [frame for frame in reader]
    assert len(frames) == 16 and frames[0].ndim == 3 and frames[0].std() > 0  # reset + 15 steps, one episode


def test_video_without_its_writer_or_a_renderer_is_one_line(smoke_run, capsys, tmp_path, monkeypatch):
    ckpt = smoke_run / "checkpoints" / "online_final.ckpt"
    with monkeypatch.context() as m:
        m.setitem(sys.modules, "imageio_ffmpeg", None)
        assert "pip install 'enoto[video]'" in _refused(capsys, ckpt, "--video", tmp_path / "a.mp4")

    class NoDisplay(gym.Wrapper):
        def render(self):
            raise RuntimeError("No OpenGL backend could be imported.\nsecond line")

    monkeypatch.setattr(video, "require_writer", lambda: None)
    monkeypatch.setattr(video, "make_env", lambda env_id, seed=None, kwargs=None: NoDisplay(envs.make_env(env_id)))
    monkeypatch.setenv("MUJOCO_GL", "egl")
    line = _refused(capsys, ckpt, "--video", tmp_path / "b.mp4")
    assert "cannot render off-screen here with MUJOCO_GL=egl (RuntimeError: No OpenGL backend" in line
    assert not (tmp_path / "a.mp4").exists() and not (tmp_path / "b.mp4").exists()


def test_a_renderer_that_fails_for_real_is_still_one_line(smoke_run, tmp_path):
    """GLFW without a display: MuJoCo's and GLFW's own warnings and finaliser errors stay unprinted."""
    import os
    import subprocess

    pytest.importorskip("imageio_ffmpeg")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "enoto.cli",
            "evaluate",
            str(smoke_run / "checkpoints" / "online_final.ckpt"),
            "--video",
            str(tmp_path / "a.mp4"),
        ],
        env={**env, "MUJOCO_GL": "glfw"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "cannot render off-screen here with MUJOCO_GL=glfw" in lines[0] and not (tmp_path / "a.mp4").exists()


def test_a_dataset_with_its_own_references_normalises_the_score(smoke_run, capsys, tmp_path, hopper_file):
    """A run on a dataset that carries ref_min_score/ref_max_score (Minari's) is scored by them."""
    from enoto.data import load, write_hdf5

    data = load(hopper_file)
    own = tmp_path / "own-refs.hdf5"
    write_hdf5(
        own,
        {
            k: getattr(data, k)
            for k in ("observations", "actions", "rewards", "next_observations", "terminals", "timeouts")
        },
        {"env_id": "Hopper-v5", "ref_min_score": 0.0, "ref_max_score": 1000.0},
    )
    config = json.loads((smoke_run / "config.json").read_text())
    config["run"]["dataset"] = str(own)
    config["dataset_card"] = {**config["dataset_card"], "reference": "dataset"}
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps(config))
    (run / "checkpoints" / "online_final.ckpt").write_bytes(
        (smoke_run / "checkpoints" / "online_final.ckpt").read_bytes()
    )
    result = _evaluate(capsys, run / "checkpoints" / "online_final.ckpt")
    assert result["reference"] == "dataset" and result["normalized_score"] == pytest.approx(result["return"] / 10)


def test_a_run_folder_stands_for_its_last_checkpoint(smoke_run, capsys, tmp_path):
    result = _evaluate(capsys, smoke_run)
    assert result["checkpoint"] == str(smoke_run / "checkpoints" / "online_final.ckpt") and result["phase"] == "online"
    last = [r for r in read_metrics(smoke_run / "metrics.jsonl") if r["kind"] == "eval"][-1]
    assert result["normalized_score"] == last["normalized_score"]
    pre = tmp_path / "pre"  # a pre-training: its offline_final
    (pre / "checkpoints").mkdir(parents=True)
    (pre / "config.json").write_bytes((smoke_run / "config.json").read_bytes())
    (pre / "checkpoints" / "offline_final.ckpt").write_bytes(
        (smoke_run / "checkpoints" / "offline_final.ckpt").read_bytes()
    )
    assert _evaluate(capsys, pre)["phase"] == "offline"
    import shutil

    from enoto.run import checkpoints

    extended = tmp_path / "extended"  # a run extended past its end and stopped: online_latest is the later
    shutil.copytree(smoke_run, extended)
    state, config, meta = checkpoints.load(extended / "checkpoints" / "online_final.ckpt")
    later = {**meta["extra"], "step": int(meta["extra"]["step"]) + 100}
    checkpoints.save(extended / "checkpoints" / "online_latest.ckpt", state, config, later)
    assert _evaluate(capsys, extended)["checkpoint"] == str(extended / "checkpoints" / "online_latest.ckpt")
    (tmp_path / "empty").mkdir()
    assert "holds no checkpoint" in _refused(capsys, tmp_path / "empty")

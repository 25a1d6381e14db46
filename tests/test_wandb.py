"""The optional writers beside metrics.jsonl: Weights & Biases (`--wandb`, offline mode here) and
the TensorBoard hint; a missing extra is refused in one line before the output folder exists."""

import importlib.util
import json
import sys

import pytest

from enoto.cli import main as cli
from enoto.run.logger import MetricsLogger, read_metrics, scalars

HAS_WANDB = importlib.util.find_spec("wandb") is not None
SMOKE = ["--env", "Hopper-v5", "--preset", "smoke", "--no-progress"]


@pytest.fixture
def fresh_wandb():
    """wandb's process-wide settings (mode, key) made anew around the test."""
    import wandb

    wandb.teardown()
    yield
    wandb.teardown()


def _offline_wandb(monkeypatch, folder):
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_DIR", str(folder))
    monkeypatch.setenv("WANDB_SILENT", "true")
    monkeypatch.delenv("WANDB_PROJECT", raising=False)


@pytest.mark.skipif(not HAS_WANDB, reason="wandb is not installed (pip install 'enoto[wandb]')")
def test_wandb_offline_run_records_the_tensorboard_scalars_and_the_config(tmp_path, monkeypatch, capsys, fresh_wandb):
    _offline_wandb(monkeypatch, tmp_path / "wandb-dir")
    (tmp_path / "wandb-dir").mkdir()
    out = tmp_path / "run"
    cli.main(
        [
            "run",
            "--method",
            "sac",
            "--out",
            str(out),
            *SMOKE,
            "--set",
            "online_steps=120",
            "learning_starts=60",
            "online_eval_interval=60",
            "log_interval=40",
            "--wandb",
        ]
    )
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["online"]["step"] == 120  # stdout: JSON only
    [run_dir] = (tmp_path / "wandb-dir" / "wandb").glob("offline-run-*")
    [history] = run_dir.glob("run-*.wandb")
    written = history.read_bytes()
    records = read_metrics(out / "metrics.jsonl")
    expected = {tag for r in records for tag in scalars(r["kind"], r["phase"], r)}
    assert {"eval/normalized_score", "online/critic_loss"} <= expected
    missing = [tag for tag in expected if tag.encode() not in written]
    assert not missing, missing  # every scalar TensorBoard would show
    assert b"total_step" in written and b"online_steps" in written and b"learning_starts" in written  # the run's config


def test_a_missing_wandb_is_refused_in_one_line_before_the_folder_exists(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "wandb", None)  # import wandb now raises ImportError
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as exit_:
        cli.main(["run", "--method", "sac", "--out", str(out), *SMOKE, "--wandb"])
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_.value.code == 2 and len(err) == 1, err
    assert "pip install 'enoto[wandb]'" in err[0] and err[0].startswith("enoto: error: --wandb")
    assert not out.exists()
    with pytest.raises(SystemExit):  # refused first, before the dataset is even read
        cli.main(
            [
                "run",
                "--method",
                "cql-sac",
                "--dataset",
                str(tmp_path / "missing.hdf5"),
                "--out",
                str(out),
                *SMOKE,
                "--wandb",
            ]
        )
    assert "--wandb needs the wandb extra" in capsys.readouterr().err


@pytest.mark.skipif(not HAS_WANDB, reason="wandb is not installed (pip install 'enoto[wandb]')")
def test_a_wandb_login_refusal_is_one_enoto_error(tmp_path, monkeypatch, fresh_wandb):
    from enoto.errors import EnotoError

    monkeypatch.setenv("WANDB_MODE", "online")
    monkeypatch.setenv("WANDB_DIR", str(tmp_path))
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.netrc, no saved key
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setattr(sys, "stdin", open("/dev/null"))  # no terminal to prompt on
    with pytest.raises(EnotoError, match="wandb login"):
        MetricsLogger(tmp_path / "run", wandb=True)


def test_tensorboard_says_how_to_view_its_logs(tmp_path, capsys):
    pytest.importorskip("tensorboardX")
    logger = MetricsLogger(tmp_path, tensorboard=True)
    logger.log("eval", "online", 10, {"return": 1.0, "normalized_score": 2.0}, total_step=10)
    logger.close()
    [line] = capsys.readouterr().err.strip().splitlines()
    assert f"tensorboard --logdir {tmp_path / 'tensorboard'}" in line
    assert list((tmp_path / "tensorboard").glob("events.out.tfevents.*"))


def test_the_missing_tensorboard_extra_says_how_to_view_the_logs(tmp_path, monkeypatch):
    from enoto.errors import EnotoError

    monkeypatch.setitem(sys.modules, "tensorboardX", None)
    with pytest.raises(EnotoError, match=r"enoto\[tensorboard\].*tensorboard --logdir OUT/tensorboard"):
        MetricsLogger(tmp_path / "run", tensorboard=True)
    assert not (tmp_path / "run").exists()


def test_a_resumed_run_goes_on_in_the_w_and_b_run_it_opened(tmp_path, monkeypatch):
    """W&B itself replaced by a recorder: the first opening records a new id in the folder, a
    resumed one passes that id with resume="allow", a new run in another folder gets another id."""
    import types

    calls = []

    class Run:
        def define_metric(self, *args, **kwargs):
            pass

        def log(self, *args, **kwargs):
            pass

        def finish(self):
            pass

    fake = types.SimpleNamespace(
        init=lambda **kw: calls.append(kw) or Run(), errors=types.SimpleNamespace(Error=RuntimeError)
    )
    monkeypatch.setitem(sys.modules, "wandb", fake)
    MetricsLogger(tmp_path / "a", wandb=True).close()
    MetricsLogger(tmp_path / "a", wandb=True, append=True).close()
    MetricsLogger(tmp_path / "b", wandb=True).close()
    first, resumed, other = calls
    assert first["id"] == resumed["id"] == (tmp_path / "a" / "wandb-run-id").read_text().strip()
    assert resumed["resume"] == "allow" and other["id"] != first["id"]

"""The Python API's habits from other libraries: fit/fit_online callbacks, `dir(enoto)`, and the
CLI's compilation cache for `import enoto`."""

import os
import subprocess
import sys

import enoto
from enoto.run.logger import read_metrics


def test_fit_and_fit_online_call_back_with_every_record_they_log(tmp_path, hopper_file):
    agent = enoto.Agent("enoto-cql", env_id="Hopper-v5", preset="smoke")  # log and evaluate every 20 offline steps
    offline, online = [], []
    agent.fit(str(hopper_file), steps=40, out=tmp_path / "offline", callback=offline.append)
    agent.fit_online(steps=150, callback=online.append)  # log every 20 steps, evaluate at 150; updates after 100

    assert [(r["kind"], r["step"]) for r in offline] == [("train", 20), ("eval", 20), ("train", 40), ("eval", 40)]
    written = [
        {k: v for k, v in r.items() if k != "time"} for r in read_metrics(tmp_path / "offline" / "metrics.jsonl")
    ]
    assert offline == written  # what the loop logged, as plain numbers
    assert all(r["phase"] == "offline" and isinstance(r["critic_loss"], float) for r in offline if r["kind"] == "train")

    train = [r for r in online if r["kind"] == "train"]
    evals = [r for r in online if r["kind"] == "eval"]
    assert [r["step"] for r in train] == [20, 40, 60, 80, 100, 120, 140, 150]
    assert [r["step"] for r in evals] == [150] and isinstance(evals[0]["normalized_score"], float)
    assert all("critic_loss" in r and "actor_loss" in r for r in train if r["step"] > 100)
    assert all(r["phase"] == "online" for r in online)


def test_dir_lists_the_lazy_names():
    names = dir(enoto)
    assert "Agent" in names and "data" in names and "__version__" in names
    assert set(enoto.__all__) >= {"Agent", "data"}


def _python(code: str, home) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    return subprocess.run(
        [sys.executable, "-c", code],
        env={**env, "HOME": str(home)},
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )


def test_the_api_uses_the_clis_compilation_cache_without_importing_jax_first(tmp_path):
    code = (
        "import sys, os, enoto; jax_first = 'jax' in sys.modules; enoto.Agent; "
        "print(jax_first, os.environ['JAX_COMPILATION_CACHE_DIR'])"
    )
    assert _python(code, tmp_path).stdout.split() == ["False", str(tmp_path / ".cache" / "enoto" / "xla")]


def test_jax_imported_before_enoto_gets_the_cache_folder_too(tmp_path):
    code = "import jax, enoto; print(jax.config.jax_compilation_cache_dir)"
    assert _python(code, tmp_path).stdout.strip() == str(tmp_path / ".cache" / "enoto" / "xla")


def test_zero_steps_train_nothing_and_negative_ones_are_refused(hopper_file):
    import jax
    import pytest

    from enoto.run import checkpoints

    agent = enoto.Agent("enoto-cql", env_id="Hopper-v5", preset="smoke")
    before = jax.device_get(agent.state)
    agent.fit(str(hopper_file), steps=0)
    assert checkpoints.params_equal(jax.device_get(agent.state), before)  # 0 means 0, not the preset's 40
    agent.fit_online(steps=0)
    assert int(jax.device_get(agent.state).step) == int(before.step)
    with pytest.raises(ValueError, match="steps must be >= 0"):
        agent.fit(str(hopper_file), steps=-1)


def test_a_callback_returning_false_ends_the_phase_there(tmp_path, hopper_file):
    agent = enoto.Agent("enoto-cql", env_id="Hopper-v5", preset="smoke")
    seen = []

    def stop_at_the_first_evaluation(record):
        seen.append(record)
        return False if record["kind"] == "eval" else None  # None (most callbacks' return) goes on

    agent.fit(str(hopper_file), steps=40, out=tmp_path / "offline", callback=stop_at_the_first_evaluation)
    assert [(r["kind"], r["step"]) for r in seen] == [("train", 20), ("eval", 20)]
    assert int(agent.state.step) == 20
    from enoto.run import checkpoints

    assert checkpoints.read_meta(tmp_path / "offline" / "checkpoints" / "offline_final.ckpt")["extra"]["step"] == 20
    online = []
    agent.fit_online(steps=150, callback=lambda r: online.append(r) or (False if r["kind"] == "train" else None))
    assert [r["step"] for r in online if r["kind"] == "train"] == [20]

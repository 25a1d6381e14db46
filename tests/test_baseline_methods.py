"""The baselines' methods from the command line, two seeds in one vmapped process, on real
Hopper-v5 (smoke preset): their configs, both phases' evaluations, their checkpoints, and their
resume after a crash in the online phase."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
from helpers import assert_resumed, cli_main, crash_after_online_step

from enoto.run import checkpoints
from enoto.run.logger import read_metrics

EXPECTED = {
    "iql": lambda cfg: cfg.expectile == 0.9 and cfg.advantage_value == "before_step" and cfg.switch_target == "critic",
    "awac": lambda cfg: cfg.batch_size == 32 and cfg.awac_lambda == 1.0 and cfg.backup == "squashed",
    # online: CORL's calibration is off; the observation statistics were resolved from the data
    "calql": lambda cfg: cfg.cql_lower_bound == "none" and cfg.backup == "sampled" and cfg.observation_std is not None,
    "pex": lambda cfg: cfg.expand and cfg.inv_temperature == 10.0,
    "br": lambda cfg: cfg.num_agents == 5 and cfg.conservative_weight == 0.0,
    "enoto-lapo": lambda cfg: cfg.num_critics == 10 and cfg.exploration == "ucb" and cfg.observation_std is not None,
}
LEARNER = {"iql": "iql", "awac": "awac", "calql": "sacn", "pex": "pex", "br": "br", "enoto-lapo": "lapo"}


@pytest.mark.parametrize("method", sorted(EXPECTED))
def test_cli_runs_the_method_for_two_seeds_at_once_and_resumes_it(method, tmp_path, hopper_file, capfd):
    """Two seeds in one process, each seed's files its own; then a crash after the online
    checkpoint at step 150 and ``--resume``: each seed resumes with the replay it saved (its
    columns and rows; Balanced Replay's priorities file beside it), helpers.assert_resumed. The
    command runs in this process (its main, exit code and everything written to the stderr file),
    so that the resume reuses the first run's compiled programs."""
    out = tmp_path / method
    args = [
        "run",
        "--method",
        method,
        "--dataset",
        hopper_file,
        "--env",
        "Hopper-v5",
        "--out",
        out,
        "--preset",
        "smoke",
        "--no-progress",
        "--seeds",
        "0,1",
    ]
    code, _, err = cli_main(capfd, *args)
    assert code == 0, err
    learner = LEARNER[method]
    for k in (0, 1):
        run = json.loads((out / f"seed{k}" / "config.json").read_text())["run"]
        assert run["seed"] == k and run["offline"]["learner"] == run["online"]["learner"] == learner
        records = read_metrics(out / f"seed{k}" / "metrics.jsonl")
        evals = [r for r in records if r["kind"] == "eval"]
        assert {r["phase"] for r in evals} == {"offline", "online"} and all(np.isfinite(r["return"]) for r in evals)
        assert all(np.isfinite(r["dataset_q"]) for r in records if r["kind"] == "train" and "dataset_q" in r)
        _, config, meta = checkpoints.load(out / f"seed{k}" / "checkpoints" / "online_final.ckpt")
        assert meta["learner"] == learner and EXPECTED[method](config)
    saved = [crash_after_online_step(out / f"seed{k}") for k in (0, 1)]
    assert all(("priorities" in s) == (method == "br") for s in saved)
    if method == "br":  # its replay has two parts: one of them gone is one line, not a traceback
        broken = tmp_path / "broken"
        shutil.copytree(out, broken)
        (broken / "seed0" / "checkpoints" / "online_buffer.npz").unlink()
        at = args.index("--out") + 1
        code, _, err = cli_main(capfd, *args[:at], broken, *args[at + 1 :], "--resume")
        assert code == 2 and "Traceback" not in err, err
        assert "lacks its part 'buffer'" in err.strip().splitlines()[-1]
    code, _, err = cli_main(capfd, *args, "--resume")
    assert code == 0, err
    for k in (0, 1):
        assert_resumed(out / f"seed{k}", saved[k])


@pytest.mark.parametrize("method", sorted(EXPECTED))
def test_api_fits_offline_then_online_and_round_trips(method, hopper_file, tmp_path):
    import enoto

    agent = enoto.Agent(method, env_id="Hopper-v5", preset="smoke")
    agent.fit(str(hopper_file), steps=20)
    agent.fit_online(steps=150)
    assert agent.predict(np.zeros(11, np.float32)).shape == (3,)
    again = enoto.Agent.load(agent.save(tmp_path / "agent.ckpt"))
    assert again.method == method and again.phase == "online" and checkpoints.params_equal(again.state, agent.state)


def test_sweep_short_form_runs_a_baseline_keeping_the_dataset_and_one_of_several_agents(tmp_path, hopper_file):
    """Through a sweep: a baseline that keeps the dataset in its buffer (IQL) and one of several
    agents (BR); every method's own run is tested above, two seeds at once (SAC from scratch
    through a sweep: tests/test_sweep.py). One worker, so that it reads the programs the two-seed
    runs above left in the shared compilation cache (a pool's workers keep folders of their own)."""
    out = tmp_path / "grid"
    methods = ["br", "iql"]
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "enoto.cli",
            "sweep",
            "--methods",
            ",".join(methods),
            "--datasets",
            str(hopper_file),
            "--env",
            "Hopper-v5",
            "--seeds",
            "2",
            "--preset",
            "smoke",
            "--online-steps",
            "150",
            "--out",
            str(out),
            "--no-progress",
            "--workers",
            "1",
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.strip().splitlines()[-1])["status"] == {"ran": 2 * len(methods)}  # × 2 seeds
    rows = json.loads((out / "summary.json").read_text())["runs"]
    assert {r["method"] for r in rows} == set(methods)
    assert all(r["final_normalized_score"] is not None for r in rows)

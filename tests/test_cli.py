"""The command line end to end on real Hopper-v5, smoke preset, and every bad-input case."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from helpers import assert_resumed, cli_main, crash_after_online_step

from enoto.run.logger import read_metrics


def enoto(*args, check=True):
    proc = subprocess.run(
        [sys.executable, "-m", "enoto.cli", *map(str, args)], capture_output=True, text=True, timeout=600
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}")
    return proc


def test_run_writes_config_metrics_checkpoints_and_curve(smoke_run):
    config = json.loads((smoke_run / "config.json").read_text())
    assert (
        config["run"]["online"]["num_critics"] == 10 and config["run"]["online"]["target_rule"] == "weighted_min_pair"
    )
    assert config["run"]["offline"]["conservative_weight"] == 5.0
    records = read_metrics(smoke_run / "metrics.jsonl")
    evals = [r for r in records if r["kind"] == "eval"]
    assert {r["phase"] for r in evals} == {"offline", "online"}
    for r in evals:
        assert {"step", "return", "normalized_score"} <= set(r)
    train = [r for r in records if r["kind"] == "train"]
    for key in (
        "critic_loss",
        "actor_loss",
        "temperature",
        "conservative_penalty",
        "dataset_q",
        "q_std",
        "sunrise_weight",
        "action_distance",
    ):
        assert any(key in r for r in train), key
    online_train = [r for r in train if r["phase"] == "online"]
    assert all(r["conservative_penalty"] == 0.0 for r in online_train if "conservative_penalty" in r)
    assert (smoke_run / "checkpoints" / "offline_final.ckpt").exists()
    assert (smoke_run / "checkpoints" / "online_final.ckpt").exists()
    assert (smoke_run / "curve.png").stat().st_size > 1000
    assert list((smoke_run / "tensorboard").glob("events.out.tfevents.*"))


def test_config_records_the_command_and_versions_and_every_metrics_line_its_time(smoke_run):
    import datetime

    config = json.loads((smoke_run / "config.json").read_text())
    assert config["enoto_version"] and config["jax_version"] and "--method" in config["command"]
    assert config["command"][config["command"].index("--method") + 1] == "enoto-cql"
    for record in read_metrics(smoke_run / "metrics.jsonl"):
        assert datetime.datetime.fromisoformat(record["time"]).tzinfo is not None


def test_a_refused_command_leaves_nothing_that_blocks_its_retry(smoke_run, tmp_path):
    """Refused before the folder is opened (Cal-QL's online batches need the dataset) or after (the
    checkpoint's learner is not the method's): no folder is left, and the corrected command runs."""
    out = tmp_path / "ft"
    ckpt = tmp_path / "lone.ckpt"  # outside its run folder: the checkpoint alone does not name a dataset
    ckpt.write_bytes((smoke_run / "checkpoints" / "offline_final.ckpt").read_bytes())
    common = ["--checkpoint", ckpt, "--env", "Hopper-v5", "--out", out, "--preset", "smoke", "--no-progress"]
    for method, says, extra in (
        ("calql", "it needs --dataset", []),  # before / after opening --out
        ("awac", "learner", ["--set", "online_buffer=empty"]),
    ):
        refused = enoto("finetune", "--method", method, *common, *extra, check=False)
        assert refused.returncode == 2 and says in refused.stderr and not out.exists(), refused.stderr
    enoto("finetune", "--method", "cqln-sacn", *common, "--set", "online_steps=110", "learning_starts=100")
    assert (out / "checkpoints" / "online_final.ckpt").exists()


@pytest.mark.parametrize("steps", [None, 0])
def test_a_method_that_pre_trains_without_a_dataset_is_one_line(tmp_path, capsys, steps):
    """Refused before any folder exists, with 0 offline steps too (those still start from the data);
    only a fine-tuning of a given checkpoint runs without one."""
    extra = [] if steps is None else ["--offline-steps", steps]
    code, _, err = cli_main(
        capsys,
        "run",
        "--method",
        "cql-sac",
        "--env",
        "Hopper-v5",
        "--out",
        tmp_path / "r",
        "--preset",
        "smoke",
        "--no-progress",
        *extra,
    )
    assert (
        code == 2
        and err.strip().splitlines()[-1] == "enoto: error: method 'cql-sac' pre-trains offline: it needs --dataset"
    )
    assert not (tmp_path / "r").exists()


def test_finetune_takes_method_env_preset_dataset_and_sizes_from_the_checkpoint(smoke_run, tmp_path, capsys):
    out = tmp_path / "ft"
    code, _, err = cli_main(
        capsys,
        "finetune",
        "--checkpoint",
        smoke_run / "checkpoints" / "offline_final.ckpt",
        "--out",
        out,
        "--no-progress",
        "--online-steps",
        110,
    )
    assert code == 0, err
    pre, fine = (json.loads((d / "config.json").read_text())["run"] for d in (smoke_run, out))
    for key in ("method", "env_id", "preset", "dataset"):
        assert fine[key] == pre[key], key
    assert fine["online"]["hidden_dims"] == pre["online"]["hidden_dims"] == [32, 32]
    lone = tmp_path / "lone.ckpt"  # no run folder beside it: the learner's sizes still come from it
    lone.write_bytes((smoke_run / "checkpoints" / "offline_final.ckpt").read_bytes())
    code, _, err = cli_main(capsys, "finetune", "--checkpoint", lone, "--out", tmp_path / "x")
    assert code == 2 and "give --method" in err and len(err.strip().splitlines()) == 1
    code, printed, _ = cli_main(
        capsys,
        "finetune",
        "--checkpoint",
        lone,
        "--method",
        "cqln-sacn",
        "--env",
        "Hopper-v5",
        "--out",
        tmp_path / "cpu",
        "--print-config",
    )
    lines = printed.splitlines()
    assert code == 0 and "preset = 'cpu'" in lines and "online.hidden_dims = (32, 32)  # checkpoint" in lines
    assert "online.compute_dtype = 'float32'  # checkpoint" in lines  # not the cpu preset's bfloat16
    for scratch in ("sac", "scratch"):  # no offline phase: nothing to fine-tune from
        code, _, err = cli_main(
            capsys,
            "finetune",
            "--checkpoint",
            smoke_run / "checkpoints" / "offline_final.ckpt",
            "--method",
            scratch,
            "--out",
            tmp_path / scratch,
        )
        assert code == 2 and "has no offline phase" in err and not (tmp_path / scratch).exists()


def test_same_seed_same_metrics(smoke_run, tmp_path, hopper_file):
    out = tmp_path / "again"
    enoto(
        "run",
        "--method",
        "enoto-cql",
        "--dataset",
        hopper_file,
        "--env",
        "Hopper-v5",
        "--seed",
        0,
        "--out",
        out,
        "--preset",
        "smoke",
        "--no-progress",
    )

    def evals(d):
        return [(r["phase"], r["step"], r["return"]) for r in read_metrics(d / "metrics.jsonl") if r["kind"] == "eval"]

    assert evals(out) == evals(smoke_run)


def test_existing_output_folder_is_refused_then_resumed(smoke_run, hopper_file):
    args = [
        "run",
        "--method",
        "enoto-cql",
        "--dataset",
        hopper_file,
        "--env",
        "Hopper-v5",
        "--out",
        smoke_run,
        "--preset",
        "smoke",
        "--no-progress",
    ]
    before = (smoke_run / "metrics.jsonl").read_text()
    refused = enoto(*args, check=False)
    assert refused.returncode == 2 and "--resume" in refused.stderr
    assert (smoke_run / "metrics.jsonl").read_text() == before
    enoto(*args, "--resume")  # finished run: nothing to redo
    assert (smoke_run / "metrics.jsonl").read_text() == before


def test_pretrain_then_finetune_from_checkpoint(tmp_path, hopper_file):
    pre = tmp_path / "pre"
    enoto(
        "pretrain",
        "--method",
        "cql-sac",
        "--dataset",
        hopper_file,
        "--env",
        "Hopper-v5",
        "--out",
        pre,
        "--preset",
        "smoke",
        "--no-progress",
    )
    ckpt = pre / "checkpoints" / "offline_final.ckpt"
    fine = tmp_path / "fine"
    proc = enoto(
        "finetune",
        "--checkpoint",
        ckpt,
        "--method",
        "cql-sac",
        "--env",
        "Hopper-v5",
        "--out",
        fine,
        "--preset",
        "smoke",
        "--no-progress",
        "--set",
        "online_steps=200",
    )
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["online"]["step"] == 200
    # --no-progress: one line per log interval and evaluation, readable in a log file
    lines = proc.stderr.strip().splitlines()
    assert "\r" not in proc.stderr and any(line.startswith("online eval 200/200 |") for line in lines)
    online = [line for line in lines if line.startswith("online")]
    assert online[0].startswith("online: compiling")  # before the first step, which waits for XLA
    assert all(" left" in line and "step/s" in line for line in online[1:])
    assert any("critic" in line and "score" in line for line in lines)
    assert {r["phase"] for r in read_metrics(fine / "metrics.jsonl")} == {"online"}
    # the loaded agent is scored first, as online step 0: on the same evaluation seeds as the
    # pre-training's last evaluation, so the same deterministic episodes
    first = [r for r in read_metrics(fine / "metrics.jsonl") if r["kind"] == "eval"][0]
    last_offline = [r for r in read_metrics(pre / "metrics.jsonl") if r["kind"] == "eval"][-1]
    assert (first["step"], first["phase"]) == (0, "online") and first["return"] == last_offline["return"]


def test_divergence_stops_with_the_phase_and_step_and_keeps_the_last_checkpoint(tmp_path, hopper_file):
    out = tmp_path / "nan"
    proc = enoto(
        "run",
        "--method",
        "cql-sac",
        "--dataset",
        hopper_file,
        "--env",
        "Hopper-v5",
        "--out",
        out,
        "--preset",
        "smoke",
        "--no-progress",
        "--set",
        "online.critic_lr=1e38",
        check=False,
    )
    assert proc.returncode == 3
    errors = [line for line in proc.stderr.strip().splitlines() if line.startswith("enoto: error")]
    assert len(errors) == 1 and "online phase diverged at step" in errors[0] and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == errors[0]  # after the progress lines, one line says why
    assert (out / "checkpoints" / "offline_final.ckpt").exists()
    assert not (out / "checkpoints" / "online_final.ckpt").exists()
    named = errors[0].split("the last good checkpoints: ")[1].split(" in ")[0].split(", ")
    assert "offline_final.ckpt" in named and all((out / "checkpoints" / n).exists() for n in named)  # advice that holds


def test_data_info_json(hopper_file):
    card = json.loads(enoto("data", "info", hopper_file, "--json").stdout)
    assert card["observation_dim"] == 11 and card["action_dim"] == 3
    assert card["transitions"] > 0 and card["episodes"] > 1
    text = dict(line.strip().split(": ", 1) for line in enoto("data", "info", hopper_file).stdout.splitlines())
    assert text["return_mean"] == f"{card['return_mean']:.6g}"  # six digits as text, all of them in --json


def test_bench_prints_updates_per_sec():
    proc = enoto(
        "bench", "--algo", "cql-n", "--num-critics", 2, "--steps", 2, "--hidden-dims", 16, 16, "--batch-size", 16
    )
    result = json.loads(proc.stdout)
    assert result["updates_per_sec"] > 0 and result["gflop_per_update"] > 0 and result["mbytes_per_update"] > 0


@pytest.mark.parametrize("algo,fused", [("iql", 2), ("lapo-n", 1), ("awac", 1)])
def test_bench_times_k_seeds_of_other_learners(algo, fused):
    proc = enoto(
        "bench",
        "--algo",
        algo,
        "--num-critics",
        2,
        "--steps",
        4,
        "--fused",
        fused,
        "--seeds",
        3,
        "--hidden-dims",
        16,
        16,
        "--batch-size",
        16,
    )
    result = json.loads(proc.stdout)
    assert (result["algo"], result["seeds"], result["steps"], result["fused"]) == (algo, 3, 4, fused)
    assert result["seed_updates_per_sec"] > 0 and result["gflop_per_update"] > 0


def test_bench_times_cal_ql_with_the_observation_normalisation_a_run_has():
    from enoto.bench import bench_config, prepared_on_synthetic_data

    config, data = prepared_on_synthetic_data(bench_config("calql", 2, 16, (16, 16), "float32"), 17, 6, size=500)
    assert config.normalize_observations and len(config.observation_mean) == 17
    np.testing.assert_allclose(config.observation_mean, data["observations"].mean(0), atol=1e-6)


def test_xla_cost_of_an_update_grows_with_the_batch():
    import jax

    from enoto.agents import sacn
    from enoto.bench import bench_config, synthetic_data, update_cost

    flops = []
    for batch_size in (64, 128):
        config = bench_config("cql-n", 3, batch_size, (64, 64), "float32")
        state = sacn.create_agent(jax.random.PRNGKey(0), 17, 6, config)
        flops.append(update_cost(sacn.LEARNER, state, synthetic_data(batch_size, 17, 6), config)["gflop_per_update"])
    assert 1.8 < flops[1] / flops[0] < 2.2  # every matrix multiply is linear in the batch


@pytest.mark.parametrize(
    "case",
    ["missing_dataset", "unreadable_dataset", "unknown_method", "unknown_env", "dims_mismatch", "unknown_setting"],
)
def test_bad_input_exits_2_with_one_line(case, tmp_path, hopper_file):
    args = dict(method="enoto-cql", dataset=str(hopper_file), env="Hopper-v5")
    extra = []
    if case == "missing_dataset":
        args["dataset"] = str(tmp_path / "missing.hdf5")
        expect = "missing.hdf5"
    elif case == "unreadable_dataset":
        bad = tmp_path / "bad.hdf5"
        bad.write_bytes(b"\x00" * 100)
        args["dataset"] = str(bad)
        expect = "bad.hdf5"
    elif case == "unknown_method":
        args["method"] = "cql-magic"
        expect = "unknown method 'cql-magic'"
    elif case == "unknown_env":
        args["env"] = "Hoppr-v5"
        expect = "unknown environment 'Hoppr-v5'"
    elif case == "dims_mismatch":
        args["env"] = "Walker2d-v5"
        expect = "expected 17 for Walker2d-v5"
    else:
        extra = ["--set", "online.num_critic=3"]
        expect = "unknown setting 'online.num_critic'"
    proc = enoto(
        "run",
        "--method",
        args["method"],
        "--dataset",
        args["dataset"],
        "--env",
        args["env"],
        "--out",
        tmp_path / "out",
        "--preset",
        "smoke",
        "--no-progress",
        *extra,
        check=False,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and expect in lines[0], proc.stderr
    assert not (tmp_path / "out").exists()


RESUMED = {"cql-sac": [], "calql-bound": ["--set", "online.cql_lower_bound=returns_to_go"]}
"""SAC-N's uniform buffer (cql-sac) and Cal-QL's with its bound kept online (its returns-to-go
column: a crash once); every other learner resumes in tests/test_baseline_methods.py's two-seed run."""


@pytest.mark.parametrize("case", list(RESUMED))
def test_interrupted_run_resumes_from_its_last_checkpoint(tmp_path, hopper_file, case):
    """A run that stops after its online checkpoint at step 150 (a crash or a kill: everything
    later is gone) resumes from it, with the replay it saved (helpers.assert_resumed): cql-sac's
    from its output folder alone (its stored command fills in the rest, and a flag given must
    agree with it), calql-bound's with its whole command."""
    method = "calql" if case == "calql-bound" else case
    out = tmp_path / "interrupted"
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
        *RESUMED[case],
    ]
    enoto(*args)
    saved = crash_after_online_step(out)
    assert ("returns_to_go" in saved["buffer"]) == (case == "calql-bound")
    if case == "cql-sac":
        resumed = enoto("run", "--out", out, "--resume", "--no-progress")
        assert "resuming 1 run(s) in" in resumed.stderr and "from online step 150" in resumed.stderr
    else:
        enoto(*args, "--resume")
    assert_resumed(out, saved, whole_episodes=case == "calql-bound")
    if case != "cql-sac":
        return
    other = enoto("run", "--out", out, "--resume", "--seed", 1, check=False)
    assert other.returncode == 2 and "used other settings (seed=0 (now 1))" in other.stderr


def test_online_switches_reach_the_config(tmp_path):
    out = tmp_path / "switches"
    enoto(
        "run",
        "--method",
        "scratch",
        "--env",
        "Hopper-v5",
        "--out",
        out,
        "--preset",
        "smoke",
        "--no-progress",
        "--exploration",
        "oac",
        "--sunrise-weighting",
        "batch",
        "--target-rule",
        "rem",
        "--set",
        "online.bootstrap_masks=true",
        "online_steps=150",
    )
    online = json.loads((out / "config.json").read_text())["run"]["online"]
    assert (online["exploration"], online["sunrise_weighting"], online["target_rule"], online["bootstrap_masks"]) == (
        "oac",
        "batch",
        "rem",
        True,
    )
    assert any(r["phase"] == "online" and r["kind"] == "eval" for r in read_metrics(out / "metrics.jsonl"))


def test_several_seeds_in_one_process_match_separate_runs(smoke_run, tmp_path, hopper_file):
    out = tmp_path / "seeds"
    proc = enoto(
        "run",
        "--method",
        "enoto-cql",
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
    )
    assert len(proc.stdout.strip().splitlines()) == 2
    for k in (0, 1):
        assert json.loads((out / f"seed{k}" / "config.json").read_text())["run"]["seed"] == k
        assert (out / f"seed{k}" / "checkpoints" / "online_final.ckpt").exists()

    def evals(d):
        return [(r["phase"], r["step"], r["return"]) for r in read_metrics(d / "metrics.jsonl") if r["kind"] == "eval"]

    together, alone = evals(out / "seed0"), evals(smoke_run)
    assert [e[:2] for e in together] == [e[:2] for e in alone]
    np.testing.assert_allclose([e[2] for e in together], [e[2] for e in alone], rtol=1e-4)
    assert evals(out / "seed1") != together  # the seeds differ


def test_demo_fine_tunes_the_shipped_agent_and_prints_its_three_scores(tmp_path):
    from enoto.cli.main import demo_agent
    from enoto.run import checkpoints

    proc = enoto("demo", "--out", tmp_path / "demo", "--online-steps", 200, "--no-progress")
    assert "of the shipped agent at the switch" in proc.stdout and "lowest online" in proc.stdout
    assert "final online" in proc.stdout and "enoto: note" not in proc.stderr  # it needs no dataset: nothing to say
    config = json.loads((tmp_path / "demo" / "config.json").read_text())["run"]
    assert config["method"] == "enoto-cql" and config["random_steps"] == 0 and config["offline_steps"] == 0
    records = read_metrics(tmp_path / "demo" / "metrics.jsonl")
    assert {r["phase"] for r in records} == {"online"} and (tmp_path / "demo" / "curve.png").exists()
    # the shipped agent as its pre-training left it: N = 10 critics of the `cpu` sizes
    _, agent_config, meta = checkpoints.load(demo_agent())
    assert (meta["learner"], agent_config.num_critics, tuple(agent_config.hidden_dims)) == ("sacn", 10, (128, 128))
    card = (demo_agent().parents[1] / "CARD.md").read_text()
    assert "sha256" in card and "enoto pretrain" in card
    other = tmp_path / "other"  # a folder another command wrote: never deleted
    other.mkdir()
    (other / "config.json").write_text(json.dumps({"command": ["enoto", "run"], "run": config}))
    refused = enoto("demo", "--out", other, "--no-progress", check=False)
    assert refused.returncode == 2 and "did not write" in refused.stderr and (other / "config.json").exists()
    assert len(refused.stderr.strip().splitlines()) == 1


def test_demo_pretrain_runs_the_whole_pipeline_on_the_shipped_data(tmp_path):
    proc = enoto(
        "demo", "--pretrain", "--out", tmp_path / "demo", "--offline-steps", 20, "--online-steps", 200, "--no-progress"
    )
    assert "end of pre-training" in proc.stdout and "lowest online" in proc.stdout and "final online" in proc.stdout
    config = json.loads((tmp_path / "demo" / "config.json").read_text())["run"]
    assert config["dataset"] == "hopper-medium-v5-demo" and config["random_steps"] == 0
    bad = enoto("demo", "--out", tmp_path / "d2", "--offline-steps", 20, check=False)
    assert bad.returncode == 2 and bad.stderr.strip().splitlines()[-1].startswith("enoto: error: --offline-steps")


def test_repeated_set_flags_all_apply(tmp_path):
    """`--set a=1 --set b=2 c=3` applies all three (a later --set once replaced the earlier ones)."""
    out = tmp_path / "sets"
    enoto(
        "run",
        "--method",
        "sac",
        "--env",
        "Hopper-v5",
        "--out",
        out,
        "--preset",
        "smoke",
        "--no-progress",
        "--set",
        "online_steps=120",
        "--set",
        "learning_starts=100",
        "online.actor_lr=0.0002",
    )
    run = json.loads((out / "config.json").read_text())["run"]
    assert (run["online_steps"], run["learning_starts"], run["online"]["actor_lr"]) == (120, 100, 0.0002)


def test_the_cli_keeps_compiled_programs_in_the_users_cache_unless_told_otherwise(monkeypatch, tmp_path):
    from enoto.cli import main as cli

    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
    monkeypatch.delenv("JAX_COMPILATION_CACHE_MAX_SIZE", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    cli.use_compilation_cache()
    assert os.environ["JAX_COMPILATION_CACHE_DIR"] == str(tmp_path / ".cache" / "enoto" / "xla")
    assert "JAX_COMPILATION_CACHE_MAX_SIZE" not in os.environ  # no LRU: its access-time files race between workers
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", "")  # empty: the user turned it off
    cli.use_compilation_cache()
    assert os.environ["JAX_COMPILATION_CACHE_DIR"] == ""


def test_a_run_without_env_or_dataset_is_refused_in_one_line(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "enoto.cli", "run", "--method", "sac", "--out", str(tmp_path / "x")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert (
        proc.returncode == 2 and "--env is needed: no --dataset given" in proc.stderr and "Traceback" not in proc.stderr
    )


@pytest.mark.parametrize(
    "args,says",
    [
        (["run", "--method", "sac", "--env", "Hopper-v5", "--out", "x", "--target-rule", "minn"], "'minn'"),
        (["run", "--method", "sac", "--env", "Hopper-v5", "--out", "x", "--bogus", "1"], "--bogus"),
        (["run", "--method", "sac"], "--out"),
        (["data", "make"], "enoto data"),
    ],
)
def test_a_command_line_tyro_refuses_is_one_line_with_exit_2(args, says, tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "enoto.cli", *args], capture_output=True, text=True, cwd=tmp_path, timeout=120
    )
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert says in proc.stderr and "'None'" not in proc.stderr and "╭" not in proc.stderr
    assert not (tmp_path / "x").exists()


def test_a_closed_pipe_ends_without_a_traceback(hopper_file):
    code = (
        "import os; r, w = os.pipe(); os.close(r); os.dup2(w, 1)\n"
        f"from enoto.cli.main import main; main(['data', 'info', {str(hopper_file)!r}])"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr


def test_sigterm_saves_where_the_run_stops_and_it_resumes_from_there(tmp_path, hopper_file):
    """SIGTERM (a cluster's preemption) in the online phase: the step in flight ends, the
    checkpoint and replay are saved at it (not at the last evaluation), exit 130 with one line
    each, no traceback; ``--resume`` goes on from that step with the replay it saved."""
    import signal
    import time

    from enoto.run.folder import RunFolder
    from enoto.run.replay_files import load_replay

    out = tmp_path / "preempted"
    args = [
        sys.executable,
        "-m",
        "enoto.cli",
        "run",
        "--method",
        "cql-sac",
        "--dataset",
        str(hopper_file),
        "--env",
        "Hopper-v5",
        "--out",
        str(out),
        "--preset",
        "smoke",
        "--no-progress",
    ]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline, online = time.time() + 300, []
    while not online and time.time() < deadline and proc.poll() is None:
        time.sleep(0.1)
        if (out / "metrics.jsonl").exists():
            online = [r for r in read_metrics(out / "metrics.jsonl") if r["phase"] == "online" and r["kind"] == "train"]
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    if proc.returncode == 0:
        pytest.skip("the run finished before the signal arrived")
    assert proc.returncode == 130 and "Traceback" not in err, err
    step = RunFolder(out).resume_points()["online_latest"]
    assert f"SIGTERM at online step {step}: online_latest saved" in err and "interrupted" in err, err
    assert online[0]["step"] <= step < 300
    saved = load_replay(RunFolder(out), "latest")
    enoto(*args[3:], "--resume")
    assert_resumed(out, saved, step=step)


def test_resume_with_more_steps_extends_a_finished_run(tmp_path, hopper_file, capsys):
    """Only step counts may grow: online steps at any time, offline steps before the switch; the
    extended run continues from its final checkpoint (and, online, the replay saved beside it).
    In this process, so that its six commands compile once."""

    def enoto(*args, check=True):
        code, out, err = cli_main(capsys, *args)
        assert code == 0 or not check, err
        return subprocess.CompletedProcess(args, code, out, err)

    pre = tmp_path / "pre"
    common = [
        "--method",
        "cql-sac",
        "--dataset",
        hopper_file,
        "--env",
        "Hopper-v5",
        "--preset",
        "smoke",
        "--no-progress",
    ]
    enoto("pretrain", *common, "--out", pre, "--offline-steps", 20)
    enoto("pretrain", *common, "--out", pre, "--offline-steps", 40, "--resume")
    offline = [r for r in read_metrics(pre / "metrics.jsonl") if r["kind"] == "eval"]
    assert [r["step"] for r in offline] == [20, 40] and [r["total_step"] for r in offline] == [-20, 0]
    assert json.loads((pre / "config.json").read_text())["run"]["offline_steps"] == 40
    run = tmp_path / "run"
    enoto("run", *common, "--out", run, "--offline-steps", 20, "--online-steps", 150)
    refused = enoto("run", *common, "--out", run, "--offline-steps", 40, "--online-steps", 150, "--resume", check=False)
    assert refused.returncode == 2 and "offline_steps" in refused.stderr  # the switch has happened
    enoto("run", *common, "--out", run, "--offline-steps", 20, "--online-steps", 250, "--resume")
    records = read_metrics(run / "metrics.jsonl")
    keys = [(r["kind"], r["phase"], r["step"]) for r in records]
    assert len(keys) == len(set(keys))
    assert [r["step"] for r in records if r["kind"] == "eval" and r["phase"] == "online"] == [150, 250]
    buffer = np.load(run / "checkpoints" / "online_final_buffer.npz")
    assert int(buffer["size"]) == 250  # the first 150 steps' transitions were kept, not collected again
    again = enoto("run", *common, "--out", run, "--offline-steps", 20, "--online-steps", 250, "--resume")
    assert read_metrics(run / "metrics.jsonl") == records and again.returncode == 0


def test_a_resumed_pre_training_computes_what_the_uninterrupted_one_does(tmp_path, hopper_file, capsys):
    """The long runs (benchmarks/long/README.md) resume after their process ends and branch one-switch runs
    from their checkpoints, so a pre-training stopped at step 20 and resumed, from its final
    checkpoint (a run extended with --offline-steps) or from its latest one (a crash), must end
    with the uninterrupted run's parameters and write its evaluation returns and training
    metrics. CQL-N, the long runs' learner; in this process, so that it compiles once."""
    from enoto.run import checkpoints

    common = [
        "--method",
        "cqln-sacn",
        "--dataset",
        hopper_file,
        "--env",
        "Hopper-v5",
        "--preset",
        "smoke",
        "--no-progress",
        "--set",
        "offline_eval_interval=20",
        "eval_episodes=1",
    ]

    def pretrain(out, steps, *extra):
        code, _, err = cli_main(capsys, "pretrain", *common, "--out", out, "--offline-steps", steps, *extra)
        assert code == 0, err

    def final(out):
        return checkpoints.load(out / "checkpoints" / "offline_final.ckpt")[0]

    def records(out):
        return [
            {k: v for k, v in r.items() if k not in ("time", "updates_per_sec")}
            for r in read_metrics(out / "metrics.jsonl")
        ]

    whole, extended, crashed = tmp_path / "whole", tmp_path / "extended", tmp_path / "crashed"
    pretrain(whole, 40)
    for out in (extended, crashed):
        pretrain(out, 20)
    (crashed / "checkpoints" / "offline_final.ckpt").rename(crashed / "checkpoints" / "offline_latest.ckpt")
    config = json.loads((crashed / "config.json").read_text())
    config["run"]["offline_steps"] = 40  # as if the 40-step command had stopped after step 20
    (crashed / "config.json").write_text(json.dumps(config))
    pretrain(extended, 40, "--resume")
    pretrain(crashed, 40, "--resume")
    reference = final(whole)
    for out in (extended, crashed):
        assert checkpoints.params_equal(final(out), reference), out.name
        assert records(out) == records(whole), out.name
    # a run whose config.json changes a rate before it resumes (as benchmarks/long/branch_run.py
    # branches one): the rest is trained at the new rate, not at the checkpoint's stored one
    changed = tmp_path / "changed"
    pretrain(changed, 20)
    config = json.loads((changed / "config.json").read_text())
    config["run"]["offline"]["actor_lr"] = 0.05
    (changed / "config.json").write_text(json.dumps(config))
    pretrain(changed, 40, "--set", "offline.actor_lr=0.05", "--resume")
    assert final(changed).step == reference.step
    assert not checkpoints.params_equal(final(changed), reference)


def test_a_half_written_or_stale_replay_is_refused_on_resume(smoke_run, tmp_path):
    """The replay beside online_latest.ckpt carries the step it was saved at: a replay from another
    step (a stop between the two writes, a file copied from elsewhere) and a checkpoint without its
    replay are each refused in one line, where the run went on with them (steps written twice,
    transitions lost)."""
    import shutil

    import numpy as np

    from enoto.run.folder import RunFolder
    from enoto.run.replay_files import SAVED_AT

    args = [
        "run",
        "--method",
        "enoto-cql",
        "--dataset",
        json.loads((smoke_run / "config.json").read_text())["run"]["dataset"],
        "--env",
        "Hopper-v5",
        "--preset",
        "smoke",
        "--no-progress",
        "--resume",
    ]
    stale = tmp_path / "stale"
    shutil.copytree(smoke_run, stale)
    crash_after_online_step(stale)
    buffer = RunFolder(stale).buffer
    with np.load(buffer) as f:
        arrays = dict(f)
    assert int(arrays[SAVED_AT]) == 150
    np.savez(buffer, **{**arrays, SAVED_AT: np.asarray(100)})
    refused = enoto(*args, "--out", stale, check=False)
    errors = [line for line in refused.stderr.splitlines() if line.startswith("enoto: error")]
    assert refused.returncode == 2 and len(errors) == 1 and "saved at online step 100" in errors[0]
    assert "Traceback" not in refused.stderr
    half = tmp_path / "half"
    shutil.copytree(smoke_run, half)
    crash_after_online_step(half)
    RunFolder(half).buffer.unlink()
    refused = enoto(*args, "--out", half, check=False)
    assert refused.returncode == 2 and "without its replay" in refused.stderr
    assert not any(r["step"] > 150 for r in read_metrics(half / "metrics.jsonl") if r["phase"] == "online")


def test_a_seeds_run_resumes_from_its_folder_and_one_seed_folder_is_pointed_there(tmp_path):
    from enoto.cli.main import with_stored_command
    from enoto.errors import EnotoError

    out = tmp_path / "many"
    command = ["/x/enoto", "run", "--method", "iql", "--seeds", "2", "--out", str(out), "--no-progress"]
    for k in (0, 1):
        (out / f"seed{k}").mkdir(parents=True)
        (out / f"seed{k}" / "config.json").write_text(json.dumps({"command": command}))
    filled = with_stored_command(["run", "--out", str(out), "--resume"])
    assert filled == ["run", "--method", "iql", "--seeds", "2", "--no-progress", "--out", str(out), "--resume"]
    with pytest.raises(EnotoError, match=f"resume the run: enoto run --out {out} --resume"):
        with_stored_command(["run", "--out", str(out / "seed0"), "--resume"])  # not nested seed runs in seed0/


def test_with_stored_command_keeps_the_given_flags_and_fills_the_rest(tmp_path):
    from enoto.cli.main import with_stored_command

    (tmp_path / "config.json").write_text(
        json.dumps(
            {
                "command": [
                    "/x/enoto",
                    "run",
                    "--method",
                    "iql",
                    "--set",
                    "a=1",
                    "b=2",
                    "--out",
                    str(tmp_path),
                    "--no-progress",
                ]
            }
        )
    )
    assert with_stored_command(["run", "--out", str(tmp_path), "--resume"]) == [
        "run",
        "--method",
        "iql",
        "--set",
        "a=1",
        "b=2",
        "--no-progress",
        "--out",
        str(tmp_path),
        "--resume",
    ]
    assert with_stored_command(["run", "--out", str(tmp_path), "--resume", "--method", "awac"])[1:3] == ["--set", "a=1"]
    assert with_stored_command(["pretrain", "--out", str(tmp_path), "--resume"])[1:] == [
        "--out",
        str(tmp_path),
        "--resume",
    ]  # another command
    assert with_stored_command(["run", "--out", str(tmp_path)]) == ["run", "--out", str(tmp_path)]  # no --resume


def test_data_info_prints_every_float_to_six_digits():
    from enoto.cli.data import shown

    assert shown(np.float32(0.1)) == "0.1" and shown(1 / 3) == "0.333333" and shown(7) == 7
    assert shown([np.float32(2 / 3), 1.0]) == "[0.666667, 1]" and shown({"a": 1 / 7}) == "{a: 0.142857}"


def test_negative_steps_name_their_flag(capsys):
    code, _, err = cli_main(
        capsys, "run", "--method", "sac", "--env", "Hopper-v5", "--out", "never", "--online-steps", -5
    )
    assert code == 2 and err.strip() == "enoto: error: --online-steps -5: expected 0 or more"


def test_a_misspelled_setting_on_the_command_line_names_the_closest_one(capsys, tmp_path):
    out = tmp_path / "never"
    code, _, err = cli_main(
        capsys, "run", "--method", "sac", "--env", "Hopper-v5", "--out", out, "--set", "num_critic=5"
    )
    assert code == 2 and err.strip() == "enoto: error: unknown setting 'num_critic'; did you mean 'num_critics'?"
    assert not out.exists()


def test_a_bfloat16_pretraining_fine_tunes_in_float32(tmp_path, hopper_file, capsys):
    pre, out = tmp_path / "pre", tmp_path / "ft"
    code, _, err = cli_main(
        capsys,
        "pretrain",
        "--method",
        "cqln-sacn",
        "--dataset",
        hopper_file,
        "--env",
        "Hopper-v5",
        "--preset",
        "smoke",
        "--out",
        pre,
        "--no-progress",
        "--set",
        "compute_dtype=bfloat16",
    )
    assert code == 0, err
    code, _, err = cli_main(
        capsys,
        "finetune",
        "--checkpoint",
        pre / "checkpoints" / "offline_final.ckpt",
        "--out",
        out,
        "--online-steps",
        110,
        "--no-progress",
        "--set",
        "compute_dtype=float32",
    )
    assert code == 0, err  # the parameters are float32 at either dtype
    assert json.loads((out / "config.json").read_text())["run"]["online"]["compute_dtype"] == "float32"

"""enoto sweep and enoto plot on a two-variant, two-seed smoke grid."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import mappings

from enoto.run.logger import read_metrics

# one pytest-xdist worker runs this file's tests, so its module fixture is built once (`make test`: --dist loadgroup)
pytestmark = pytest.mark.xdist_group("sweep")


def enoto(*args, check=True):
    proc = subprocess.run(
        [sys.executable, "-m", "enoto.cli", *map(str, args)], capture_output=True, text=True, timeout=900
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}")
    return proc


def _spec(path, dataset, extra_variant=""):
    path.write_text(f"""
preset: smoke
seeds: 2
online_steps: 200
datasets:
  - {{dataset: {dataset}, env: Hopper-v5}}
variants:
  - {{label: ENOTO, method: enoto-cql}}
  - {{label: REM, method: cqln-sacn, set: {{online.target_rule: rem}}}}
{extra_variant}
figures:
  rules: [REM]
""")
    return path


@pytest.fixture(scope="module")
def grid(tmp_path_factory, hopper_file):
    root = tmp_path_factory.mktemp("sweep")
    spec = _spec(root / "grid.yaml", hopper_file)
    out = root / "out"
    # two workers: the process pool, fine-tunings submitted as their pre-trainings finish
    first = json.loads(
        enoto("sweep", spec, "--out", out, "--workers", 2, "--no-progress").stdout.strip().splitlines()[-1]
    )
    return spec, out, first


def test_grid_runs_every_run_and_shares_pretraining(grid):
    spec, out, first = grid
    assert first["runs"] == 4 and first["status"] == {"ran": 4}
    assert len(list((out / "pretrained").iterdir())) == 2  # both variants share CQL-N per seed
    summary = json.loads((out / "summary.json").read_text())
    for row in summary["runs"]:
        assert {"method", "label", "dataset", "seed", "status", "pretrained", "final_normalized_score"} <= set(row)
        assert row["final_normalized_score"] is not None
        config = json.loads((Path(row["out"]) / "config.json").read_text())["run"]
        assert config["online"]["target_rule"] == ("rem" if row["label"] == "REM" else "weighted_min_pair")


def test_rerun_does_nothing_and_an_interrupted_run_resumes(grid):
    spec, out, _ = grid
    proc = enoto("sweep", spec, "--out", out, "--no-progress")
    again = json.loads(proc.stdout.strip().splitlines()[-1])
    assert again["status"] == {"skipped": 4}
    said = [line for line in proc.stderr.splitlines() if line.startswith("sweep: ")]  # one line per run, with its score
    rows = json.loads((out / "summary.json").read_text())["runs"]
    assert len(said) == len(rows) + len(list((out / "pretrained").iterdir()))
    for row in rows:
        where = str(Path(row["out"]).resolve().relative_to(out.resolve()))
        assert any(where in line and f"last online score {row['final_normalized_score']:.1f}" in line for line in said)
    run_dir = out / "runs" / "REM" / next((out / "runs" / "REM").iterdir()).name / "seed1"
    (run_dir / "checkpoints" / "online_final.ckpt").unlink()  # interrupted after its step-150 checkpoint
    kept = [r for r in read_metrics(run_dir / "metrics.jsonl") if r["step"] <= 150]
    (run_dir / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in kept))
    resumed = json.loads(enoto("sweep", spec, "--out", out, "--no-progress").stdout.strip().splitlines()[-1])
    assert resumed["status"] == {"skipped": 3, "resumed": 1}
    steps = [r["step"] for r in read_metrics(run_dir / "metrics.jsonl") if r["kind"] == "eval"]
    assert steps == sorted(set(steps)) and steps[-1] == 200


def test_a_finished_grid_reruns_in_this_process_without_a_pool(grid, monkeypatch):
    from enoto import sweep as sweeps

    spec, out, _ = grid

    def no_pool(workers):
        raise AssertionError(f"a pool of {workers} workers started for a finished grid")

    monkeypatch.setattr(sweeps, "local_pool", no_pool)
    summary = sweeps.run_sweep(sweeps.load_spec(spec), out, progress=False)
    assert [r["status"] for r in summary["runs"]] == ["skipped"] * 4


def test_a_label_never_mixes_configurations(grid, tmp_path):
    spec, out, _ = grid
    changed = tmp_path / "changed.yaml"
    changed.write_text(spec.read_text().replace("online.target_rule: rem", "online.target_rule: mean"))
    proc = enoto("sweep", changed, "--out", out, "--no-progress", check=False)
    assert proc.returncode == 2 and "another configuration" in proc.stderr


def test_plot_draws_the_figures_and_the_table(grid, tmp_path):
    _, out, _ = grid
    files = json.loads(enoto("plot", out, "--out", tmp_path / "plots").stdout)["files"]
    names = {Path(f).name for f in files}
    stem = Path(str(next((out / "runs" / "ENOTO").iterdir()))).name
    assert {
        f"curves-{stem}.png",
        "curves-aggregate.png",
        f"q-{stem}.png",
        f"action-distance-{stem}.png",
        "scores.md",
        "scores.csv",
        f"curves-rules-{stem}.png",
        "curves-rules-aggregate.png",
    } <= names
    table = (tmp_path / "plots" / "scores.md").read_text()
    assert "| ENOTO |" in table and "| REM |" in table and " ± " in table


def test_plot_draws_a_grid_run_in_part(grid, tmp_path):
    """Rows a selection left out and never ran (no folder: another dataset, another seed) are not
    drawn; the runs that exist are, as without those rows."""
    from enoto.views.plotting import plot_sweep

    _, out, _ = grid
    summary = json.loads((out / "summary.json").read_text())
    missing = {**summary["runs"][0], "dataset": "walker2d-medium-v5-cpu", "status": "excluded"}
    missing["out"] = str(tmp_path / "never-ran" / "seed0")
    part = tmp_path / "part"
    part.mkdir()
    (part / "summary.json").write_text(json.dumps({**summary, "runs": [*summary["runs"], missing]}))
    drawn = plot_sweep(part, tmp_path / "plots-part")
    whole = plot_sweep(out, tmp_path / "plots-whole")
    assert sorted(Path(f).name for f in drawn["files"]) == sorted(Path(f).name for f in whole["files"])
    assert drawn["rows"] == whole["rows"]


def test_plot_draws_several_sweeps_as_one(grid, tmp_path):
    _, out, _ = grid
    summary = json.loads((out / "summary.json").read_text())
    second = tmp_path / "second"  # a sweep of another label, run apart (its rows point at the same runs)
    second.mkdir()
    rows = [{**r, "label": "REM-again"} for r in summary["runs"] if r["label"] == "REM"]
    (second / "summary.json").write_text(
        json.dumps({**summary, "runs": rows, "spec": {"figures": {"rules": ["REM-again"]}}})
    )
    enoto("plot", out, second, "--out", tmp_path / "plots")
    table = (tmp_path / "plots" / "scores.md").read_text()
    assert "| ENOTO |" in table and "| REM-again |" in table
    from enoto.views.plotting import plot_sweep

    assert plot_sweep([out, second], tmp_path / "again")["figures"]["rules"] == ["REM", "REM-again"]  # groups joined


def test_plot_draws_run_folders_seeds_folders_and_pretrainings(grid, tmp_path):
    """Any folder enoto writes: a run, a folder of seed runs (mean ± std over them, labelled with
    the method, and the folder's name where folders share one), a pre-training alone (offline
    steps from 0, its last offline score)."""
    _, out, _ = grid
    seeds_dir = next((out / "runs" / "ENOTO").iterdir())
    pretrained = next(d for d in (out / "pretrained").rglob("config.json")).parent
    enoto("plot", seeds_dir, seeds_dir / "seed0", "--out", tmp_path / "runs")
    table = (tmp_path / "runs" / "scores.md").read_text().split("\n\n")[0].splitlines()  # the scores' table
    rows = {line.split(" | ")[0].strip("| "): line for line in table[2:]}
    both, one = f"enoto-cql ({seeds_dir.name})", "enoto-cql (seed0)"  # one method: the folders tell them apart
    assert set(rows) == {both, one} and rows[both].split(" | ")[2] == "2"
    assert " ± " in rows[both] and " ± " not in rows[one]  # one seed has no spread
    assert len(list((tmp_path / "runs").glob("curves-*.png"))) == 2  # the dataset's and the aggregate
    enoto("plot", pretrained, "--out", tmp_path / "pre")
    row = (tmp_path / "pre" / "scores.md").read_text().splitlines()[2].split(" | ")
    last = [r for r in read_metrics(pretrained / "metrics.jsonl") if r["kind"] == "eval"][-1]["normalized_score"]
    assert row[3].startswith(f"{last:.1f}") and row[4] == "—"
    assert not list((tmp_path / "pre").glob("q-*.png"))  # no online phase: no fine-tuning figures
    # folders that differ in their seed and dataset only (one pre-training per seed, made apart) are one label
    from enoto.views.plotting import plot_sweep

    pres = sorted(c.parent for c in (out / "pretrained").rglob("config.json"))
    rows = plot_sweep(pres, tmp_path / "pres")["rows"]
    assert len(pres) == 2 and [(r["label"], r["seeds"]) for r in rows] == [("enoto-cql", 2)], rows
    empty = tmp_path / "empty"
    empty.mkdir()
    refused = enoto("plot", empty, check=False)
    assert (
        refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1 and "holds no run" in refused.stderr
    )


def test_ray_path_on_a_local_instance(tmp_path, hopper_file):
    pytest.importorskip("ray", reason="the ray extra is not installed")
    spec = tmp_path / "one.yaml"
    spec.write_text(f"""
preset: smoke
seeds: 1
online_steps: 120
datasets:
  - {{dataset: {hopper_file}, env: Hopper-v5}}
variants:
  - {{label: SAC, method: sac}}
""")
    ran = enoto("sweep", spec, "--out", tmp_path / "out", "--ray", "local", "--no-progress")
    result = json.loads(ran.stdout.strip().splitlines()[-1])
    assert result["status"] == {"ran": 1}


def test_a_local_ray_instance_runs_its_workers_at_the_commands_priority(monkeypatch):
    # Ray starts workers at nice 15: beside any other busy process a local grid then crawled (the
    # one-run smoke sweep above took 7 min beside two runs, 28 s at nice 0); a cluster keeps its own
    from enoto import sweep as sweeps

    started = []
    fake = type("Ray", (), {"is_initialized": staticmethod(lambda: False), "init": lambda **k: started.append(k)})
    monkeypatch.setattr(sweeps, "_require_ray", lambda: fake)
    monkeypatch.setattr(sweeps, "_check_reachable", lambda address: None)
    for address, niceness in ((None, "0"), ("local", "0"), ("10.0.0.1:6379", None)):
        monkeypatch.delenv("RAY_worker_niceness", raising=False)
        sweeps._ray_started(address)
        assert os.environ.get("RAY_worker_niceness") == niceness and started[-1]["address"] == address


def test_the_seeds_of_one_variant_and_dataset_are_one_task(tmp_path, hopper_file):
    from enoto.sweep import load_spec, plan

    pretrains, finetunes, rows = plan(load_spec(_spec(tmp_path / "g.yaml", hopper_file)), tmp_path / "out")
    assert [len(t.outs) for t in pretrains] == [2]  # CQL-N, shared by both variants
    assert [len(t.outs) for t in finetunes] == [2, 2] and len(rows) == 4
    for task in finetunes:
        assert [r["seed"] for r in task.runs] == [0, 1]
        assert task.checkpoints == [str(Path(o) / "checkpoints" / "offline_final.ckpt") for o in pretrains[0].outs]


def test_a_top_level_set_applies_to_every_variant_and_a_variant_set_wins(tmp_path, hopper_file):
    from enoto.sweep import load_spec

    path = _spec(tmp_path / "g.yaml", hopper_file)
    path.write_text(
        path.read_text().replace("variants:", "set: {online_eval_interval: 50, online.target_rule: mean}\nvariants:")
    )
    enoto_v, rem_v = load_spec(path).variants
    assert dict(enoto_v.overrides) == {"online_eval_interval": 50, "online.target_rule": "mean"}
    assert dict(rem_v.overrides) == {"online_eval_interval": 50, "online.target_rule": "rem"}


def test_the_longest_task_is_scheduled_first(tmp_path, hopper_file):
    from enoto.sweep import _work, load_spec, plan

    path = _spec(
        tmp_path / "g.yaml", hopper_file, "  - {label: SAC, method: sac}\n  - {label: CQL-CQL, method: cql-cql}"
    )
    pretrains, finetunes, _ = plan(load_spec(path), tmp_path / "out")
    by_label = {Path(t.outs[0]).parts[-3]: _work(t) for t in finetunes}  # runs/<label>/<dataset>/seed<k>
    assert by_label["CQL-CQL"] > by_label["REM"] > by_label["SAC"]  # CQL penalty; 10 critics against 2
    assert max(pretrains, key=_work).runs[0]["offline"]["num_critics"] == 10


def test_a_selection_plans_the_runs_it_picks_and_the_pretrainings_they_read(tmp_path, hopper_file):
    from enoto.sweep import Selection, load_spec, plan

    spec = load_spec(_spec(tmp_path / "g.yaml", hopper_file, "  - {label: SAC, method: sac}"))
    pretrains, finetunes, rows = plan(spec, tmp_path / "out")

    def labels(tasks):
        return sorted({Path(o).parts[-3] for t in tasks for o in t.outs})  # runs/<label>/<dataset>/seed<k>

    def pick(**kw):
        return plan(spec, tmp_path / "out", Selection(**kw))

    pre, fine, picked_rows = pick(labels=("SAC",))
    assert pre == [] and labels(fine) == ["SAC"] and picked_rows == rows  # SAC reads no pre-training

    def outs(tasks):
        return sorted(o for t in tasks for o in t.outs)

    pre, fine, _ = pick(labels=("REM",))
    assert outs(pre) == outs(pretrains) and labels(fine) == ["REM"]  # the CQL-N pre-training REM and ENOTO share
    assert labels(pick(labels=("REM", "SAC"))[1]) == ["REM", "SAC"]
    pre, fine, _ = pick(seeds=(1,))
    assert labels(fine) == ["ENOTO", "REM", "SAC"] and all(o.endswith("/seed1") for o in outs(fine))
    assert outs(pre) == [o for o in outs(pretrains) if "-seed1-" in o] and len(outs(pre)) == 1
    assert pick(datasets=(Path(hopper_file).stem,))[:2] == (pretrains, finetunes)
    assert pick(datasets=(str(hopper_file),))[:2] == (pretrains, finetunes)


def test_only_keeps_every_run_in_the_summary_and_refuses_unknown_labels(grid, tmp_path):
    spec, out, _ = grid
    again = json.loads(
        enoto("sweep", spec, "--out", out, "--only", "REM", "--no-progress").stdout.strip().splitlines()[-1]
    )
    assert again["runs"] == 4 and again["status"] == {"skipped": 2, "excluded": 2}
    rows = json.loads((out / "summary.json").read_text())["runs"]
    assert {r["label"] for r in rows if r["status"] == "excluded"} == {"ENOTO"}
    assert all(r["final_normalized_score"] is not None for r in rows)  # excluded rows still read their folders
    for bad in ("MinQ", ","):
        proc = enoto("sweep", spec, "--out", tmp_path / "new", "--only", bad, "--no-progress", check=False)
        assert proc.returncode == 2 and "--only" in proc.stderr and "Traceback" not in proc.stderr
        assert not (tmp_path / "new").exists()


def test_a_figure_of_unknown_labels_is_refused(tmp_path, hopper_file):
    path = _spec(tmp_path / "g.yaml", hopper_file)
    path.write_text(path.read_text().replace("rules: [REM]", "rules: [REM, MinQ]"))
    proc = enoto("sweep", path, "--out", tmp_path / "out", "--no-progress", check=False)
    assert proc.returncode == 2 and "MinQ" in proc.stderr and "Traceback" not in proc.stderr


def test_runs_that_do_not_read_the_dataset_run_once_per_environment(tmp_path, hopper_file):
    import shutil

    from enoto.sweep import load_spec, plan

    other = tmp_path / "hopper-other.hdf5"
    shutil.copy(hopper_file, other)
    path = _spec(
        tmp_path / "g.yaml",
        hopper_file,
        "  - {label: SAC, method: sac}\n  - {label: SAC-mixed, method: sac, set: {offline_ratio: 0.5}}",
    )
    path.write_text(path.read_text().replace("datasets:\n", f"datasets:\n  - {{dataset: {other}, env: Hopper-v5}}\n"))
    _, finetunes, rows = plan(load_spec(path), tmp_path / "out")
    outs = {label: {r["out"] for r in rows if r["label"] == label} for label in ("ENOTO", "SAC", "SAC-mixed")}
    assert len(outs["ENOTO"]) == 4 and len(outs["SAC-mixed"]) == 4  # 2 datasets × 2 seeds
    assert len(outs["SAC"]) == 2 and len([r for r in rows if r["label"] == "SAC"]) == 4  # listed under both datasets
    sac_tasks = [t for t in finetunes if Path(t.outs[0]).parts[-3] == "SAC"]
    assert len(sac_tasks) == 1 and len(sac_tasks[0].outs) == 2
    assert sac_tasks[0].runs[0]["dataset"] == str(other)  # the environment's first dataset: reference, diagnostics
    assert {r["run_dataset"] for r in rows if r["label"] == "SAC"} == {str(other)}


def test_short_form_takes_env_for_a_file_whose_name_says_nothing(tmp_path, hopper_file):
    import shutil

    import h5py

    from enoto.sweep import infer_env, plan, spec_from_flags

    named = tmp_path / "named-in-metadata.hdf5"
    shutil.copy(hopper_file, named)
    assert infer_env(str(named)) == "Hopper-v5"  # the file's metadata says, as enoto's files do
    data = tmp_path / "mydata.hdf5"
    shutil.copy(hopper_file, data)
    with h5py.File(data, "a") as f:
        del f["metadata/env_id"]
    proc = enoto(
        "sweep", "--methods", "sac", "--datasets", data, "--out", tmp_path / "bad", "--no-progress", check=False
    )
    assert proc.returncode == 2 and "--env" in proc.stderr and "Traceback" not in proc.stderr
    spec = spec_from_flags("enoto-cql", str(data), 1, "smoke", env="Hopper-v5")
    assert spec.datasets == ((str(data), "Hopper-v5"),)
    _, _, rows = plan(spec, tmp_path / "out")
    assert rows[0]["env_id"] == "Hopper-v5"


def test_a_pretraining_under_another_key_but_the_same_settings_is_reused(tmp_path, hopper_file):
    import dataclasses

    from enoto import sweep
    from enoto.run.folder import RunFolder
    from enoto.run.methods import build_run_config

    spec = sweep.load_spec(_spec(tmp_path / "grid.yaml", hopper_file))
    out = tmp_path / "out"
    stem = Path(str(hopper_file)).stem
    run = build_run_config("enoto-cql", "Hopper-v5", str(hopper_file), seed=0, preset="smoke", online_steps=200)
    # written by an older enoto whose key differed (a config field added since)
    old = RunFolder(out / "pretrained" / f"{stem}-seed0-0123456789ab")
    old.open(run, resume=False, dataset_card=None, versions={})
    other = RunFolder(out / "pretrained" / f"{stem}-seed1-ba9876543210")  # seed 1's, but other settings
    other.open(
        dataclasses.replace(run, seed=1, offline_steps=run.offline_steps + 1),
        resume=False,
        dataset_card=None,
        versions={},
    )
    pretrains, _, rows = sweep.plan(spec, out)
    outs = {Path(o).name for task in pretrains for o in task.outs}
    assert old.path.name in outs and other.path.name not in outs
    assert {r["pretrained"] for r in rows if r["seed"] == 0} == {str(old.path)}


def test_a_grid_with_more_online_steps_extends_its_finished_runs(grid, tmp_path):
    """Last in this file: it lengthens the module's grid."""
    spec, out, _ = grid
    longer = tmp_path / "longer.yaml"
    longer.write_text(spec.read_text().replace("online_steps: 200", "online_steps: 260"))
    result = json.loads(enoto("sweep", longer, "--out", out, "--no-progress").stdout.strip().splitlines()[-1])
    assert result["status"] == {"resumed": 4}
    for row in json.loads((out / "summary.json").read_text())["runs"]:
        steps = [r["step"] for r in read_metrics(Path(row["out"]) / "metrics.jsonl") if r["kind"] == "eval"]
        assert steps[-1] == 260 and steps == sorted(set(steps))


def test_an_unreachable_ray_address_is_one_line_at_once(hopper_file, tmp_path):
    pytest.importorskip("ray", reason="the ray extra is not installed")
    proc = enoto(
        "sweep",
        "--methods",
        "sac",
        "--datasets",
        hopper_file,
        "--env",
        "Hopper-v5",
        "--seeds",
        1,
        "--preset",
        "smoke",
        "--out",
        tmp_path / "s",
        "--ray",
        "127.0.0.1:9",
        "--no-progress",
        check=False,
    )
    assert proc.returncode == 2 and proc.stderr.strip().splitlines()[-1].startswith(
        "enoto: error: --ray: no Ray cluster"
    )
    assert "Traceback" not in proc.stderr


def test_a_variant_fine_tunes_the_zoos_pretrainings_named_by_dataset_and_seed(grid, tmp_path, hopper_file, monkeypatch):
    """``pretrained: zoo:...{dataset}...{seed}``: no pre-training of the grid's own; each seed
    fine-tunes its zoo entry, whose agent it scores first (online step 0 = the entry's last
    offline evaluation, the same agent on the same episodes)."""
    from enoto import sweep, zoo

    _, out, _ = grid
    monkeypatch.setenv("ENOTO_ZOO", str(tmp_path / "zoo"))
    for pre in sorted((out / "pretrained").iterdir()):
        seed = json.loads((pre / "config.json").read_text())["run"]["seed"]
        zoo.add(pre, f"cqln-{Path(hopper_file).stem}-seed{seed}")
    path = tmp_path / "zoo-grid.yaml"
    path.write_text(f"""
preset: smoke
seeds: 2
online_steps: 120
datasets:
  - {{dataset: {hopper_file}, env: Hopper-v5}}
variants:
  - {{label: ENOTO, method: enoto-cql, pretrained: "zoo:cqln-{{dataset}}-seed{{seed}}"}}
""")
    before = mappings()
    summary = sweep.run_sweep(sweep.load_spec(path), tmp_path / "zout", progress=False)  # one task: in this process
    # the task's compiled programs are given back with their memory mappings (sweep.execute)
    assert before is None or mappings()[0] < before[0] + 500, (before, mappings())
    assert not (tmp_path / "zout" / "pretrained").exists()
    for row in summary["runs"]:
        entry = tmp_path / "zoo" / f"cqln-{Path(hopper_file).stem}-seed{row['seed']}"
        assert row["status"] == "ran" and Path(row["pretrained"]) == entry
        start = [r for r in read_metrics(Path(row["out"]) / "metrics.jsonl") if r["kind"] == "eval"][0]
        last_offline = [r for r in read_metrics(entry / "metrics.jsonl") if r["kind"] == "eval"][-1]
        assert start["step"] == 0 and start["normalized_score"] == pytest.approx(last_offline["normalized_score"])
    missing = tmp_path / "missing.yaml"
    missing.write_text(path.read_text().replace("seed{seed}", "nothing{seed}"))
    with pytest.raises(Exception, match="no zoo entry"):
        sweep.run_sweep(sweep.load_spec(missing), tmp_path / "mout", progress=False)
    three = tmp_path / "three.yaml"  # seed 2 has no zoo entry: a selection without it plans
    three.write_text(path.read_text().replace("seeds: 2", "seeds: 3"))
    with pytest.raises(Exception, match="no zoo entry"):
        sweep.plan(sweep.load_spec(three), tmp_path / "tout")
    _, finetunes, rows = sweep.plan(sweep.load_spec(three), tmp_path / "tout", sweep.Selection(seeds=(0, 1)))
    assert sorted(Path(o).name for t in finetunes for o in t.outs) == ["seed0", "seed1"] and len(rows) == 3


@pytest.mark.parametrize(
    "text, message",
    [
        ("online_step: 10\n", "unknown key 'online_step' at the top level; did you mean 'online_steps'?"),
        ("sett: {eval_episodes: 1}\n", "unknown key 'sett' at the top level; did you mean 'set'?"),
    ],
)
def test_a_misspelled_grid_key_is_refused_with_the_closest_one(tmp_path, hopper_file, text, message):
    from enoto.errors import EnotoError
    from enoto.sweep import load_spec

    path = _spec(tmp_path / "g.yaml", hopper_file)
    path.write_text(text + path.read_text())
    with pytest.raises(EnotoError, match=message.replace("?", r"\?")):
        load_spec(path)
    variant = _spec(tmp_path / "v.yaml", hopper_file, "  - {label: X, method: sac, sets: {eval_episodes: 1}}")
    with pytest.raises(EnotoError, match=r"unknown key 'sets' in a variant; did you mean 'set'\?"):
        load_spec(variant)


def test_a_misspelled_setting_names_the_closest_one():
    from enoto.errors import EnotoError
    from enoto.run.methods import build_run_config

    with pytest.raises(EnotoError, match=r"unknown setting 'num_critic'; did you mean 'num_critics'\?"):
        build_run_config("enoto-cql", "Hopper-v5", None, preset="smoke", overrides={"num_critic": 5})
    with pytest.raises(EnotoError, match=r"'online.ucb_lamda'; did you mean 'online.ucb_lambda'\?"):
        build_run_config("enoto-cql", "Hopper-v5", None, preset="smoke", overrides={"online.ucb_lamda": 5})


def test_ray_without_its_extra_is_one_line_and_leaves_no_folder(tmp_path, hopper_file, monkeypatch):
    import builtins

    from enoto.errors import EnotoError
    from enoto.sweep import load_spec, run_sweep

    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray" or name.startswith("ray."):
            raise ImportError("No module named 'ray'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(EnotoError, match=r"pip install 'enoto\[ray\]'"):
        run_sweep(load_spec(_spec(tmp_path / "g.yaml", hopper_file)), tmp_path / "out", use_ray=True, progress=False)
    assert not (tmp_path / "out").exists()


def test_an_unreachable_ray_address_is_one_line_and_leaves_no_folder(tmp_path, hopper_file):
    import socket

    pytest.importorskip("ray", reason="the ray extra is not installed")
    from enoto.errors import EnotoError
    from enoto.sweep import load_spec, run_sweep

    with socket.socket() as s:  # a port nothing listens on once closed
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    spec = load_spec(_spec(tmp_path / "g.yaml", hopper_file))
    with pytest.raises(EnotoError, match=f"no Ray cluster answers at 127.0.0.1:{port}"):
        run_sweep(spec, tmp_path / "out", use_ray=True, ray_address=f"127.0.0.1:{port}", progress=False)
    assert not (tmp_path / "out").exists()


def test_a_sweep_writing_to_a_log_file_prints_lines_not_bars(tmp_path, hopper_file):
    spec = tmp_path / "small.yaml"
    spec.write_text(
        f"preset: smoke\nseeds: 1\nonline_steps: 60\ndatasets:\n  - {{dataset: {hopper_file}, env: Hopper-v5}}\n"
        "set: {learning_starts: 20, random_steps: 20, online_eval_interval: 60}\n"
        "variants:\n  - {label: SAC, method: sac}\n"
    )
    proc = subprocess.run(
        [sys.executable, "-m", "enoto.cli", "sweep", str(spec), "--out", str(tmp_path / "out")],
        capture_output=True,
        timeout=900,
    )  # progress on, stderr a pipe (a log file); bytes: \r kept
    assert proc.returncode == 0 and b"\r" not in proc.stderr and proc.stderr.count(b"sweep: ran") == 1


def test_only_seeds_names_the_seeds_themselves():
    from enoto.cli.main import _selection
    from enoto.errors import EnotoError

    assert _selection(None, None, "3").seeds == (3,)  # seed 3, not a count of three
    assert _selection(None, None, "0,2").seeds == (0, 2) and _selection(None, None, None).seeds == ()
    for bad in ("x", "1,1", "-1", ","):
        with pytest.raises(EnotoError, match="--only-seeds"):
            _selection(None, None, bad)


def test_local_workers_default_to_one_per_core_each_pinned_to_a_core_of_its_own():
    import os
    import time

    from enoto import sweep as sweeps

    cores = sweeps.usable_cores()
    assert sweeps.worker_count(None, tasks=100) == len(cores)
    assert sweeps.worker_count(None, tasks=1) == 1  # never more processes than tasks
    assert sweeps.worker_count(3, tasks=1) == 3  # --workers W is W
    assert sweeps.worker_slots(len(cores) + 1, cores) == [(i, None) for i in range(len(cores) + 1)]  # none pinned
    if len(cores) < 2 or not hasattr(os, "sched_setaffinity"):
        pytest.skip("pinning needs two usable cores")
    with sweeps.local_pool(2) as pool:
        list(pool.map(time.sleep, [1.0, 1.0]))
        pids = list(pool._processes)  # the pool's worker processes (concurrent.futures keeps them here)
        deadline = time.monotonic() + 30
        while any(len(os.sched_getaffinity(pid)) != 1 for pid in pids) and time.monotonic() < deadline:
            time.sleep(0.2)  # a worker that ran no task may still be starting
        affinities = [os.sched_getaffinity(pid) for pid in pids]
    assert len(pids) == 2
    assert sorted(a.pop() for a in affinities if len(a) == 1) == cores[:2]


def test_a_worker_compiles_into_its_own_cache_folder(tmp_path):
    # jax writes cache entries in place: two workers sharing a folder could read a half-written one
    code = (
        "from enoto import sweep; sweep.own_compilation_cache(3); "
        "import jax, jax.numpy as jnp; jax.jit(lambda x: x * 2 + 1)(jnp.arange(3.0)).block_until_ready()"
    )
    env = {**os.environ, "JAX_COMPILATION_CACHE_DIR": str(tmp_path)}
    subprocess.run([sys.executable, "-c", code], env=env, check=True, timeout=300)
    own = tmp_path / "worker-3"
    assert own.is_dir() and any(own.iterdir())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["worker-3"]  # nothing written beside it

"""The zoo: pre-trainings copied in with their card, listed, and fine-tuned by name."""

import json
import shutil

import pytest
from helpers import cli_main

from enoto import zoo
from enoto.cli import main as cli
from enoto.run import checkpoints
from enoto.run.logger import read_metrics


@pytest.fixture
def zoo_dir(tmp_path, monkeypatch):
    folder = tmp_path / "zoo"
    monkeypatch.setenv("ENOTO_ZOO", str(folder))
    return folder


def test_add_keeps_the_pretraining_less_its_online_files(smoke_run, zoo_dir, capsys):
    code, out, _ = cli_main(capsys, "zoo", "add", smoke_run, "--name", "hopper-smoke-seed0")
    assert code == 0
    row = json.loads(out)
    entry = zoo_dir / "hopper-smoke-seed0"
    assert row["finished"] and row["step"] == 40 and row["method"] == "enoto-cql"
    assert sorted(p.name for p in (entry / "checkpoints").iterdir()) == [
        "offline_final.ckpt"
    ]  # no online files, no replay
    assert {r["phase"] for r in read_metrics(entry / "metrics.jsonl")} == {"offline"}
    assert (entry / "checkpoints" / "offline_final.ckpt").read_bytes() == (
        smoke_run / "checkpoints" / "offline_final.ckpt"
    ).read_bytes()
    card = (entry / "CARD.md").read_text()
    assert "zoo:hopper-smoke-seed0" in card and zoo.sha256(entry / "checkpoints" / "offline_final.ckpt") in card
    stored = json.loads((entry / "config.json").read_text())["run"]
    assert stored["dataset"] == "hopper-random-small"  # the name, not this machine's path
    code, _, err = cli_main(capsys, "zoo", "add", smoke_run, "--name", "hopper-smoke-seed0")
    assert code == 2 and "--force" in err and len(err.strip().splitlines()) == 1


def test_list_and_finetune_by_name(smoke_run, hopper_file, zoo_dir, tmp_path, capsys):
    zoo.add(smoke_run, "a-seed0", folder=zoo_dir)
    code, out, _ = cli_main(capsys, "zoo", "list", "--json")
    rows = [json.loads(line) for line in out.splitlines()]
    assert code == 0 and [(r["name"], r["where"]) for r in rows] == [("a-seed0", "zoo"), (cli.DEMO_AGENT, "shipped")]
    assert rows[1]["step"] == 60_000 and zoo.resolve(f"zoo:{cli.DEMO_AGENT}") == cli.demo_agent()
    assert zoo.resolve("zoo:a-seed0") == zoo_dir / "a-seed0" / "checkpoints" / "offline_final.ckpt"
    ft = tmp_path / "ft"
    code, _, err = cli_main(
        capsys,
        "finetune",
        "--checkpoint",
        "zoo:a-seed0",
        "--out",
        ft,
        "--online-steps",
        "120",
        "--dataset",
        hopper_file,
        "--no-progress",
    )
    assert code == 0, err
    origin = checkpoints.origin(ft / "checkpoints" / "online_final.ckpt")
    assert origin["method"] == "enoto-cql"
    assert [r["step"] for r in read_metrics(ft / "metrics.jsonl") if r["kind"] == "eval"][-1] == 120


def test_unknown_and_unfinished_entries_are_refused_in_one_line(smoke_run, zoo_dir, tmp_path, capsys):
    code, _, err = cli_main(capsys, "finetune", "--checkpoint", "zoo:nothing", "--out", tmp_path / "x")
    assert code == 2 and "no zoo entry 'nothing'" in err and len(err.strip().splitlines()) == 1
    run = tmp_path / "unfinished"
    shutil.copytree(smoke_run, run)
    final = run / "checkpoints" / "offline_final.ckpt"
    final.rename(run / "checkpoints" / "offline_latest.ckpt")
    made = zoo.add(run, "half", folder=zoo_dir)
    assert not made.finished and made.checkpoint.name == "offline_latest.ckpt"
    code, out, _ = cli_main(capsys, "zoo", "list")
    assert "40/40" in out  # its step of those planned
    code, _, err = cli_main(capsys, "finetune", "--checkpoint", "zoo:half", "--out", tmp_path / "y")
    assert code == 2 and "unfinished pre-training" in err and "--resume" in err

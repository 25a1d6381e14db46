"""The run folder's contract: it never overwrites, refuses another configuration, reports its
resume points and status, and truncates the metrics a resumed phase writes again."""

import dataclasses
import json

import jax
import pytest

from enoto.agents import sacn
from enoto.errors import EnotoError
from enoto.run import checkpoints
from enoto.run.folder import RunFolder
from enoto.run.logger import MetricsLogger
from enoto.run.methods import build_run_config

RUN = build_run_config("cql-sac", "Hopper-v5", "data.hdf5", preset="smoke")


def _folder(tmp_path, run=RUN):
    folder = RunFolder(tmp_path / "run")
    folder.open(run, resume=False, dataset_card=None, versions={"enoto_version": "test"})
    return folder


def _checkpoint(folder, name, step):
    cfg = sacn.SACNConfig(num_critics=2, hidden_dims=(8,))
    state = sacn.create_agent(jax.random.PRNGKey(0), 3, 2, cfg)
    checkpoints.save(folder.checkpoint(name), state, cfg, {"phase": name.split("_")[0], "step": step})


def test_open_writes_the_run_and_refuses_a_second_open_without_resume(tmp_path):
    folder = _folder(tmp_path)
    assert folder.stored_run() == RUN
    assert json.loads(folder.config.read_text())["enoto_version"] == "test"
    with pytest.raises(EnotoError, match="already holds files of a run; pass --resume"):
        folder.open(RUN, resume=False, dataset_card=None, versions={})
    stray = tmp_path / "stray"
    stray.mkdir()
    (stray / "notes.txt").write_text("mine")
    with pytest.raises(EnotoError, match="files of no enoto run; choose another --out") as refused:
        RunFolder(stray).open(RUN, resume=False, dataset_card=None, versions={})
    assert "--resume" not in str(refused.value)  # advice a folder that holds no run cannot follow
    folder.open(RUN, resume=True, dataset_card=None, versions={})  # the same run resumes
    for other in (
        dataclasses.replace(RUN, online_steps=RUN.online_steps - 1),
        dataclasses.replace(RUN, seed=RUN.seed + 1),
    ):
        with pytest.raises(EnotoError, match="online_steps|seed"):  # step counts may only grow
            folder.open(other, resume=True, dataset_card=None, versions={})
    longer = dataclasses.replace(RUN, online_steps=RUN.online_steps + 1, offline_steps=RUN.offline_steps + 1)
    folder.open(longer, resume=True, dataset_card=None, versions={})  # nothing online yet: both may grow
    assert folder.stored_run() == longer
    _checkpoint(folder, "online_latest", 5)
    with pytest.raises(EnotoError, match="offline_steps"):  # after the switch the offline phase is fixed
        folder.open(
            dataclasses.replace(longer, offline_steps=longer.offline_steps + 1),
            resume=True,
            dataset_card=None,
            versions={},
        )


def test_status_moves_from_new_to_partial_to_done_and_refuses_another_configuration(tmp_path):
    folder = RunFolder(tmp_path / "run")
    assert folder.status(RUN, "offline") == "new"
    folder = _folder(tmp_path)
    _checkpoint(folder, "offline_latest", 5)
    assert folder.status(RUN, "offline") == "partial"
    _checkpoint(folder, "offline_final", 10)
    assert folder.status(RUN, "offline") == "done"
    assert folder.status(RUN, "online") == "partial"
    other = dataclasses.replace(RUN, online_steps=RUN.online_steps - 1)
    with pytest.raises(EnotoError, match="another configuration"):
        folder.status(other, "online")
    assert folder.status(other, "offline", same_fields=("offline", "seed")) == "done"  # compared on those only
    _checkpoint(folder, "online_final", RUN.online_steps)
    assert folder.status(RUN, "online") == "done"
    assert folder.status(dataclasses.replace(RUN, online_steps=RUN.online_steps + 1), "online") == "partial"  # extended


def test_resume_points_and_truncation_drop_what_a_resumed_phase_writes_again(tmp_path):
    folder = _folder(tmp_path)
    logger = MetricsLogger(folder.path)
    for step in (2, 4, 6):
        logger.log("eval", "online", step, {"return": float(step), "normalized_score": 1.0}, total_step=step)
    logger.log("eval", "offline", 10, {"return": 0.0, "normalized_score": 0.0}, total_step=0)
    logger.close()
    _checkpoint(folder, "offline_final", 10)
    _checkpoint(folder, "online_latest", 4)
    points = folder.resume_points()
    assert points == {"offline_final": 10, "online_latest": 4}
    folder.truncate_metrics(points)
    assert [(r["phase"], r["step"]) for r in folder.records("eval")] == [("online", 2), ("online", 4), ("offline", 10)]
    assert folder.evaluations_csv.read_text().count("\n") == 4  # header and the three kept evaluations
    assert folder.summary()["online"]["step"] == 4


def test_a_folder_is_discarded_only_when_this_command_made_it_and_wrote_no_checkpoint(tmp_path):
    from enoto.run.folder import RunFolder
    from enoto.run.methods import build_run_config

    run = build_run_config("sac", "Hopper-v5", None, preset="smoke")
    made = RunFolder(tmp_path / "new")
    made.open(run, resume=False, dataset_card=None, versions={})
    made.discard_if_unstarted()
    assert not made.path.exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    filled = RunFolder(empty)
    filled.open(run, resume=False, dataset_card=None, versions={})
    filled.discard_if_unstarted()
    assert empty.exists() and not any(empty.iterdir())  # the user's folder stays, emptied
    started = RunFolder(tmp_path / "started")
    started.open(run, resume=False, dataset_card=None, versions={})
    started.checkpoints.mkdir()
    (started.checkpoints / "online_latest.ckpt").write_bytes(b"x")
    started.discard_if_unstarted()
    assert started.config.exists()
    resumed = RunFolder(tmp_path / "started")
    resumed.open(run, resume=True, dataset_card=None, versions={})
    (resumed.checkpoints / "online_latest.ckpt").unlink()
    resumed.discard_if_unstarted()  # a resumed folder is never this command's to remove
    assert resumed.config.exists()


def test_a_refused_resume_names_each_setting_apart_with_its_stored_and_new_value():
    from enoto.run.folder import settings_apart

    run = build_run_config("cql-sac", "Hopper-v5", "d.hdf5", preset="smoke")
    other = dataclasses.replace(run, seed=3, offline=dataclasses.replace(run.offline, actor_lr=0.5))
    assert settings_apart(run, other, ["seed", "offline"]) == [
        "seed=0 (now 3)",
        f"offline.actor_lr={run.offline.actor_lr!r} (now 0.5)",
    ]
    iql = build_run_config("iql", "Hopper-v5", "d.hdf5", preset="smoke")
    assert settings_apart(run, iql, ["online"]) == ["online=SACNConfig (now IQLConfig)"]


CARD = {"transitions": 200, "episodes": 4, "return_mean": 812.5, "return_std": 30.25, "env_id": "Hopper-v5"}


def test_a_fine_tuning_that_reads_other_data_than_its_pre_training_says_so_once(tmp_path):
    from enoto.run.experiment import other_dataset_notes

    pre = RunFolder(tmp_path / "pre")
    pre.open(RUN, resume=False, dataset_card=CARD, versions={})
    assert pre.stored_card() == CARD
    start = pre.checkpoint("offline_final")
    iql = build_run_config("iql", "Hopper-v5", "data.hdf5", preset="smoke")  # half of each batch from the data
    assert iql.offline_ratio > 0
    assert other_dataset_notes(iql, [start, start], dict(CARD)) == []
    (note,) = other_dataset_notes(iql, [start, start], dict(CARD, return_mean=790.0))
    assert "pre-trained on another dataset than 'data.hdf5'" in note
    assert "mean return 812.5, here 200 transitions, mean return 790.0" in note
    assert other_dataset_notes(iql, [start], dict(CARD, episodes=5)) != []
    # the online phase of cql-sac reads no data: nothing to say; nor without a stored card
    assert other_dataset_notes(RUN, [start], dict(CARD, return_mean=790.0)) == []
    assert other_dataset_notes(iql, [tmp_path / "elsewhere" / "checkpoints" / "x.ckpt"], CARD) == []

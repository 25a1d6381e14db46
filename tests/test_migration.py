"""Files of format 1 (every file written before the format had a number) and format 2 read through
the migration's steps as the behaviour they were made with; new files are written at the current
format."""

import dataclasses
import json

import flax.serialization
import pytest
from helpers import METHOD_OF

from enoto import zoo
from enoto.agents import learner as learners
from enoto.errors import EnotoError
from enoto.run import checkpoints, migration
from enoto.run.folder import RunFolder
from enoto.run.methods import build_run_config, run_config_from_json


def _format1_run(run) -> dict:
    """``run`` as format 1 wrote it before the fields of the FORMAT1 tables existed."""
    d = {k: v for k, v in run.to_json().items() if k not in migration.FORMAT1_RUN}
    d["offline_step_keys"] = "per_chunk"  # a format-1 setting format 2 no longer has
    for side in ("offline", "online"):
        if d.get(side) is not None:
            legacy = {
                **migration.FORMAT1_LEARNERS[d[side]["learner"]],
                **migration.FORMAT2_LEARNERS.get(d[side]["learner"], {}),
            }
            d[side] = {k: v for k, v in d[side].items() if k not in legacy}
    return d


def test_every_learner_has_its_format1_table_and_the_format2_table_names_fields():
    assert set(migration.FORMAT1_LEARNERS) == set(learners.all_learners())
    assert set(migration.FORMAT2_LEARNERS) <= set(learners.all_learners())
    for name, table in [*migration.FORMAT1_LEARNERS.items(), *migration.FORMAT2_LEARNERS.items()]:
        fields = {f.name for f in dataclasses.fields(learners.get(name).config_type)}
        assert set(table) <= fields, name


def test_a_format1_awac_run_reads_as_the_gaussian_and_rlkits_backup():
    run = build_run_config("awac", "Hopper-v5", "data.hdf5", preset="smoke")
    old = run_config_from_json(migration.run_json(_format1_run(run), 1))
    assert (old.offline.policy_distribution, old.offline.backup, old.online.policy_distribution) == (
        "gaussian",
        "plain",
        "gaussian",
    )


@pytest.mark.parametrize("learner", sorted(METHOD_OF))
def test_a_format1_learner_config_reads_as_the_behaviour_it_was_made_with(learner):
    run = build_run_config(METHOD_OF[learner], "Hopper-v5", "data.hdf5", preset="smoke")
    saved = _format1_run(run)["offline"]
    saved.pop("learner")
    table = migration.FORMAT1_LEARNERS[learner]
    old = learners.config_from_dict(migration.learner_config(saved, learner), learner=learner)
    assert {k: getattr(old, k) for k in table} == table
    assert learners.config_from_dict({**saved, **table}, learner=learner) == old
    if any(getattr(run.offline, k) != v for k, v in table.items()):
        assert old != run.offline  # a format-1 file is not read with today's defaults


def test_a_format1_run_keeps_its_switch_and_eval_seeds_and_a_resume_with_new_settings_is_refused(tmp_path):
    run = build_run_config("cql-sac", "Hopper-v5", "data.hdf5", preset="smoke")
    (tmp_path / "config.json").write_text(json.dumps({"run": _format1_run(run)}))  # no "format": format 1
    old = RunFolder(tmp_path).stored_run()
    assert (old.switch_optimizers, old.eval_seed_stride) == ("reset", 1)
    assert (old.offline.conservative_reduction, old.offline.backup, old.offline.temperature_order) == (
        "sum",
        "soft",
        "last",
    )
    assert not hasattr(old, "offline_step_keys")
    with pytest.raises(EnotoError, match="other settings"):
        RunFolder(tmp_path).open(run, resume=True, dataset_card=None, versions={})
    (tmp_path / "config.json").write_text(json.dumps({"format": migration.RUN_FORMAT, "run": run.to_json()}))
    assert RunFolder(tmp_path).stored_run() == run


def test_new_files_are_written_at_the_current_format(tmp_path, smoke_run):
    assert json.loads((smoke_run / "config.json").read_text())["format"] == migration.RUN_FORMAT
    payload = flax.serialization.msgpack_restore((smoke_run / "checkpoints" / "offline_final.ckpt").read_bytes())
    assert json.loads(payload["meta"])["format"] == migration.CHECKPOINT_FORMAT == checkpoints.FORMAT


def test_a_newer_format_is_refused_in_one_line(tmp_path, smoke_run):
    config = json.loads((smoke_run / "config.json").read_text())
    (tmp_path / "config.json").write_text(json.dumps({**config, "format": migration.RUN_FORMAT + 1}))
    with pytest.raises(EnotoError, match="newer enoto"):
        RunFolder(tmp_path).stored_run()
    path = tmp_path / "c.ckpt"
    payload = flax.serialization.msgpack_restore((smoke_run / "checkpoints" / "offline_final.ckpt").read_bytes())
    payload["meta"] = json.dumps({**json.loads(payload["meta"]), "format": "enoto-checkpoint-v9"})
    path.write_bytes(flax.serialization.msgpack_serialize(payload))
    with pytest.raises(EnotoError, match="enoto-checkpoint-v9"):
        checkpoints.load(path)


def test_a_format1_checkpoint_loads_with_its_old_learner_config(tmp_path, smoke_run):
    source = smoke_run / "checkpoints" / "offline_final.ckpt"
    state, config, _ = checkpoints.load(source)
    payload = flax.serialization.msgpack_restore(source.read_bytes())
    meta = json.loads(payload["meta"])
    meta["format"] = migration.FORMAT1_CHECKPOINT
    meta["config"] = {k: v for k, v in meta["config"].items() if k not in migration.FORMAT1_LEARNERS["sacn"]}
    payload["meta"] = json.dumps(meta)
    (tmp_path / "old.ckpt").write_bytes(flax.serialization.msgpack_serialize(payload))
    old_state, old_config, old_meta = checkpoints.load(tmp_path / "old.ckpt")
    assert checkpoints.params_equal(old_state, state)
    assert (old_config.conservative_reduction, old_config.backup) == ("sum", "soft")
    assert old_meta["format"] == migration.CHECKPOINT_FORMAT


def test_a_format2_awac_run_and_checkpoint_read_as_the_gaussian_they_were_made_with(tmp_path):
    run = build_run_config("awac", "Hopper-v5", "data.hdf5", preset="smoke")
    assert run.offline.policy_distribution == run.online.policy_distribution == "tanh_gaussian"
    d = run.to_json()
    for side in ("offline", "online"):  # as format 2 wrote it: d3rlpy 2.x's soft backup, no policy_distribution
        d[side] = {**{k: v for k, v in d[side].items() if k != "policy_distribution"}, "backup": "soft"}
    (tmp_path / "config.json").write_text(json.dumps({"format": 2, "run": d}))
    old = RunFolder(tmp_path).stored_run()
    assert old.offline.policy_distribution == old.online.policy_distribution == "gaussian"
    assert old.offline.backup == "soft"  # a format-2 file holds its backup
    assert dataclasses.replace(old.offline, policy_distribution="tanh_gaussian", backup="squashed") == run.offline
    with pytest.raises(EnotoError, match=r"offline.policy_distribution='gaussian' \(now 'tanh_gaussian'\)"):
        RunFolder(tmp_path).open(run, resume=True, dataset_card=None, versions={})
    meta = {"format": migration.FORMAT2_CHECKPOINT, "learner": "awac", "config": d["offline"], "extra": {"run": d}}
    meta["config"] = {k: v for k, v in meta["config"].items() if k != "learner"}
    new = migration.checkpoint_meta(meta, "old.ckpt")
    assert new["config"]["policy_distribution"] == new["extra"]["run"]["online"]["policy_distribution"] == "gaussian"
    assert new["format"] == migration.CHECKPOINT_FORMAT


def test_a_format1_api_save_without_its_run_reloads_with_its_old_behaviour(tmp_path):
    import enoto

    agent = enoto.Agent("cql-sac", env_id="Hopper-v5", preset="smoke", seed=1, switch_optimizers="reset")
    path = agent.save(tmp_path / "a.ckpt")
    assert enoto.Agent.load(path).run == agent.run
    payload = flax.serialization.msgpack_restore(path.read_bytes())  # as format 1 saved it before the run was kept
    meta = json.loads(payload["meta"])
    meta["format"] = migration.FORMAT1_CHECKPOINT
    meta["extra"].pop("run")
    meta["config"] = {k: v for k, v in meta["config"].items() if k not in migration.FORMAT1_LEARNERS["sacn"]}
    payload["meta"] = json.dumps(meta)
    path.write_bytes(flax.serialization.msgpack_serialize(payload))
    old = enoto.Agent.load(path).run
    assert (old.offline.conservative_reduction, old.offline.backup, old.switch_optimizers, old.random_steps) == (
        "sum",
        "soft",
        "reset",
        old.learning_starts,
    )
    assert old.eval_seed_stride == 1 and agent.run.eval_seed_stride == 1000  # format 1's evaluation seeds


@pytest.mark.parametrize("entry", zoo.entries(), ids=lambda e: e.name)
def test_the_shipped_agent_and_the_zoo_load_through_the_migration(entry):
    """The package's agent and the committed zoo entries (format 1) read as they were trained."""
    run = RunFolder(entry.path).stored_run()
    stored = json.loads((entry.path / "config.json").read_text())["run"]
    if hasattr(run.offline, "conservative_reduction"):  # the CQL family's (format 1 summed the penalty)
        assert run.offline.conservative_reduction == stored["offline"].get("conservative_reduction", "sum")
    if hasattr(run.offline, "policy_distribution"):  # AWAC's (format 2 wrote d3rlpy 2.x's Gaussian)
        assert run.offline.policy_distribution == stored["offline"].get("policy_distribution", "gaussian")
    assert run.switch_optimizers == stored.get("switch_optimizers", "reset")
    assert run_config_from_json(run.to_json()) == run
    state, config, meta = checkpoints.load(entry.checkpoint)
    from_data = ("observation_mean", "observation_std", "reward_scale")  # what each learner's prepare() fills in
    assert config == dataclasses.replace(
        run.offline, **{k: getattr(config, k) for k in from_data if hasattr(config, k)}
    )
    assert meta["format"] == migration.CHECKPOINT_FORMAT


def test_the_long_runs_branch_tool_reads_an_older_config_through_the_migration(tmp_path, smoke_run, monkeypatch):
    """benchmarks/long/branch_run.py branches a format-1 run as the behaviour it was made with and
    writes the branch's config.json at the current format."""
    import shutil
    import sys
    from pathlib import Path

    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "benchmarks" / "long"))
    monkeypatch.delitem(sys.modules, "branch_run", raising=False)
    import branch_run

    src = tmp_path / "src"
    shutil.copytree(smoke_run, src)
    stored = json.loads((src / "config.json").read_text())
    run = run_config_from_json(stored["run"])
    (src / "config.json").write_text(json.dumps({**stored, "format": 1, "run": _format1_run(run)}))
    out = tmp_path / "branch"
    step = branch_run.branch(src, src / "checkpoints" / "offline_final.ckpt", out, run.offline_steps * 2, {})
    assert step == run.offline_steps
    written = json.loads((out / "config.json").read_text())
    assert written["format"] == migration.RUN_FORMAT
    branched = RunFolder(out).stored_run()
    assert (branched.switch_optimizers, branched.offline.conservative_reduction) == ("reset", "sum")
    assert branched.offline_steps == run.offline_steps * 2

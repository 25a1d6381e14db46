"""A full disk, whichever file meets it: one line (what could not be written, how to go on), exit
code 4, no partial file left, and the resumed run's files whole."""

import errno
import json

import numpy as np
import pytest
from helpers import cli_main

from enoto.data.d4rl import write_hdf5
from enoto.errors import EnotoError, WriteError, write_text
from enoto.run.logger import MetricsLogger, read_metrics


def test_a_full_disk_is_one_line_with_its_own_exit_code_and_the_run_resumes_whole(
    tmp_path, hopper_file, capsys, monkeypatch
):
    """The disk fills halfway through the online checkpoint; after a resume, halfway through a
    metrics line; a second resume finishes with every file whole."""
    from pathlib import Path

    out = tmp_path / "full"
    args = ["run", "--method", "cql-sac", "--dataset", hopper_file, "--env", "Hopper-v5", "--out", out]
    args += ["--preset", "smoke", "--no-progress"]
    real_write, real_log = Path.write_bytes, MetricsLogger.log

    def full(self, data):
        if self.name.startswith("online_latest"):  # the disk fills halfway through the file
            real_write(self, data[: len(data) // 2])
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_write(self, data)

    def one_line(err):
        lines = [line for line in err.strip().splitlines() if line.startswith("enoto: error")]
        assert len(lines) == 1 and "Traceback" not in err and "No space left on device" in lines[0], err
        assert "--resume" in lines[0]
        return lines[0]

    monkeypatch.setattr(Path, "write_bytes", full)
    code, _, err = cli_main(capsys, *args)
    assert code == 4 and "online_latest.ckpt" in one_line(err)
    assert not list((out / "checkpoints").glob("*.partial*"))
    assert (out / "checkpoints" / "offline_final.ckpt").exists()
    monkeypatch.setattr(Path, "write_bytes", real_write)

    def fills(self, kind, phase, step, values, total_step=None):
        if phase == "online" and kind == "eval" and step > 150:  # after the online checkpoint at 150
            self._jsonl.write('{"kind": "eval", "phase": "onl')  # half a line, then the disk is full
            self._jsonl.flush()
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_log(self, kind, phase, step, values, total_step)

    monkeypatch.setattr(MetricsLogger, "log", fills)
    code, _, err = cli_main(capsys, *args, "--resume")
    assert code == 4 and one_line(err)
    assert not (out / "metrics.jsonl").read_text().endswith("\n")  # the cut line is there
    monkeypatch.setattr(MetricsLogger, "log", real_log)
    code, _, err = cli_main(capsys, *args, "--resume")
    assert code == 0, err
    assert (out / "checkpoints" / "online_final.ckpt").exists()
    records = read_metrics(out / "metrics.jsonl")  # every line whole again
    online = [r["step"] for r in records if r["phase"] == "online" and r["kind"] == "eval"]
    assert len(online) == len(set(online)) and max(online) > 150
    rows = (out / "evaluations.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + sum(r["kind"] == "eval" for r in records)


def test_a_cut_last_line_is_left_out_and_a_damaged_one_is_refused(tmp_path):
    path = tmp_path / "metrics.jsonl"
    whole = json.dumps({"kind": "eval", "phase": "online", "step": 1}) + "\n"
    path.write_text(whole + '{"kind": "ev')
    assert read_metrics(path) == [json.loads(whole)]
    path.write_text('{"kind": "ev\n' + whole)
    with pytest.raises(EnotoError, match="line 1"):
        read_metrics(path)


@pytest.mark.parametrize("target", ["dataset", "text"])
def test_a_file_that_cannot_be_written_is_one_line_and_leaves_no_partial_file(tmp_path, monkeypatch, target):
    """The dataset writer of `data make` and `data fetch`, and the text writer of config.json,
    summary.json and a resume's rewritten metrics."""
    from pathlib import Path

    import h5py

    def cut(path, *args, **kwargs):  # a few bytes, then the disk is full
        open(path, "wb").write(b"\x89HDF")
        raise OSError(errno.ENOSPC, "No space left on device")

    path = tmp_path / ("data.hdf5" if target == "dataset" else "config.json")
    if target == "dataset":
        monkeypatch.setattr(h5py, "File", cut)
        with pytest.raises(WriteError) as e:
            write_hdf5(path, {"rewards": np.zeros(3)}, {})
        assert "enoto data make" in str(e.value)
    else:
        monkeypatch.setattr(Path, "write_text", cut)
        with pytest.raises(WriteError) as e:
            write_text(path, "{}")
        assert "--resume" in str(e.value)
    message = str(e.value)
    assert "\n" not in message and str(path) in message and "No space left on device" in message
    assert list(tmp_path.iterdir()) == []  # neither the file nor its partial one

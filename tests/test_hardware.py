"""The bfloat16 hint: a preset's bfloat16 products on a CPU without bfloat16 instructions get one
line saying float32 is faster there (enoto/hardware.py); every other case stays silent."""

import pytest
from helpers import cli_main

from enoto import hardware
from enoto.methods import resolve

ZEN3 = {"fpu", "avx", "avx2", "fma"}  # flags of a CPU without bfloat16 instructions
ZEN4 = ZEN3 | {"avx512f", "avx512_bf16"}


def test_cpu_flags_are_the_first_processors(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nflags\t\t: fpu avx2 avx512_bf16\n\nprocessor\t: 1\nflags\t\t: fpu\n")
    assert hardware.cpu_flags(info) == {"fpu", "avx2", "avx512_bf16"}
    assert hardware.cpu_flags(tmp_path / "missing") is None


@pytest.mark.parametrize("method, preset, overrides, flags, backend, says", [
    ("enoto-cql", "cpu", {}, ZEN3, "cpu", True),  # both learners bfloat16 from the preset
    ("calql", "paper", {}, ZEN3, "cpu", True),
    ("enoto-cql", "cpu", {}, ZEN4, "cpu", False),  # the instructions are there
    ("enoto-cql", "cpu", {}, None, "cpu", False),  # flags unknown (no /proc/cpuinfo)
    ("enoto-cql", "cpu", {}, ZEN3, "gpu", False),
    ("enoto-cql", "cpu", {"compute_dtype": "float32"}, ZEN3, "cpu", False),
    ("enoto-cql", "cpu", {"compute_dtype": "bfloat16"}, ZEN3, "cpu", False),  # the user's choice
    ("enoto-cql", "smoke", {}, ZEN3, "cpu", False),  # float32
    ("iql", "cpu", {}, ZEN3, "cpu", False),  # float32
])
def test_the_hint_names_only_a_presets_bfloat16_on_a_cpu_without_it(monkeypatch, method, preset, overrides, flags,
                                                                    backend, says):
    monkeypatch.setattr(hardware, "cpu_flags", lambda *a: flags)
    run, sources = resolve(method, "Hopper-v5", "d.hdf5", preset=preset, overrides=overrides)
    hint = hardware.bfloat16_hint(run, sources, backend=backend)
    assert (hint is not None) == says
    if says:
        assert "--set compute_dtype=float32" in hint and "\n" not in hint


def test_the_command_line_prints_the_hint_on_stderr(capsys, monkeypatch, tmp_path):
    monkeypatch.setattr(hardware, "cpu_flags", lambda *a: ZEN3)
    args = ["run", "--method", "enoto-cql", "--env", "Hopper-v5", "--dataset", "d.hdf5", "--out", tmp_path / "r",
            "--print-config"]
    code, out, err = cli_main(capsys, *args)
    assert code == 0 and "offline.compute_dtype = 'bfloat16'  # preset cpu" in out
    assert err.count("enoto: note: preset cpu computes in bfloat16") == 1
    code, out, err = cli_main(capsys, *args, "--set", "compute_dtype=float32")
    assert code == 0 and "compute_dtype" not in err

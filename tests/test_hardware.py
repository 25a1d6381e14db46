"""The bfloat16 hint: a preset's bfloat16 products on a CPU without bfloat16 instructions get one
line saying float32 is faster there (enoto/machine/hardware.py); every other case stays silent."""

import pytest
from helpers import cli_main

from enoto.machine import hardware
from enoto.run.methods import resolve

ZEN3 = {"fpu", "avx", "avx2", "fma"}  # flags of a CPU without bfloat16 instructions
ZEN4 = ZEN3 | {"avx512f", "avx512_bf16"}


def test_cpu_flags_are_the_first_processors(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nflags\t\t: fpu avx2 avx512_bf16\n\nprocessor\t: 1\nflags\t\t: fpu\n")
    assert hardware.cpu_flags(info) == {"fpu", "avx2", "avx512_bf16"}
    assert hardware.cpu_flags(tmp_path / "missing") is None


@pytest.mark.parametrize(
    "method, preset, overrides, flags, backend, says",
    [
        ("enoto-cql", "cpu", {}, ZEN3, "cpu", True),  # both learners bfloat16 from the preset
        ("calql", "paper", {}, ZEN3, "cpu", True),
        ("enoto-cql", "cpu", {}, ZEN4, "cpu", False),  # the instructions are there
        ("enoto-cql", "cpu", {}, None, "cpu", False),  # flags unknown (no /proc/cpuinfo)
        ("enoto-cql", "cpu", {}, ZEN3, "gpu", False),
        ("enoto-cql", "cpu", {"compute_dtype": "float32"}, ZEN3, "cpu", False),
        ("enoto-cql", "cpu", {"compute_dtype": "bfloat16"}, ZEN3, "cpu", False),  # the user's choice
        ("enoto-cql", "smoke", {}, ZEN3, "cpu", False),  # float32
        ("iql", "cpu", {}, ZEN3, "cpu", False),  # float32
    ],
)
def test_the_hint_names_only_a_presets_bfloat16_on_a_cpu_without_it(
    monkeypatch, method, preset, overrides, flags, backend, says
):
    monkeypatch.setattr(hardware, "cpu_flags", lambda *a: flags)
    run, sources = resolve(method, "Hopper-v5", "d.hdf5", preset=preset, overrides=overrides)
    hint = hardware.bfloat16_hint(run, sources, backend=backend)
    assert (hint is not None) == says
    if says:
        assert "--set compute_dtype=float32" in hint and "\n" not in hint


def test_the_command_line_prints_the_hint_once_every_check_has_passed(capsys, monkeypatch, tmp_path, hopper_file):
    """`enoto pretrain` prints the note before its first progress line; a refused command prints
    its one error line only; --resume, which keeps the folder's settings, prints no note. The smoke
    preset is given bfloat16 here so that the run stays small."""
    from enoto.run import methods

    monkeypatch.setattr(hardware, "cpu_flags", lambda *a: ZEN3)
    monkeypatch.setattr(hardware, "default_backend", lambda: "cpu")
    monkeypatch.setitem(
        methods.PRESETS,
        "smoke",
        {**methods.PRESETS["smoke"], "sacn": {**methods.PRESETS["smoke"]["sacn"], "compute_dtype": "bfloat16"}},
    )
    args = [
        "pretrain",
        "--method",
        "enoto-cql",
        "--dataset",
        hopper_file,
        "--env",
        "Hopper-v5",
        "--out",
        tmp_path / "r",
        "--preset",
        "smoke",
        "--offline-steps",
        "20",
        "--no-progress",
    ]
    code, _, err = cli_main(capsys, *args)
    lines = err.splitlines()
    assert code == 0 and lines[0].startswith("enoto: note: preset smoke computes in bfloat16")
    assert sum("enoto: note" in line for line in lines) == 1 and len(lines) > 1  # progress lines follow it
    code, _, err = cli_main(capsys, *args)  # the folder exists: refused
    assert code == 2 and len(err.splitlines()) == 1 and err.startswith("enoto: error:")
    code, _, err = cli_main(capsys, *args, "--resume")
    assert code == 0 and "enoto: note" not in err
    code, out, err = cli_main(capsys, *args, "--set", "compute_dtype=float32", "--print-config")
    assert code == 0 and "compute_dtype = 'float32'  # --set" in out and "enoto: note" not in err

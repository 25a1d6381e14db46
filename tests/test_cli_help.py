"""The command line's help text, its seed arguments and its refusals of misspelled flags."""

import re

import pytest
from helpers import cli_main

from enoto import __version__
from enoto.cli import main as cli
from enoto.cli.data import DATA_COMMANDS

_main = cli_main


def test_top_level_help_lists_data_and_version_prints_it(capsys):
    code, out, _ = _main(capsys, "--help")
    assert code == 0 and re.search(r"\{run,.*data.*\}", out.splitlines()[0]) and "• data" in out
    code, out, _ = _main(capsys, "--version")
    assert code == 0 and out.strip() == f"enoto {__version__}"


@pytest.mark.parametrize("command", [*cli.COMMANDS, *(f"data {c}" for c in DATA_COMMANDS)])
def test_every_commands_help_is_plain(capsys, command):
    code, out, _ = _main(capsys, *command.split(), "--help")
    assert code == 0
    for mark in ("{None", "None}", "(default: None)", "(default: )", "``"):
        assert mark not in out, (command, mark)
    defaults = [line for line in out.splitlines() if line.count("(default") > 1]
    assert not defaults, defaults  # a docstring's default and tyro's, doubled


def test_choices_and_positional_names_show(capsys):
    assert "--preset {paper,cpu,smoke}" in _main(capsys, "run", "--help")[1]
    assert "--exploration {none,ucb,bootstrapped-dqn,oac}" in _main(capsys, "run", "--help")[1]
    assert "--preset {smoke,demo,cpu,paper}" in _main(capsys, "data", "make", "--help")[1]
    assert "SWEEP_DIR [SWEEP_DIR ...]" in _main(capsys, "plot", "--help")[1]
    assert "[FILE]" in _main(capsys, "sweep", "--help")[1].splitlines()[0]
    assert " CHECKPOINT" in _main(capsys, "evaluate", "--help")[1].splitlines()[0]
    assert " NAME" in _main(capsys, "data", "make", "--help")[1].splitlines()[0]


def test_seeds_take_a_count_or_a_list():
    assert cli.parse_seeds("3") == [0, 1, 2]
    assert cli.parse_seeds("0,2") == [0, 2] and cli.parse_seeds("5,") == [5]
    for bad in ("0", "x", "1,1", ","):
        with pytest.raises(cli.EnotoError, match="a count such as 3"):
            cli.parse_seeds(bad)


def test_seed_with_seeds_is_refused(capsys, tmp_path):
    code, _, err = _main(
        capsys, "run", "--method", "sac", "--env", "Hopper-v5", "--out", tmp_path / "r", "--seed", 1, "--seeds", "0,1"
    )
    assert code == 2 and "not both" in err and len(err.strip().splitlines()) == 1 and not (tmp_path / "r").exists()


def test_the_sweep_short_form_takes_seeds_lists_and_set(capsys, monkeypatch, tmp_path):
    from enoto import sweep

    seen = {}
    monkeypatch.setattr(sweep, "run_sweep", lambda spec, out, **k: seen.update(spec=spec) or {"runs": []})
    code, _, _ = _main(
        capsys,
        "sweep",
        "--methods",
        "sac,cql-sac",
        "--datasets",
        "hopper-medium-v5",
        "--seeds",
        "4,7",
        "--set",
        "eval_episodes=2",
        "online.critic_lr=1e-3",
        "--out",
        tmp_path / "s",
    )
    spec = seen["spec"]
    assert code == 0 and spec.seeds == (4, 7)
    assert all(dict(v.overrides) == {"eval_episodes": "2", "online.critic_lr": "1e-3"} for v in spec.variants)
    _main(
        capsys, "sweep", "--methods", "sac", "--datasets", "hopper-medium-v5", "--seeds", "2", "--out", tmp_path / "t"
    )
    assert seen["spec"].seeds == (0, 1)


def _readme_commands():
    """The `enoto …` lines of the command lists of the README and docs/usage.md."""
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    lines = []
    for doc in (root / "README.md", root / "docs" / "usage.md"):
        block = doc.read_text().split("## Command line", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
        for line in block.splitlines():
            if line.startswith("enoto "):
                lines.append(line)
            elif line.startswith(" ") and lines:  # a continued line
                lines[-1] += " " + line.strip()
    return lines


@pytest.mark.parametrize("line", _readme_commands())
def test_the_readmes_command_list_names_real_commands_and_flags(capsys, line):
    words = line.split("#")[0].split()
    if words[1] == "--version":
        assert _main(capsys, "--version")[0] == 0
        return
    from enoto.cli.zoo import ZOO_COMMANDS

    groups = {"data": DATA_COMMANDS, "zoo": ZOO_COMMANDS}
    command = words[1:3] if words[1] in groups else words[1:2]
    assert command[-1] in groups.get(words[1], cli.COMMANDS), line
    code, out, _ = _main(capsys, *command, "--help")
    assert code == 0
    for flag in sorted(set(re.findall(r"--[a-z][a-z0-9-]*", line))):
        assert re.search(rf"{flag}\b", out), (line, flag)


@pytest.mark.parametrize(
    "args, flag, closest",
    [
        (("run", "--method", "sac", "--datset", "x", "--out", "o"), "--datset", "--dataset"),
        (("finetune", "--checkpoint", "c", "--out", "o", "--online-step", "5"), "--online-step", "--online-steps"),
        (("data", "info", "x", "--jsn"), "--jsn", "--json"),
    ],
)
def test_a_misspelled_flag_is_one_short_line_with_the_closest_flag(capsys, args, flag, closest):
    code, _, err = _main(capsys, *args)
    (line,) = err.strip().splitlines()
    assert code == 2 and f"unknown flag {flag}" in line and f"did you mean '{closest}'?" in line and len(line) < 160


def _every_command():
    from enoto.cli.zoo import ZOO_COMMANDS

    groups = {"": {k: f for k, f in cli.COMMANDS.items() if k not in ("data", "zoo")}, "data ": DATA_COMMANDS}
    groups["zoo "] = ZOO_COMMANDS
    return [(f"{prefix}{name}", fn) for prefix, commands in groups.items() for name, fn in commands.items()]


@pytest.mark.parametrize("command, fn", _every_command(), ids=[c for c, _ in _every_command()])
def test_the_flags_read_from_a_signature_are_the_ones_tyro_parses(command, fn):
    """``command_flags`` (the did-you-mean of an unknown flag) names the flags tyro's own parser
    of the command has, no more, no fewer."""
    import warnings

    import tyro

    get_parser = getattr(tyro.extras, "get_parser", None)
    if get_parser is None:
        pytest.skip("this tyro has no get_parser to compare with")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        parser = get_parser(cli._parse_only(fn))
    parsed = {o for action in parser._actions for o in action.option_strings if o.startswith("--") and o != "--help"}
    assert set(cli.command_flags(fn)) == parsed, command

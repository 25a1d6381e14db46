"""A one-switch branch of a long pre-training from one of its checkpoints (docs/results/cpu-claims.md,
"Earlier long runs on Hopper"):

    python benchmarks/long/branch_run.py SRC_RUN CHECKPOINT OUT --offline-steps N [--set KEY=VALUE ...]

writes OUT as the folder of SRC_RUN's run stopped at CHECKPOINT's step: CHECKPOINT as its latest
checkpoint, SRC_RUN's metrics (a resume drops the lines after that step), and SRC_RUN's
config.json with ``offline_steps`` N and each KEY (a loop field, or ``offline.FIELD`` for the
learner) set to VALUE (read as JSON, else as text), and prints the command that continues it:
SRC_RUN's own (its config.json's ``command``) with ``--offline-steps N``, the same ``--set``
items added and ``--out OUT --resume``. That command goes on from the checkpoint's step with
only those settings changed (tests/test_cli.py: a resumed pre-training
computes what the uninterrupted one does). The long runs keep only their latest checkpoint, so
CHECKPOINT is one copied aside while the run passed it. A SRC_RUN of an older format is read as it
was made (enoto/run/migration.py); where enoto's defaults changed since, the printed command needs
those settings as further --set items, which the refused resume names with their stored values."""

import argparse
import dataclasses
import json
import shlex
import shutil
from pathlib import Path

from enoto.agents import learner as learners
from enoto.run import checkpoints, migration
from enoto.run.config import run_config_from_json


def _value(raw: str):
    try:
        return json.loads(raw)
    except json.JSONDecodeError:
        return raw


def continuation(command: list[str], offline_steps: int, items: list[str], out: Path) -> list[str]:
    """The source run's command line (``enoto.cli`` arguments) with --offline-steps N, ``items``
    added to its --set, --out OUT and --resume."""
    args = list(command[1:])
    args[args.index("--offline-steps") + 1] = str(offline_steps)
    args[args.index("--out") + 1] = str(out)
    if "--set" in args:
        end = args.index("--set") + 1
        while end < len(args) and not args[end].startswith("--"):
            end += 1
        args[end:end] = items
    else:
        args += ["--set", *items] if items else []
    return [*args, "--resume"]


def _rebuilt(checkpoint: Path, out: Path, offline: dict) -> None:
    """CHECKPOINT with the branch's learner config stored in it, its state built from that config.
    The long runs' worktrees (3b5a191, 66fe52d) predate f48f92c, which made a resumed run load its
    checkpoints with its own config; before it, resuming took the optimisers (their learning
    rates) from the checkpoint's stored config, so a changed rate must be written there."""
    meta = checkpoints.read_meta(checkpoint)
    config = learners.config_from_dict(meta["config"], source=str(checkpoint), learner=meta.get("learner", "sacn"))
    config = dataclasses.replace(
        config,
        **{
            f.name: offline[f.name]
            for f in dataclasses.fields(config)
            if f.name in offline and offline[f.name] != getattr(config, f.name)
        },
    )
    checkpoints.save(out, checkpoints.load(checkpoint, config=config)[0], config, meta["extra"])


def branch(src: Path, checkpoint: Path, out: Path, offline_steps: int, settings: dict[str, str]) -> int:
    """Write OUT (see the module docstring); returns the checkpoint's step."""
    step = int(checkpoints.read_meta(checkpoint)["extra"]["step"])
    if not 0 < step < offline_steps:
        raise SystemExit(f"branch_run: the checkpoint's step {step} is not below --offline-steps {offline_steps}")
    config = json.loads((src / "config.json").read_text())
    run = migration.run_json(config["run"], migration.run_format(config))  # an older file as it was made
    config = {**config, "format": migration.RUN_FORMAT, "run": run}
    run["offline_steps"] = offline_steps
    for key, raw in settings.items():
        part, _, field = key.rpartition(".")
        target = run[part] if part else run
        if field not in target:
            raise SystemExit(f"branch_run: {key} is not a setting of this run")
        target[field] = _value(raw)
    run_config_from_json(run).validate()
    if out.exists():
        raise SystemExit(f"branch_run: {out} exists")
    (out / "checkpoints").mkdir(parents=True)
    _rebuilt(checkpoint, out / "checkpoints" / "offline_latest.ckpt", run["offline"])
    for name in ("metrics.jsonl", "evaluations.csv"):
        shutil.copy(src / name, out / name)
    (out / "config.json").write_text(json.dumps(config, indent=2))
    return step


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("src", type=Path)
    p.add_argument("checkpoint", type=Path)
    p.add_argument("out", type=Path)
    p.add_argument("--offline-steps", type=int, required=True)
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    a = p.parse_args()
    settings = dict(item.split("=", 1) for item in a.set)
    step = branch(a.src, a.checkpoint, a.out, a.offline_steps, settings)
    command = json.loads((a.src / "config.json").read_text())["command"]
    print(f"# {a.out}: {a.src} at step {step:,}, to {a.offline_steps:,}, changed: {settings or 'nothing'}")
    print(shlex.join(["python", "-m", "enoto.cli", *continuation(command, a.offline_steps, a.set, a.out)]))


if __name__ == "__main__":
    main()

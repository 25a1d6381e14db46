"""A run's output folder, owned in one place: its paths, the "same configuration?" check, the
resume points, and the metrics a resumed phase truncates.

Layout::

    config.json          every setting used (RunConfig), plus versions and the dataset card
    metrics.jsonl        one JSON object a line: kind (train/eval), phase, step, values
    evaluations.csv      the evaluation lines as a table
    checkpoints/         offline_final.ckpt, online_final.ckpt, *_latest.ckpt, offline_step<N>.ckpt
                         (the last evaluations' with keep_offline_checkpoints), online_buffer.npz
                         beside online_latest.ckpt and online_final_buffer.npz beside
                         online_final.ckpt (and *priorities.npz for Balanced Replay)
    curve.png            normalised return against steps, the switch marked
"""

from __future__ import annotations

import csv
import dataclasses
import json
import platform
import shutil
from pathlib import Path
from typing import Any, Iterable

from enoto.errors import EnotoError, write_or_explain, write_text
from enoto.run import checkpoints, migration
from enoto.run.logger import EVAL_CSV_COLUMNS, read_metrics
from enoto.run.methods import RunConfig, run_config_from_json

PHASES = ("offline", "online")
CHECKPOINTS = ("offline_latest", "offline_final", "online_latest", "online_final")
STEP_FIELDS = ("offline_steps", "online_steps")
"""The settings a resumed run may grow (``--resume`` with more steps extends a run)."""


def settings_apart(previous: RunConfig, run: RunConfig, fields: Iterable[str]) -> list[str]:
    """Each of ``fields`` where ``run`` differs from the stored ``previous``, as
    "name=stored (now new)"; a learner (offline, online) by the settings in which it differs, or
    by its type's name when the learners differ."""
    out = []
    for name in fields:
        old, new = getattr(previous, name), getattr(run, name)
        if dataclasses.is_dataclass(old) or dataclasses.is_dataclass(new):
            if type(old) is not type(new):
                out.append(f"{name}={type(old).__name__} (now {type(new).__name__})")
                continue
            out += [
                f"{name}.{f.name}={getattr(old, f.name)!r} (now {getattr(new, f.name)!r})"
                for f in dataclasses.fields(old)
                if getattr(old, f.name) != getattr(new, f.name)
            ]
        else:
            out.append(f"{name}={old!r} (now {new!r})")
    return out


class RunFolder:
    """One run's folder (see the module docstring for its layout)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.config = self.path / "config.json"
        self.metrics = self.path / "metrics.jsonl"
        self.evaluations_csv = self.path / "evaluations.csv"
        self.checkpoints = self.path / "checkpoints"
        self.buffer = self.replay_file("buffer")
        """The online replay's buffer (every learner's replay saves one)."""
        self.curve = self.path / "curve.png"

    def checkpoint(self, name: str) -> Path:
        return self.checkpoints / f"{name}.ckpt"

    def last_checkpoint(self) -> Path:
        """The checkpoint a run folder stands for: its online phase's latest, else its offline
        phase's; within a phase the one at the later step (an extended run stopped before its
        end holds a ``latest`` past its old ``final``), ``final`` at equal steps. Refused with one
        line when it holds none."""
        for phase in ("online", "offline"):
            found = [self.checkpoint(f"{phase}_{at}") for at in ("final", "latest")]
            found = [path for path in found if path.exists()]
            if len(found) == 2:  # only then are steps read (each read is the whole checkpoint)
                return max(found, key=lambda path: int(checkpoints.read_meta(path)["extra"]["step"]))
            if found:
                return found[0]
        raise EnotoError(f"'{self.path}' holds no checkpoint (checkpoints/online_final.ckpt, offline_final.ckpt, ...)")

    def kept_checkpoints(self) -> list[tuple[int, Path]]:
        """The offline checkpoints kept at evaluations (``keep_offline_checkpoints``), by step."""
        found = [
            (int(p.stem[len("offline_step") :]), p)
            for p in self.checkpoints.glob("offline_step*.ckpt")
            if p.stem[len("offline_step") :].isdigit()
        ]
        return sorted(found)

    def keep_checkpoint(self, step: int, keep: int) -> None:
        """``offline_latest`` (just saved at step ``step``'s evaluation) kept as ``offline_step<step>``;
        only the last ``keep`` such copies stay."""
        shutil.copyfile(self.checkpoint("offline_latest"), self.checkpoint(f"offline_step{step}"))
        for _, old in self.kept_checkpoints()[:-keep]:
            old.unlink()

    def replay_file(self, name: str, at: str = "latest") -> Path:
        """Where the online replay's part ``name`` (``Replay.state_dict``'s keys: ``buffer``,
        Balanced Replay's ``priorities``) is saved beside the ``online_<at>`` checkpoint."""
        return self.checkpoints / (f"online_{name}.npz" if at == "latest" else f"online_{at}_{name}.npz")

    def replay_names(self, at: str = "latest") -> list[str]:
        """The parts of the online replay saved beside the ``online_<at>`` checkpoint."""
        prefix = "online_" if at == "latest" else f"online_{at}_"
        names = [
            p.name[len(prefix) : -len(".npz")]
            for p in self.checkpoints.glob(f"{prefix}*.npz")
            if not p.name.endswith(".partial.npz")
        ]
        return sorted(n for n in names if at != "latest" or not n.startswith("final_"))

    def __str__(self) -> str:
        return str(self.path)

    # --- the configuration --------------------------------------------------------------------

    def stored_run(self) -> RunConfig | None:
        """The run config.json describes (an older format's upgraded, :mod:`enoto.run.migration`)."""
        stored = self.stored_json()
        return None if stored is None else run_config_from_json(stored)

    def stored_json(self) -> dict | None:
        """config.json's run in the current format, or None without a config.json."""
        if not self.config.exists():
            return None
        config = json.loads(self.config.read_text())
        return migration.run_json(config["run"], migration.run_format(config))

    def stored_card(self) -> dict | None:
        """config.json's dataset card (the summary of the dataset the run read), or None."""
        if not self.config.exists():
            return None
        return json.loads(self.config.read_text()).get("dataset_card")

    def open(self, run: RunConfig, resume: bool, dataset_card: dict | None, versions: dict[str, str]) -> None:
        """Create the folder and its config.json, or, with ``resume``, check that it holds this
        same run; a folder with files is never overwritten."""
        self.created = None
        if self.path.exists() and any(self.path.iterdir()):
            if not resume and self.config.exists():
                raise EnotoError(
                    f"output folder '{self.path}' already holds files of a run; pass --resume to continue it "
                    "(enoto run, pretrain, finetune), or choose another --out"
                )
            if not resume:
                raise EnotoError(
                    f"output folder '{self.path}' already holds files of no enoto run; choose another --out"
                )
            previous = self.stored_run()
            if previous is None:
                raise EnotoError(f"--resume: '{self.path}' holds no config.json of an enoto run")
            other, grown = self.differences(previous, run)
            if other:
                raise EnotoError(
                    f"--resume: the run in '{self.path}' used other settings "
                    f"({'; '.join(settings_apart(previous, run, other))}); resume with the same command and "
                    "settings (--set KEY=VALUE for a default that changed since; only --offline-steps before "
                    "the switch and --online-steps may grow), or choose another --out"
                )
            if grown:  # a longer run: config.json says what the folder now holds
                stored = json.loads(self.config.read_text())
                write_text(
                    self.config, json.dumps({**stored, "format": migration.RUN_FORMAT, "run": run.to_json()}, indent=2)
                )
            return
        self.created = "folder" if not self.path.exists() else "files"
        self.path.mkdir(parents=True, exist_ok=True)
        config = {
            "format": migration.RUN_FORMAT,
            "run": run.to_json(),
            **versions,
            "python": platform.python_version(),
            "dataset_card": dataset_card,
        }
        write_text(self.config, json.dumps(config, indent=2))

    def discard_if_unstarted(self) -> None:
        """Remove what :meth:`open` and the run's first lines created, when this command created
        the folder (or filled an empty one) and no checkpoint was written: a refused or failed
        command then leaves nothing that blocks its corrected retry."""
        if not getattr(self, "created", None) or (self.checkpoints.exists() and any(self.checkpoints.iterdir())):
            return
        if self.created == "folder":
            shutil.rmtree(self.path, ignore_errors=True)
        else:
            for child in self.path.iterdir():
                shutil.rmtree(child, ignore_errors=True) if child.is_dir() else child.unlink(missing_ok=True)

    def differences(
        self, previous: RunConfig, run: RunConfig, fields: Iterable[str] | None = None
    ) -> tuple[list[str], list[str]]:
        """(fields in which ``run`` differs from the stored ``previous``, step counts that grew):
        a finished or stopped run may be extended, its offline steps only before the switch."""
        names = [f.name for f in dataclasses.fields(RunConfig)] if fields is None else list(fields)
        diff = [k for k in names if getattr(previous, k) != getattr(run, k)]
        started_online = any(self.checkpoint(f"online_{p}").exists() for p in ("latest", "final"))
        grown = [
            k
            for k in diff
            if k in STEP_FIELDS
            and getattr(run, k) > getattr(previous, k)
            and not (k == "offline_steps" and started_online)
        ]
        return [k for k in diff if k not in grown], grown

    def status(self, run: RunConfig, phase: str, same_fields: Iterable[str] | None = None) -> str:
        """ "new", "partial" (resumable, or finished with fewer steps than ``run`` asks) or "done"
        for ``phase``; raises when the folder holds another configuration (compared on
        ``same_fields`` only, when given)."""
        previous = self.stored_run()
        if previous is None:
            return "new"
        other, grown = self.differences(previous, run, same_fields)
        if other:
            raise EnotoError(
                f"'{self.path}' holds a run of another configuration; a label must not mix configurations "
                "(rename the label or choose another --out)"
            )
        return "done" if self.checkpoint(f"{phase}_final").exists() and not grown else "partial"

    # --- resuming -----------------------------------------------------------------------------

    def resume_points(self) -> dict[str, int]:
        """The step of every checkpoint there: where a resumed run picks up."""
        from enoto.run import checkpoints

        return {
            name: int(checkpoints.read_meta(self.checkpoint(name))["extra"]["step"])
            for name in CHECKPOINTS
            if self.checkpoint(name).exists()
        }

    def truncate_metrics(self, points: dict[str, int], run: RunConfig | None = None) -> None:
        """Drop the lines a resumed phase will write again, so that no step is logged twice; with
        ``run``, offline lines count ``total_step`` from its offline step count (which an extended
        run changes)."""
        if not self.metrics.exists():
            return
        limits = {phase: points.get(f"{phase}_final", points.get(f"{phase}_latest", -1)) for phase in PHASES}
        kept = [r for r in read_metrics(self.metrics) if r["step"] <= limits[r["phase"]]]
        for r in kept:
            if run is not None and r["phase"] == "offline" and "total_step" in r:
                r["total_step"] = r["step"] - run.offline_steps
        write_text(self.metrics, "".join(json.dumps(r) + "\n" for r in kept))
        write_or_explain(self.evaluations_csv, lambda tmp: _write_evaluations(tmp, kept))

    # --- reading results ----------------------------------------------------------------------

    def records(self, kind: str | None = None) -> list[dict[str, Any]]:
        if not self.metrics.exists():
            return []
        return [r for r in read_metrics(self.metrics) if kind is None or r.get("kind") == kind]

    def summary(self) -> dict[str, Any]:
        """The last evaluation of each phase."""
        evals = self.records("eval")
        out: dict[str, Any] = {"out": str(self.path)}
        for phase in PHASES:
            last = [r for r in evals if r["phase"] == phase]
            if last:
                out[phase] = {k: last[-1][k] for k in ("step", "return", "normalized_score")}
        return out


def _write_evaluations(path: Path, records: list[dict[str, Any]]) -> None:
    """evaluations.csv from the metrics' records: a header, then one row per evaluation."""
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(EVAL_CSV_COLUMNS)
        for r in records:
            if r["kind"] == "eval":
                writer.writerow([r.get(c) for c in EVAL_CSV_COLUMNS])

"""The zoo: pre-trainings kept for later fine-tuning, each a run folder less its replay, with a card.

Layout of one entry (``ZOO/NAME/``)::

    CARD.md              how it was made (the command, the commit, the dataset's sha256, the
                         offline curve, the machine), written by :func:`add`
    config.json          the run's, its dataset named as it resolves once made (not a local path)
    metrics.jsonl        the pre-training's records
    evaluations.csv
    checkpoints/         offline_final.ckpt, or offline_latest.ckpt while it is unfinished

``zoo:NAME`` names the entry's final checkpoint wherever a checkpoint is taken (``enoto
finetune --checkpoint zoo:NAME``, ``enoto evaluate zoo:NAME``). An unfinished entry holds the
latest checkpoint of a pre-training that goes on later (copy the folder out and ``--resume``).

Where the zoo is: ``$ENOTO_ZOO``, else the ``zoo/`` folder of the checkout enoto runs from
(beside ``src/``), else ``./zoo``. The agents shipped inside the package (``enoto/assets/agents/``,
the demo's) are entries too, listed as ``shipped``; a zoo entry of the same name comes first.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import json
import os
import platform
import shutil
from pathlib import Path
from typing import Any

from enoto.errors import EnotoError
from enoto.run.logger import read_metrics

PREFIX = "zoo:"
KEPT = ("config.json", "metrics.jsonl", "evaluations.csv")
"""A run folder's files an entry keeps, besides one offline checkpoint."""


def root() -> Path:
    """The zoo folder: ``$ENOTO_ZOO``, else the checkout's ``zoo/``, else ``./zoo``."""
    if os.environ.get("ENOTO_ZOO"):
        return Path(os.environ["ENOTO_ZOO"]).expanduser()
    checkout = Path(__file__).resolve().parents[2]
    if (checkout / "pyproject.toml").exists() and (checkout / "zoo").is_dir():
        return checkout / "zoo"
    return Path("zoo")


@dataclasses.dataclass(frozen=True)
class Entry:
    """One pre-training in the zoo."""

    name: str
    path: Path
    method: str
    env_id: str
    dataset: str
    seed: int
    offline_steps: int
    """The steps its pre-training was set to run."""
    step: int
    """The step of its checkpoint (its last evaluation)."""
    score: float | None
    """The normalised score of its last evaluation."""
    finished: bool
    where: str = "zoo"
    """"zoo", or "shipped" (inside the package)."""

    @property
    def checkpoint(self) -> Path:
        return self.path / "checkpoints" / ("offline_final.ckpt" if self.finished else "offline_latest.ckpt")

    def row(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "method": self.method,
            "env_id": self.env_id,
            "dataset": self.dataset,
            "seed": self.seed,
            "step": self.step,
            "offline_steps": self.offline_steps,
            "score": self.score,
            "finished": self.finished,
            "where": self.where,
            "checkpoint": str(self.checkpoint),
        }


def shipped_root() -> Path:
    """The package's own agents (``enoto/assets/agents/``)."""
    return Path(__file__).resolve().parent / "assets" / "agents"


def entry(path: Path, where: str = "zoo") -> Entry:
    """The entry in folder ``path`` (a ``ValueError`` if it is none)."""
    try:
        run = json.loads((path / "config.json").read_text())["run"]
    except (OSError, ValueError, KeyError) as e:
        raise ValueError(f"'{path}' is not a zoo entry (no run folder's config.json: {e})") from None
    evals = (
        [r for r in read_metrics(path / "metrics.jsonl") if r.get("kind") == "eval" and r.get("phase") == "offline"]
        if (path / "metrics.jsonl").exists()
        else []
    )
    finished = (path / "checkpoints" / "offline_final.ckpt").exists()
    step = int(evals[-1]["step"]) if evals else _checkpoint_step(path, finished)
    return Entry(
        name=path.name,
        path=path,
        method=run["method"],
        env_id=run["env_id"],
        dataset=str(run.get("dataset")),
        seed=int(run["seed"]),
        offline_steps=int(run["offline_steps"]),
        step=step,
        score=float(evals[-1]["normalized_score"]) if evals else None,
        finished=finished,
        where=where,
    )


def _checkpoint_step(path: Path, finished: bool) -> int:
    """The step its checkpoint records, for an entry without records (the shipped agents)."""
    from enoto.run import checkpoints

    ckpt = path / "checkpoints" / ("offline_final.ckpt" if finished else "offline_latest.ckpt")
    try:
        return int(checkpoints.read_meta(ckpt)["extra"].get("step", 0))
    except (OSError, KeyError, ValueError, EnotoError):
        return 0


def entries(folder: Path | None = None, shipped: bool = True) -> list[Entry]:
    """Every entry of the zoo by name, then the shipped agents whose names it does not hold."""
    folder = root() if folder is None else folder
    found = [entry(p) for p in sorted(folder.iterdir()) if (p / "config.json").exists()] if folder.is_dir() else []
    names = {e.name for e in found}
    if shipped and shipped_root().is_dir():
        found += [
            entry(p, "shipped")
            for p in sorted(shipped_root().iterdir())
            if (p / "config.json").exists() and p.name not in names
        ]
    return found


def is_name(spec: str | os.PathLike) -> bool:
    return str(spec).startswith(PREFIX)


def resolve(spec: str | os.PathLike) -> Path:
    """``zoo:NAME`` → that entry's final checkpoint (refused with one line while it is unfinished);
    any other ``spec`` is a path and comes back as it is."""
    if not is_name(spec):
        return Path(spec)
    name = str(spec)[len(PREFIX) :]
    folder = root()
    path = folder / name
    if not (path / "config.json").exists() and name and (shipped_root() / name / "config.json").exists():
        path = shipped_root() / name
    if not name or not (path / "config.json").exists():
        known = ", ".join(e.name for e in entries(folder)) or "none"
        raise EnotoError(f"no zoo entry '{name}' in {folder} (entries: {known}; `enoto zoo list` shows them)")
    found = entry(path)
    if not found.finished:
        raise EnotoError(
            f"zoo entry '{name}' is an unfinished pre-training (step {found.step:,} of "
            f"{found.offline_steps:,}); copy {path} out and continue it with `enoto pretrain ... --resume`"
        )
    return found.checkpoint


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def cpu_model() -> str:
    """The CPU's model name, family and model (``/proc/cpuinfo``), for cards and reports."""
    fields: dict[str, str] = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            fields.setdefault(key.strip(), value.strip())
    except OSError:
        return platform.processor() or platform.machine()
    name = fields.get("model name", platform.processor())
    return f"{name} (family {fields.get('cpu family')}, model {fields.get('model')})"


def add(
    run: Path,
    name: str,
    folder: Path | None = None,
    dataset_name: str | None = None,
    make_command: str | None = None,
    force: bool = False,
) -> Entry:
    """Copy pre-training ``run`` (an ``enoto pretrain`` or ``run`` folder) into the zoo as ``name``:
    its config, records and offline checkpoint (the final one, else the latest), never its online
    files or replay, and a card. ``dataset_name``: the name its dataset resolves by once made (default:
    the file's stem, e.g. ``hopper-medium-v5-cpu``), written into the entry's config in place of
    the local path; ``make_command``: the command that makes that dataset, for the card."""
    folder = root() if folder is None else folder
    stored = json.loads((run / "config.json").read_text())
    final, latest = run / "checkpoints" / "offline_final.ckpt", run / "checkpoints" / "offline_latest.ckpt"
    checkpoint = final if final.exists() else latest
    if not checkpoint.exists():
        raise EnotoError(f"'{run}' has no offline checkpoint (checkpoints/offline_final.ckpt or offline_latest.ckpt)")
    out = folder / name
    if out.exists():
        if not force:
            raise EnotoError(f"zoo entry '{name}' exists ({out}); pass --force to replace it")
        shutil.rmtree(out)
    (out / "checkpoints").mkdir(parents=True)
    shutil.copyfile(checkpoint, out / "checkpoints" / checkpoint.name)
    data_path = Path(str(stored["run"].get("dataset")))
    data_sha = sha256(data_path) if data_path.is_file() else _resolved_sha(str(data_path))
    dataset_name = dataset_name or (data_path.stem if data_path.suffix == ".hdf5" else str(data_path))
    stored["run"] = {**stored["run"], "dataset": dataset_name}
    (out / "config.json").write_text(json.dumps(stored, indent=2) + "\n")
    for kept in KEPT[1:]:
        if (run / kept).exists():
            shutil.copyfile(run / kept, out / kept)
    if (out / "metrics.jsonl").exists():  # the pre-training's records only
        records = [r for r in read_metrics(out / "metrics.jsonl") if r.get("phase") == "offline"]
        (out / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    made = entry(out)
    (out / "CARD.md").write_text(card(made, stored, data_path, data_sha, make_command))
    return made


def _resolved_sha(name: str) -> str | None:
    """The sha256 of the file a dataset name resolves to, if it does."""
    from enoto import data

    try:
        return sha256(Path(data.resolve(name)))
    except (EnotoError, OSError, TypeError, ValueError):
        return None


def card(made: Entry, stored: dict, data_path: Path, data_sha: str | None, make_command: str | None) -> str:
    """An entry's CARD.md: what it is, the command in a user's form, provenance, the offline curve."""
    run = stored["run"]
    evals = (
        [r for r in read_metrics(made.path / "metrics.jsonl") if r.get("kind") == "eval"]
        if (made.path / "metrics.jsonl").exists()
        else []
    )
    command = stored.get("command") or []
    sets = command[command.index("--set") + 1 :] if "--set" in command else []
    sets = [a for a in sets if "=" in a and not a.startswith("--")]
    offline = run.get("offline") or {}
    pretrain = (
        f"enoto pretrain --method {run['method']} --dataset {made.dataset} --env {run['env_id']} "
        f"--preset {run['preset']} --seed {run['seed']} --offline-steps {run['offline_steps']} --out RUN"
        + (f" --set {' '.join(sets)}" if sets else "")
    )
    status = "finished" if made.finished else f"unfinished: step {made.step:,} of {made.offline_steps:,}"
    card_data = stored.get("dataset_card") or {}
    lines = [
        f"# {made.name}",
        "",
        f"`{run['method']}`'s offline learner ({offline.get('learner', '?')}, N = {offline.get('num_critics', '?')}, "
        f"hidden {offline.get('hidden_dims', '?')}, {offline.get('compute_dtype', 'float32')}) pre-trained on "
        f"`{made.dataset}` for {made.step:,} gradient steps, seed {made.seed} ({status}).",
        f"`enoto finetune --checkpoint zoo:{made.name} --method M --out DIR` fine-tunes it"
        + ("." if made.finished else " once it has finished."),
        "",
        "- **Made by**:",
        "",
        *(f"      {c}" for c in ([make_command] if make_command else []) + [pretrain]),
        "",
        f"- **Commit**: {stored.get('enoto_commit')} (enoto {stored.get('enoto_version')}, "
        f"JAX {stored.get('jax_version')}, Python {stored.get('python')}).",
        f"- **Dataset**: `{made.dataset}`"
        + (f", sha256 `{data_sha}`" if data_sha else "")
        + (
            f" ({card_data['transitions']:,} transitions, mean normalised return "
            f"{card_data['normalized_return_mean']:.1f})"
            if "transitions" in card_data and "normalized_return_mean" in card_data
            else ""
        )
        + ".",
    ]
    if evals:
        last = evals[-1]
        lines += [
            f"- **Offline score**: {last['normalized_score']:.1f} normalised (return {last['return']:.1f}) at step "
            f"{last['step']:,}, {run['eval_episodes']} deterministic episodes. Every evaluation "
            f"({run['offline_eval_interval']:,} steps apart): "
            + ", ".join(f"{e['normalized_score']:.1f}" for e in evals)
            + "."
        ]
    lines += [
        f"- **Machine**: {cpu_model()}; card written {datetime.date.today().isoformat()}.",
        f"- **Files**: `{made.checkpoint.relative_to(made.path)}` sha256 `{sha256(made.checkpoint)}`; `config.json` is "
        f"the run's, its `dataset` set to `{made.dataset}` (it was `{data_path}`).",
        "",
    ]
    return "\n".join(lines)

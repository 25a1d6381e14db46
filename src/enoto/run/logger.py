"""Metrics: one JSON object a line in ``metrics.jsonl`` (always), a CSV of the evaluations, and
when asked the same scalars as TensorBoard event files (the ``tensorboard`` extra) and a Weights &
Biases run (the ``wandb`` extra). :class:`CallbackLogger` hands each record to a function too."""

from __future__ import annotations

import csv
import datetime
import json
import math
import os
import sys
from pathlib import Path
from typing import Any, Callable

from enoto.errors import EnotoError

EVAL_CSV_COLUMNS = ("phase", "step", "total_step", "return", "normalized_score", "success_rate")
"""evaluations.csv's columns; ``success_rate`` (the share of evaluation episodes that reached the
goal) is filled on the mazes and left empty on tasks without a goal. Files written before it
existed lack the column: a resumed run goes on with its file's own columns
(:func:`csv_columns`), and readers take the columns from the header."""


def csv_columns(path: str | Path, default: tuple[str, ...] = EVAL_CSV_COLUMNS) -> tuple[str, ...]:
    """The columns of the CSV file at ``path``, its header line; ``default`` when it has none."""
    path = Path(path)
    if not path.exists():
        return default
    with open(path, newline="") as f:
        header = next(csv.reader(f), None)
    return tuple(header) if header else default


def require_extras(tensorboard: bool = False, wandb: bool = False) -> None:
    """Refuse, before a run writes anything, a writer whose package is not installed: one line
    naming the extra that installs it."""
    if tensorboard:
        _tensorboard_writer_class()
    if wandb:
        _wandb_module()


def _tensorboard_writer_class():
    try:
        from tensorboardX import SummaryWriter
    except ImportError:
        raise EnotoError(
            "--tensorboard needs the tensorboard extra: pip install 'enoto[tensorboard]' "
            "(view the logs with: tensorboard --logdir OUT/tensorboard)"
        ) from None
    return SummaryWriter


def _wandb_module():
    try:
        import wandb
    except ImportError:
        raise EnotoError("--wandb needs the wandb extra: pip install 'enoto[wandb]'") from None
    return wandb


def _open_tensorboard(out_dir: Path):
    """An event-file writer in ``out_dir/tensorboard``, with one line on stderr saying how to view it."""
    writer = _tensorboard_writer_class()(str(out_dir / "tensorboard"))
    print(
        f"enoto: TensorBoard logs in {out_dir / 'tensorboard'}; view them with: tensorboard --logdir "
        f"{out_dir / 'tensorboard'} (pip install tensorboard)",
        file=sys.stderr,
        flush=True,
    )
    return writer


WANDB_SECTIONS = ("eval", "episode", "offline", "online")
"""The scalars' sections (:func:`scalars`); W&B draws each against ``total_step``."""


WANDB_ID_FILE = "wandb-run-id"
"""The W&B run id of a run folder, so that ``--resume`` goes on in the same W&B run."""


def wandb_run_id(out_dir: Path, resume: bool) -> str:
    """The folder's W&B run id: the one it recorded when resuming, else a new one (recorded)."""
    import uuid

    path = out_dir / WANDB_ID_FILE
    if resume and path.exists():
        return path.read_text().strip()
    run_id = uuid.uuid4().hex[:16]
    path.write_text(run_id + "\n")
    return run_id


def _open_wandb(out_dir: Path, config: dict[str, Any] | None, resume: bool = False):
    """A W&B run named after ``out_dir``, with the run's configuration; its files go to
    ``out_dir`` unless ``WANDB_DIR`` says where, its project is ``WANDB_PROJECT`` or ``enoto``
    (``WANDB_MODE=offline`` keeps it on disk for ``wandb sync``). Several runs may be open at
    once (``--seeds``). A resumed folder goes on in the W&B run it opened (its id in
    :data:`WANDB_ID_FILE`, ``resume="allow"``)."""
    wandb = _wandb_module()
    try:
        run = wandb.init(
            project=os.environ.get("WANDB_PROJECT") or "enoto",
            name=str(out_dir),
            config=config or {},
            dir=None if os.environ.get("WANDB_DIR") else str(out_dir),
            reinit="create_new",
            id=wandb_run_id(out_dir, resume),
            resume="allow",
        )
    except wandb.errors.Error as e:  # no API key, a refused login
        first = (str(e).strip().splitlines() or [""])[0]
        raise EnotoError(
            f"--wandb: W&B refused the run ({e.__class__.__name__}: {first}); run `wandb login`, "
            "or set WANDB_MODE=offline to keep it on disk"
        ) from None
    run.define_metric("total_step")
    for section in WANDB_SECTIONS:
        run.define_metric(f"{section}/*", step_metric="total_step")
    return run


def scalars(kind: str, phase: str, record: dict[str, Any]) -> dict[str, float]:
    """A record's numbers as the TensorBoard and W&B writers show them: ``eval/<key>`` for an
    evaluation, ``episode/<key>`` for a finished exploration episode, ``<phase>/<key>`` for
    training; steps, flags, text and non-finite values left out."""
    prefix = kind if kind in ("eval", "episode") else phase
    return {
        f"{prefix}/{k}": v
        for k, v in record.items()
        if isinstance(v, (int, float))
        and not isinstance(v, bool)
        and math.isfinite(v)
        and k not in ("step", "total_step")
    }


def record_head(kind: str, phase: str, step: int, total_step: int | None = None) -> dict[str, Any]:
    """The fields every record starts with: ``kind``, ``phase``, ``step`` and, when known, ``total_step``."""
    head = {"kind": kind, "phase": phase, "step": int(step)}
    if total_step is not None:
        head["total_step"] = int(total_step)
    return head


class MetricsLogger:
    """Each record carries ``kind`` ("train", "eval", or "episode": one finished online
    exploration episode's ``return``, ``length`` and ``terminated``), ``phase`` ("offline"/"online"), ``step``
    and ``time``, the wall-clock time it was written (ISO 8601, UTC, seconds). ``config`` (the
    run's configuration) goes to the W&B run."""

    def __init__(
        self,
        out_dir: str | Path,
        tensorboard: bool = False,
        append: bool = False,
        wandb: bool = False,
        config: dict[str, Any] | None = None,
    ):
        require_extras(tensorboard, wandb)
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        mode = "a" if append else "w"
        self._jsonl = open(self.out_dir / "metrics.jsonl", mode)
        csv_path = self.out_dir / "evaluations.csv"
        self._csv_columns = csv_columns(csv_path) if append else EVAL_CSV_COLUMNS
        new_csv = not (append and csv_path.exists() and csv_path.stat().st_size)
        self._csv_file = open(csv_path, mode, newline="")
        self._csv = csv.writer(self._csv_file)
        if new_csv:
            self._csv.writerow(self._csv_columns)
        self._tb = _open_tensorboard(self.out_dir) if tensorboard else None
        self._wandb = _open_wandb(self.out_dir, config, resume=append) if wandb else None

    def log(self, kind: str, phase: str, step: int, values: dict[str, Any], total_step: int | None = None) -> None:
        record = {**record_head(kind, phase, step, total_step), **{k: _jsonable(v) for k, v in values.items()}}
        record["time"] = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
        self._jsonl.write(json.dumps(record) + "\n")
        self._jsonl.flush()
        if kind == "eval":
            self._csv.writerow([record.get(c) for c in self._csv_columns])
            self._csv_file.flush()
        shown = scalars(kind, phase, record) if self._tb is not None or self._wandb is not None else {}
        x = total_step if total_step is not None else step
        if self._tb is not None:
            for tag, v in shown.items():
                self._tb.add_scalar(tag, v, x)
        if self._wandb is not None:
            self._wandb.log({**shown, "total_step": x})

    def close(self) -> None:
        self._jsonl.close()
        self._csv_file.close()
        if self._tb is not None:
            self._tb.close()
        if self._wandb is not None:
            self._wandb.finish()


class CallbackLogger:
    """A logger that hands each record to ``callback`` (a dict: ``kind``, ``phase``, ``step``,
    ``total_step`` and the values logged, as plain Python numbers) after ``inner`` (a
    :class:`MetricsLogger`, or None for no files) has written it: the loops' one writing point."""

    def __init__(self, callback: Callable[[dict[str, Any]], Any], inner: MetricsLogger | None = None):
        self.callback, self.inner = callback, inner
        self.stop_requested = False
        """Whether the callback returned ``False`` (Stable-Baselines3's convention): the loop
        ends its phase after the step in flight."""

    def log(self, kind: str, phase: str, step: int, values: dict[str, Any], total_step: int | None = None) -> None:
        if self.inner is not None:
            self.inner.log(kind, phase, step, values, total_step=total_step)
        values = {k: v.item() if hasattr(v, "item") else v for k, v in values.items()}
        if self.callback({**record_head(kind, phase, step, total_step), **values}) is False:
            self.stop_requested = True

    def close(self) -> None:
        if self.inner is not None:
            self.inner.close()


def _jsonable(v: Any) -> Any:
    if hasattr(v, "item"):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return v


def read_metrics(path: str | Path) -> list[dict[str, Any]]:
    """The records of a metrics.jsonl. A last line cut short (the disk filled, or the process was
    killed, while it was written) is left out: a resume writes that step again."""
    with open(path) as f:
        lines = [line for line in f if line.strip()]
    records = []
    for i, line in enumerate(lines):
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            if i < len(lines) - 1 or line.endswith("\n"):
                raise EnotoError(f"{path}, line {i + 1}: not a JSON record; the file is damaged") from None
    return records

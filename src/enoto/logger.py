"""Metrics: one JSON object a line in ``metrics.jsonl`` (always), a CSV of the evaluations, and
TensorBoard event files when asked (needs the ``tensorboard`` extra)."""

from __future__ import annotations

import csv
import datetime
import json
import math
from pathlib import Path
from typing import Any

from enoto.errors import EnotoError


EVAL_CSV_COLUMNS = ("phase", "step", "total_step", "return", "normalized_score")


class MetricsLogger:
    """Each record carries ``kind`` ("train" or "eval"), ``phase`` ("offline"/"online"), ``step``
    and ``time``, the wall-clock time it was written (ISO 8601, UTC, seconds)."""

    def __init__(self, out_dir: str | Path, tensorboard: bool = False, append: bool = False):
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        mode = "a" if append else "w"
        self._jsonl = open(self.out_dir / "metrics.jsonl", mode)
        csv_path = self.out_dir / "evaluations.csv"
        new_csv = not (append and csv_path.exists())
        self._csv_file = open(csv_path, mode, newline="")
        self._csv = csv.writer(self._csv_file)
        if new_csv:
            self._csv.writerow(EVAL_CSV_COLUMNS)
        self._tb = None
        if tensorboard:
            try:
                from tensorboardX import SummaryWriter
            except ImportError:
                raise EnotoError("--tensorboard needs the tensorboard extra: pip install 'enoto[tensorboard]'") from None
            self._tb = SummaryWriter(str(self.out_dir / "tensorboard"))

    def log(self, kind: str, phase: str, step: int, values: dict[str, Any], total_step: int | None = None) -> None:
        record = {"kind": kind, "phase": phase, "step": int(step)}
        if total_step is not None:
            record["total_step"] = int(total_step)
        record.update({k: _jsonable(v) for k, v in values.items()})
        record["time"] = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
        self._jsonl.write(json.dumps(record) + "\n")
        self._jsonl.flush()
        if kind == "eval":
            self._csv.writerow([record.get(c) for c in EVAL_CSV_COLUMNS])
            self._csv_file.flush()
        if self._tb is not None:
            prefix = "eval" if kind == "eval" else phase
            for k, v in record.items():
                if isinstance(v, (int, float)) and not isinstance(v, bool) and k not in ("step", "total_step"):
                    self._tb.add_scalar(f"{prefix}/{k}", v, total_step if total_step is not None else step)

    def close(self) -> None:
        self._jsonl.close()
        self._csv_file.close()
        if self._tb is not None:
            self._tb.close()


def _jsonable(v: Any) -> Any:
    if hasattr(v, "item"):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return v


def read_metrics(path: str | Path) -> list[dict[str, Any]]:
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]

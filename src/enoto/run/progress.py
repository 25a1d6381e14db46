"""A phase's progress: a tqdm bar on a terminal, one line per log interval and evaluation in a
log file, or nothing; steps per second and the time left, compilation left out."""

from __future__ import annotations

import sys
import time
from typing import Protocol, Sequence

import numpy as np
from tqdm.auto import tqdm


class _Shown(Protocol):
    """What a phase's context says of its progress (``PhaseContext.progress``)."""

    progress: bool | str


class Progress:
    """A phase's progress, as the context's ``progress`` asks: True draws a tqdm bar on a terminal
    (losses and the last score together) and prints lines elsewhere; "lines" prints one line per
    log interval and per evaluation (phase, step, losses, score, steps/s, time left), readable in
    a log file; False prints nothing. The first seed's values stand for a vmapped group's."""

    def __init__(self, phase: str, ctxs: Sequence[_Shown], total: int, initial: int, unit: str):
        mode = ctxs[0].progress
        self.lines = mode == "lines" or (mode is True and not sys.stderr.isatty())
        self.phase, self.total, self.unit, self.seeds = phase, total, unit, len(ctxs)
        self.shown: dict[str, str]
        self.rate, self.step, self.shown = Rate(initial), initial, {}
        desc = phase if len(ctxs) == 1 else f"{phase} ×{len(ctxs)} seeds"
        self.bar = tqdm(
            total=total,
            initial=initial,
            desc=desc,
            unit=unit,
            disable=mode is not True or self.lines,
            dynamic_ncols=True,
        )
        self.started = False
        """Whether the first chunk or step is done: its time is mostly XLA compiling, which the rate
        (and the time left) leaves out."""
        if initial < total:
            self.bar.set_postfix_str("compiling…")
            if self.lines:
                first = "updates wait" if unit == "upd" else "steps wait"
                print(
                    f"{desc}: compiling (the first {first} for XLA; later runs of these sizes read the "
                    "compilation cache)",
                    file=sys.stderr,
                    flush=True,
                )

    def update(self, n: int) -> None:
        self.step += n
        self.bar.update(n)
        if not self.started:
            self.started, self.rate = True, Rate(self.step)  # steps/s and time left after compilation

    def restart(self) -> None:
        """Time the rate (and the time left) from this step: the online loop's first update has
        just compiled, and the steps before it collected without updating, at another pace."""
        self.rate = Rate(self.step)

    def train(self, record: dict) -> None:
        shown = {"critic": record.get("critic_loss"), "actor": record.get("actor_loss"), "q": record.get("dataset_q")}
        self.shown.update({k: f"{v:.3g}" for k, v in shown.items() if v is not None})
        self._show()

    def evaluated(self, result: dict) -> None:
        self.shown["score"] = fmt(result["normalized_score"])
        self._show(evaluation=True)

    def _show(self, evaluation: bool = False) -> None:
        if not self.lines:
            self.bar.set_postfix(self.shown)
            return
        rate = self.rate.rate(self.step)
        left = (self.total - self.step) / rate if rate > 0 else float("nan")
        seeds = f" ×{self.seeds} seeds" if self.seeds > 1 else ""
        values = " ".join(f"{k} {self.shown[k]}" for k in ("critic", "actor", "q", "score") if k in self.shown)
        speed = f"{rate:.1f} {self.unit}/s" if rate > 0 else f"- {self.unit}/s"  # nothing timed past compiling yet
        print(
            f"{self.phase}{seeds} {'eval' if evaluation else 'step'} {self.step}/{self.total} | {values} | "
            f"{speed} | {duration(left)} left",
            file=sys.stderr,
            flush=True,
        )

    def close(self) -> None:
        self.bar.close()


def duration(seconds: float) -> str:
    if not np.isfinite(seconds):
        return "?"
    minutes = int(round(seconds / 60))
    return f"{minutes // 60}h{minutes % 60:02d}m" if minutes >= 60 else f"{minutes}m" if minutes else f"{int(seconds)}s"


class Rate:
    """Steps per second since the loop (re)started."""

    def __init__(self, step: int):
        self.t0, self.step0 = time.perf_counter(), step

    def rate(self, step: int) -> float:
        return (step - self.step0) / max(time.perf_counter() - self.t0, 1e-9)


def fmt(score: float | None) -> str:
    return "n/a" if score is None else f"{score:.1f}"

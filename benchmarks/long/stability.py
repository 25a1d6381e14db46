"""A pre-training's stability over the last part of its steps (docs/results/cpu-claims.md,
"Plans fixed before their runs"): the level L (the mean of the evaluations there) and the largest
fall F (max over i < j of score_i − score_j), and whether it holds (F ≤ 0.25 L and L ≥ half the
dataset's mean normalised return, at every seed of a group).

    python benchmarks/long/stability.py RUN [RUN ...] [--last 0.2] [--steps 50000] [--fall 0.25] [--level 0.5]

A RUN is a pre-training's folder (its metrics.jsonl's offline evaluations and config.json's
dataset card); ``--steps`` reads the evaluations up to that step (a longer run judged at S).
"""

import argparse
import json
from pathlib import Path

from enoto.run.logger import read_metrics


def stability(run: Path, last: float, steps: int | None) -> dict:
    evals = [
        (r["step"], r["normalized_score"])
        for r in read_metrics(run / "metrics.jsonl")
        if r["kind"] == "eval" and r["phase"] == "offline"
    ]
    end = steps or max(s for s, _ in evals)
    window = [v for s, v in evals if end * (1 - last) <= s <= end]
    level = sum(window) / len(window)
    fall = max([window[i] - window[j] for i in range(len(window)) for j in range(i + 1, len(window))] or [0.0])
    card = json.loads((run / "config.json").read_text()).get("dataset_card") or {}
    return {
        "run": str(run),
        "end": end,
        "reached": max(s for s, _ in evals),
        "window": window,
        "level": level,
        "fall": max(fall, 0.0),
        "data": card.get("normalized_return_mean"),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", type=Path, nargs="+")
    p.add_argument("--last", type=float, default=0.2)
    p.add_argument("--steps", type=int, default=None)
    p.add_argument("--fall", type=float, default=0.25)
    p.add_argument("--level", type=float, default=0.5)
    a = p.parse_args()
    print("| run | evaluations in the last part | level L | largest fall F | F / L | data | holds |")
    print("|---|---|---|---|---|---|---|")
    verdicts = []
    for run in a.runs:
        r = stability(run, a.last, a.steps)
        if r["reached"] < r["end"]:
            print(f"| {run} | reached {r['reached']:,} of {r['end']:,} | | | | | not yet |")
            verdicts.append(None)
            continue
        holds = r["fall"] <= a.fall * r["level"] and (r["data"] is None or r["level"] >= a.level * r["data"])
        verdicts.append(holds)
        data = "—" if r["data"] is None else f"{r['data']:.1f}"
        print(
            f"| {run} | {', '.join(f'{v:.1f}' for v in r['window'])} | {r['level']:.1f} | {r['fall']:.1f} "
            f"| {r['fall'] / r['level']:.2f} | {data} | {'yes' if holds else 'no'} |"
        )
    done = [v for v in verdicts if v is not None]
    print(
        "\nholds at every seed: "
        + (
            "yes"
            if done and all(done) and len(done) == len(verdicts)
            else "no"
            if done and not all(done)
            else "not yet"
        )
    )


if __name__ == "__main__":
    main()

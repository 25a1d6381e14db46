"""The drop after the switch beside the offline phase's own swing, at two resolutions
(docs/results/cpu-claims.md, "Controls").

    python benchmarks/long/drop_controls.py FINETUNE_DIR CONTROL_DIR [--learning-starts 1000] [--resolutions 1000,5000]

FINETUNE_DIR holds ``seed<s>/`` fine-tunings of one pre-trained agent (``switch_drop.py``'s
variant folder); CONTROL_DIR the same seeds' offline continuations of that agent
(``offline_control.py``). Online step t of a fine-tuning has made t − learning_starts updates,
matched with the continuation's evaluation after as many updates. At each resolution R (the
reference code's evaluation interval, 1,000, and the paper figures', 5,000) only the evaluations at
multiples of R count. Per seed: the switch score S (the fine-tuning's step-0 evaluation, the
same agent and episodes as the continuation's start), the lowest score L after the first update,
the fall S − L; the table gives each side's mean ± std over seeds and the paired difference of
the falls with its 95 % t interval.
"""

import argparse
import json
import math
import statistics
from pathlib import Path

from scipy import stats

from enoto.run.logger import read_metrics


def curve(seed_dir: Path, phase: str) -> dict[int, float]:
    return {
        r["step"]: r["normalized_score"]
        for r in read_metrics(seed_dir / "metrics.jsonl")
        if r["kind"] == "eval" and r["phase"] == phase
    }


def falls(ft: dict[int, float], control: dict[int, float], start: int, learning_starts: int, resolution: int) -> tuple:
    """(switch score, fine-tuning's lowest, continuation's lowest) over the online steps t after the
    first update at multiples of ``resolution``, the continuation read after t − learning_starts
    updates from its checkpoint's step ``start``."""
    steps = [t for t in ft if t > learning_starts and t % resolution == 0 and start + t - learning_starts in control]
    if not steps:
        return ft[0], float("nan"), float("nan")
    return ft[0], min(ft[t] for t in steps), min(control[start + t - learning_starts] for t in steps)


def continuation_start(seed_dir: Path) -> int:
    """The step the continuation went on from: its first evaluation less its evaluation interval."""
    interval = json.loads((seed_dir / "config.json").read_text())["run"]["offline_eval_interval"]
    return min(curve(seed_dir, "offline")) - interval


def paired_interval(xs: list[float], level: float = 0.95) -> tuple[float, float, float]:
    m, sd = statistics.mean(xs), statistics.stdev(xs)
    half = stats.t.ppf(0.5 + level / 2, len(xs) - 1) * sd / math.sqrt(len(xs))
    return m, m - half, m + half


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("finetune", type=Path)
    p.add_argument("control", type=Path)
    p.add_argument("--learning-starts", type=int, default=1000)
    p.add_argument("--resolutions", default="1000,5000")
    a = p.parse_args()
    seeds = sorted(int(d.name[4:]) for d in a.finetune.glob("seed*") if (a.control / d.name / "metrics.jsonl").exists())
    print(f"seeds: {seeds}\n")
    print(
        "| resolution | switch score | fine-tuning: lowest after the first update | fall | offline continuation: "
        "lowest over as many updates | fall | fall, fine-tuning − continuation (paired, 95 %) |"
    )
    print("|---|---|---|---|---|---|---|")
    for resolution in (int(r) for r in a.resolutions.split(",")):
        rows = [
            falls(
                curve(a.finetune / f"seed{s}", "online"),
                curve(a.control / f"seed{s}", "offline"),
                continuation_start(a.control / f"seed{s}"),
                a.learning_starts,
                resolution,
            )
            for s in seeds
        ]
        sw, lf, lc = zip(*rows)
        ff, fc = [s - x for s, x in zip(sw, lf)], [s - x for s, x in zip(sw, lc)]
        ms = lambda xs: f"{statistics.mean(xs):.1f} ± {statistics.stdev(xs):.1f}"  # noqa: E731
        d = paired_interval([x - y for x, y in zip(ff, fc)])
        print(
            f"| every {resolution:,} steps | {ms(sw)} | {ms(lf)} | {ms(ff)} | {ms(lc)} | {ms(fc)} "
            f"| {d[0]:+.1f} [{d[1]:+.1f}, {d[2]:+.1f}] |"
        )
        print(
            f"|  per seed (fine-tuning / continuation lowest) | | {', '.join(f'{x:.1f}' for x in lf)} | | "
            f"{', '.join(f'{x:.1f}' for x in lc)} | | |"
        )


if __name__ == "__main__":
    main()

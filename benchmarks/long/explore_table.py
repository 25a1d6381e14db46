"""The exploration test's tables (docs/results/cpu-claims.md, "Online exploration"): per variant of
``switch_drop.py``'s output, the exploration episodes that end before the first update, each seed's
mean score over a window of evaluations with the difference against a baseline variant (Welch's
95 % interval), and SUNRISE's weights early and late.

    python benchmarks/long/explore_table.py ROOT [--baseline exploration=none] [--window 1500:5000] [--before 1000]
"""

from __future__ import annotations

import argparse
import math
import statistics
from pathlib import Path

from scipy import stats

from enoto.run.logger import read_metrics


def seeds_of(variant: Path) -> list[Path]:
    return sorted(variant.glob("seed*"), key=lambda p: int(p.name[4:]))


def early_episodes(seed_dir: Path, before: int) -> list[float]:
    """The returns of the exploration episodes that ended at or before step ``before``."""
    return [
        r["return"] for r in read_metrics(seed_dir / "metrics.jsonl") if r["kind"] == "episode" and r["step"] <= before
    ]


def reached(seed_dir: Path, step: int) -> bool:
    return (seed_dir / "metrics.jsonl").exists() and any(
        r["kind"] == "eval" and r["phase"] == "online" and r["step"] >= step
        for r in read_metrics(seed_dir / "metrics.jsonl")
    )


def window_mean(seed_dir: Path, lo: int, hi: int) -> float:
    scores = [
        r["normalized_score"]
        for r in read_metrics(seed_dir / "metrics.jsonl")
        if r["kind"] == "eval" and r["phase"] == "online" and lo <= r["step"] <= hi
    ]
    return statistics.mean(scores)


def weights(seed_dir: Path) -> list[dict]:
    """The train records that carry SUNRISE's weight statistics, in step order."""
    return [r for r in read_metrics(seed_dir / "metrics.jsonl") if r["kind"] == "train" and "sunrise_weight_std" in r]


def welch_interval(a: list[float], b: list[float], level: float = 0.95) -> tuple[float, float, float]:
    """mean(a) − mean(b) and its Welch interval (Welch–Satterthwaite degrees of freedom)."""
    va, vb = statistics.variance(a) / len(a), statistics.variance(b) / len(b)
    diff, se = statistics.mean(a) - statistics.mean(b), math.sqrt(va + vb)
    df = (va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1)) if va + vb > 0 else 1.0
    half = stats.t.ppf(0.5 + level / 2, df) * se
    return diff, diff - half, diff + half


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("root", type=Path)
    p.add_argument("--baseline", default="exploration=none")
    p.add_argument("--window", default="1500:5000", help="LO:HI, the online steps whose evaluations are averaged")
    p.add_argument("--before", type=int, default=1000, help="the last step before the first update")
    a = p.parse_args()
    lo, hi = (int(x) for x in a.window.split(":"))
    variants = [
        d for d in sorted(a.root.iterdir()) if d.is_dir() and seeds_of(d) and all(reached(s, hi) for s in seeds_of(d))
    ]  # every seed evaluated at the window's end
    means = {v.name: [window_mean(s, lo, hi) for s in seeds_of(v)] for v in variants}
    print(
        f"| variant | seeds | episodes ended by step {a.before:,} | their returns: median | share ≤ 50 "
        f"| mean score, {lo:,}–{hi:,} (mean ± std over seeds) | difference against {a.baseline} (Welch 95 %) |"
    )
    print("|---|---|---|---|---|---|---|")
    for v in variants:
        returns = [x for s in seeds_of(v) for x in early_episodes(s, a.before)]
        m = means[v.name]
        diff = (
            "" if v.name == a.baseline else "{:+.1f} [{:+.1f}, {:+.1f}]".format(*welch_interval(m, means[a.baseline]))
        )
        share = sum(x <= 50 for x in returns) / len(returns) if returns else float("nan")
        print(
            f"| {v.name} | {len(m)} | {len(returns)} | {statistics.median(returns) if returns else float('nan'):.0f} "
            f"| {share:.2f} | {statistics.mean(m):.1f} ± {statistics.stdev(m):.1f} | {diff} |"
        )
    print("\nEach seed's mean score over the window:")
    for v in variants:
        print(f"- {v.name}: {', '.join(f'{x:.1f}' for x in means[v.name])}")
    print("\n| variant | SUNRISE weight: first logged updates (mean / std / share < 0.6) | last logged updates |")
    print("|---|---|---|")
    for v in variants:
        rows = [weights(s) for s in seeds_of(v)]
        if not all(rows):
            continue

        def cell(k):
            return " / ".join(
                f"{statistics.mean(r[k][key] for r in rows):.3f}"  # noqa: E731
                for key in ("sunrise_weight", "sunrise_weight_std", "sunrise_weight_low")
            )

        print(f"| {v.name} | {cell(0)} (step {rows[0][0]['step']:,}) | {cell(-1)} (step {rows[0][-1]['step']:,}) |")


if __name__ == "__main__":
    main()

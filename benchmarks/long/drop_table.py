"""The table of switch_drop.py's runs: per variant, each seed's scores after the online updates
start, their lowest and mean, and the variant's mean against the baseline's with Welch's t.

    python benchmarks/long/drop_table.py ROOT [--baseline cqln-sacn] [--after 1000]
"""

import argparse
import csv
import math
import statistics
from pathlib import Path


def seed_scores(folder: Path, after: int) -> dict[int, list[float]]:
    """seed -> its normalised scores at the evaluations after step ``after`` (updates start there)."""
    out = {}
    for seed_dir in sorted(folder.glob("seed*"), key=lambda p: int(p.name[4:])):
        with open(seed_dir / "evaluations.csv") as f:
            out[int(seed_dir.name[4:])] = [
                float(r["normalized_score"]) for r in csv.DictReader(f) if int(r["step"]) > after
            ]
    return out


def _variance(xs: list[float]) -> float:
    return statistics.variance(xs) if len(xs) > 1 else 0.0


def welch_t(a: list[float], b: list[float]) -> float:
    se = math.sqrt(_variance(a) / len(a) + _variance(b) / len(b))
    return (statistics.mean(a) - statistics.mean(b)) / se if se > 0 else float("nan")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("root", type=Path)
    p.add_argument("--baseline", default="cqln-sacn")
    p.add_argument("--after", type=int, default=1000, help="the step the online updates start after")
    a = p.parse_args()
    variants = {d.name: seed_scores(d, a.after) for d in sorted(a.root.iterdir()) if d.is_dir()}
    variants = {k: v for k, v in variants.items() if v and all(v.values())}
    base = [statistics.mean(s) for s in variants[a.baseline].values()]
    print(
        f"| variant | seeds | each seed's mean after step {a.after} | mean ± std | lowest (mean over seeds) "
        f"| Welch t against {a.baseline} |\n|---|---|---|---|---|---|"
    )
    for name, seeds in variants.items():
        means = [statistics.mean(s) for s in seeds.values()]
        m, sd = statistics.mean(means), math.sqrt(_variance(means))
        low = statistics.mean(min(s) for s in seeds.values())
        t = "" if name == a.baseline else f"{welch_t(means, base):+.2f}"
        print(
            f"| {name} | {len(seeds)} | {', '.join(f'{x:.1f}' for x in means)} | {m:.1f} ± {sd:.1f} | {low:.1f} | {t} |"
        )


if __name__ == "__main__":
    main()

"""The peer fine-tuning beside enoto's, seed by seed (docs/results/cpu-claims.md, "Controls"):
d3rlpy's ``peer_finetune.py finetune`` outputs against ``switch_drop.py``'s folder of the same
weights at the same settings.

    python benchmarks/long/peer_table.py PEER_DIR ENOTO_VARIANT_DIR [--window 2000:5000] [--learning-starts 1000]

PEER_DIR holds ``d3rlpy-seed<s>.jsonl``; ENOTO_VARIANT_DIR ``seed<s>/``. Prints the mean ± std over
the seeds both sides ran at each evaluation step, each side's lowest score after the first update
and mean over the window per seed, and the differences (enoto − d3rlpy) with Welch's 95 % interval.
"""

import argparse
import json
import statistics
from pathlib import Path

from drop_controls import curve
from explore_table import welch_interval


def peer_curve(path: Path) -> dict[int, float]:
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return {r["step"]: r["normalized_score"] for r in rows if "step" in r}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("peer", type=Path)
    p.add_argument("enoto", type=Path)
    p.add_argument("--window", default="2000:5000")
    p.add_argument("--learning-starts", type=int, default=1000)
    a = p.parse_args()
    lo, hi = (int(x) for x in a.window.split(":"))
    seeds = sorted(
        int(f.stem.split("seed")[1])
        for f in a.peer.glob("d3rlpy-seed*.jsonl")
        if (a.enoto / f"seed{f.stem.split('seed')[1]}" / "metrics.jsonl").exists()
    )
    sides = {
        "d3rlpy 2.8.1": [peer_curve(a.peer / f"d3rlpy-seed{s}.jsonl") for s in seeds],
        "enoto": [curve(a.enoto / f"seed{s}", "online") for s in seeds],
    }
    steps = sorted(set.intersection(*(set(c) for curves in sides.values() for c in curves)))
    print(f"seeds {seeds}\n\n| side | " + " | ".join(f"{s:,}" for s in steps) + " |")
    print("|---|" + "---|" * len(steps))
    for name, curves in sides.items():
        cells = [
            f"{statistics.mean(c[s] for c in curves):.1f} ± {statistics.pstdev(c[s] for c in curves):.1f}"
            for s in steps
        ]
        print(f"| {name} | " + " | ".join(cells) + " |")
    lows = {n: [min(v for s, v in c.items() if s > a.learning_starts) for c in cs] for n, cs in sides.items()}
    means = {n: [statistics.mean(v for s, v in c.items() if lo <= s <= hi) for c in cs] for n, cs in sides.items()}
    print()
    for n in sides:
        print(
            f"- {n}: lowest after the first update {', '.join(f'{x:.1f}' for x in lows[n])}; "
            f"mean over {lo:,}–{hi:,} {', '.join(f'{x:.1f}' for x in means[n])}"
        )
    if len(seeds) > 1:
        for label, values in (("lowest", lows), (f"mean over {lo:,}–{hi:,}", means)):
            d = welch_interval(values["enoto"], values["d3rlpy 2.8.1"])
            print(f"- {label}, enoto − d3rlpy: {d[0]:+.1f} [{d[1]:+.1f}, {d[2]:+.1f}] (Welch 95 %)")


if __name__ == "__main__":
    main()

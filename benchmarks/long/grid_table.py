"""Fine-tuning from the long runs' pre-trainings (docs/results/cpu-claims.md, "Earlier long runs on
Hopper"): per method and seed, the pre-training's last offline score, the lowest online score in
the first 5,000 steps, the final score and the mean of the last five evaluations, as Markdown rows;
and one figure of the online curves.

    python benchmarks/long/grid_table.py [--root docs/results/cpu-long/records]
        [--figure docs/results/cpu-long/grid-curves.png]
"""

from __future__ import annotations

import argparse
import csv
import statistics
from pathlib import Path

METHODS = {
    "cql-sac": "CQL→SAC (N = 2)",
    "cql-cql": "CQL→CQL (N = 2)",
    "cqln-sacn": "CQL-N→SAC-N (N = 10, MinQ)",
    "enoto-cql": "ENOTO (N = 10)",
}
"""Stage 2's methods, in the report's order."""


def pretraining(root: Path, method: str, seed: int) -> Path:
    """The run folder whose ``offline_final.ckpt`` the method fine-tuned (benchmarks/long/queue-jobs.sh)."""
    return root / ("cql2-bfloat16" if method in ("cql-sac", "cql-cql") else "cql10-bfloat16") / f"seed{seed}"


def scores(folder: Path, phase: str) -> list[tuple[int, float]]:
    path = folder / "evaluations.csv"
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return [(int(r["step"]), float(r["normalized_score"])) for r in csv.DictReader(f) if r["phase"] == phase]


def row(root: Path, method: str, seed: int) -> dict | None:
    online = [(step, s) for step, s in scores(root / "grid" / method / f"seed{seed}", "online") if step > 0]
    offline = scores(pretraining(root, method, seed), "offline")
    if not online or not offline:
        return None
    early = [s for step, s in online if step <= 5000]
    return {
        "method": method,
        "seed": seed,
        "offline": offline[-1][1],
        "offline_step": offline[-1][0],
        "lowest_early": min(early) if early else None,
        "last_step": online[-1][0],
        "final": online[-1][1],
        "last5": statistics.mean(s for _, s in online[-5:]),
        "curve": online,
    }


def _fmt(x: float | None) -> str:
    return "—" if x is None else f"{x:.1f}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--root", type=Path, default=Path(__file__).resolve().parents[2] / "docs" / "results" / "cpu-long" / "records"
    )
    p.add_argument("--figure", type=Path, default=None)
    a = p.parse_args()
    rows = [r for m in METHODS for s in (0, 1, 2) if (r := row(a.root, m, s)) is not None]
    print("| method | seed | offline (step) | lowest online, steps ≤ 5,000 | final (step) | mean of last 5 |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {METHODS[r['method']]} | {r['seed']} | {_fmt(r['offline'])} ({r['offline_step']:,}) | "
            f"{_fmt(r['lowest_early'])} | {_fmt(r['final'])} ({r['last_step']:,}) | {_fmt(r['last5'])} |"
        )
    for r in rows:
        print(f"{r['method']} seed {r['seed']}: " + ", ".join(f"{s:.1f}" for _, s in r["curve"]))
    if a.figure and rows:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(8, 4.5))
        for i, method in enumerate(METHODS):
            for r in (r for r in rows if r["method"] == method):
                steps = [0] + [step for step, _ in r["curve"]]
                values = [r["offline"]] + [s for _, s in r["curve"]]
                ax.plot(
                    steps,
                    values,
                    color=f"C{i}",
                    alpha=0.9,
                    marker=".",
                    label=f"{METHODS[method]}" + (f", seed {r['seed']}" if len(rows) > len(METHODS) else ""),
                )
        ax.set_xlabel("online environment steps (0: the pre-training's last offline evaluation)")
        ax.set_ylabel("normalised score (10 episodes)")
        ax.set_title("hopper-medium-v5 (cpu data), fine-tuned from 60,000-step pre-trainings")
        ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.0, 0.5))
        fig.tight_layout()
        a.figure.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(a.figure, dpi=110)
        print(a.figure)


if __name__ == "__main__":
    main()

"""The long runs' curves (docs/results/cpu-claims.md, "Earlier long runs on Hopper") from their
output folders, or from their records kept in the repository (docs/results/cpu-long/records):
    python benchmarks/long/plot_long.py [--root docs/results/cpu-long/records] [--seed 0]
        [--out docs/results/cpu-long/cql-seed0-curves.png]
Prints the table rows (normalised score at each evaluation) it draws."""

import argparse
import csv
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

HOPPER_REF = (-20.272305, 3234.3)  # D4RL's random and expert returns (enoto.envs)
CURVES = {  # label -> (kind, path under the root; benchmarks/long/queue-jobs.sh's layout)
    "CQL-10 enoto float32": ("csv", "cql10-float32/seed{seed}/evaluations.csv"),
    "CQL-10 enoto bfloat16": ("csv", "cql10-bfloat16/seed{seed}/evaluations.csv"),
    "CQL-10 d3rlpy 2.8.1": ("jsonl", "peer/cql10/seed{seed}.jsonl"),
    "CQL-2 enoto bfloat16": ("csv", "cql2-bfloat16/seed{seed}/evaluations.csv"),
    "CQL-10 sum enoto bfloat16": ("csv", "cql10sum-bfloat16/seed{seed}/evaluations.csv"),
}


def read(kind: str, path: Path) -> list[tuple[int, float]]:
    """(gradient step, normalised score) of each offline evaluation."""
    if not path.exists():
        return []
    if kind == "csv":
        with open(path) as f:
            return [
                (int(r["step"]), float(r["normalized_score"])) for r in csv.DictReader(f) if r["phase"] == "offline"
            ]
    low, high = HOPPER_REF
    return [
        (r["step"], 100 * (r["return"] - low) / (high - low)) for r in map(json.loads, path.read_text().splitlines())
    ]


EARLIER = Path(__file__).resolve().parents[2] / "docs" / "results" / "cpu-long" / "intel-2026-12-15-stage1.csv"
"""Seed 0's scores of 2026-12-13..15 on an Intel Xeon (family 6, model 167), to one decimal as
printed when they ran: their run folders were lost with the home directory, these numbers are all that is left."""


def earlier() -> dict[str, list[tuple[int, float]]]:
    out: dict[str, list[tuple[int, float]]] = {}
    with open(EARLIER) as f:
        for r in csv.DictReader(f):
            out.setdefault(r["run"], []).append((int(r["step"]), float(r["normalized_score"])))
    return out


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument(
        "--root", type=Path, default=Path(__file__).resolve().parents[2] / "docs" / "results" / "cpu-long" / "records"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("docs/results/cpu-long/cql-seed0-curves.png"))
    p.add_argument("--machine", default="AMD EPYC", help="the machine of the runs under --root, for the legend")
    p.add_argument("--earlier", action="store_true", help="also draw seed 0's 2026-12-15 Intel numbers, dashed")
    a = p.parse_args()
    fig, ax = plt.subplots(figsize=(9, 4.2))
    old = earlier() if a.earlier else {}
    for i, (label, (kind, rel)) in enumerate(CURVES.items()):
        points = read(kind, a.root / rel.format(seed=a.seed))
        if points:
            ax.plot(
                [s for s, _ in points],
                [v for _, v in points],
                marker="o",
                ms=3,
                color=f"C{i}",
                label=f"{label}, {a.machine}",
            )
            print(f"| {label} | " + " | ".join(f"{v:.1f}" for _, v in points) + f" |  (to {points[-1][0]:,})")
        if label in old:
            ax.plot(
                [s for s, _ in old[label]],
                [v for _, v in old[label]],
                ls="--",
                lw=1,
                color=f"C{i}",
                alpha=0.6,
                label=f"{label}, Intel Xeon (2026-12-15)",
            )
    ax.axhline(29.2, color="gray", ls=":", lw=1, label="dataset mean (29.2)")
    ax.axhline(19.5, color="gray", ls="--", lw=1, label="2/3 of it (19.5)")
    ax.set_xlabel("offline: gradient steps")
    ax.set_ylabel("normalised return")
    ax.set_title(f"CQL on the cpu hopper-medium-v5 data, seed {a.seed}, 10 episodes per evaluation")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out, dpi=120, bbox_inches="tight")
    print(a.out)


if __name__ == "__main__":
    main()

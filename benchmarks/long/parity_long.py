"""The long parity: enoto's CQL-10 in float32 and in bfloat16 against d3rlpy 2.8.1's CQL-10,
per evaluation, from the long runs' folders (benchmarks/long/queue-jobs.sh, queue-peer.sh) or their
records in the repository (benchmarks/long/archive.sh):

    python benchmarks/long/parity_long.py [--root docs/results/cpu-long/records]
        [--steps 40000] [--out docs/results/cpu-long/parity-long.png]

The criterion, for each enoto dtype against d3rlpy, over the seeds both sides have
reached: at each evaluation from the first one where either side's mean exceeds 15, enoto's mean
is no lower than d3rlpy's by more than max(3, d3rlpy's population std over seeds, as
docs/benchmarks.md's parity criterion defines it); and the same for each seed's mean over the
evaluations of the second half, (steps/2, steps]. Prints a markdown table per dtype (std "–"
for one seed, where the margin is 3) and each seed's curve read as a few numbers (its first
evaluation above 15, its peak, its means; :data:`SUMMARIES`) with Welch's t, then every seed's
score at each evaluation, and draws each
side's mean ± std over its own seeds with each seed's curve."""

import argparse
import statistics
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from plot_long import CURVES, read  # noqa: E402  (the same layout and score reading)

PEER = "CQL-10 d3rlpy 2.8.1"
ARMS = ("CQL-10 enoto float32", "CQL-10 enoto bfloat16")
SEEDS = (0, 1, 2)


def curves(root: Path, label: str, steps: int) -> dict[int, dict[int, float]]:
    """seed -> {evaluation step -> normalised score} up to ``steps``, for the seeds that have any."""
    kind, rel = CURVES[label]
    out = {}
    for seed in SEEDS:
        points = {s: v for s, v in read(kind, root / rel.format(seed=seed)) if 0 < s <= steps}
        if points:
            out[seed] = points
    return out


def _mean_std(values: list[float]) -> tuple[float, float]:
    """Mean and population std (0 for one value)."""
    return statistics.mean(values), statistics.pstdev(values)


def _fmt(values: list[float], spec: str = ".1f") -> str:
    m, sd = _mean_std(values)
    return f"{m:{spec}} ± {sd:{spec}}" if len(values) > 1 else f"{m:{spec}} ± –"


def _finished(runs: dict[int, dict[int, float]], steps: int) -> list[dict[int, float]]:
    """The curves of the seeds that reached ``steps`` (a seed still running is left out)."""
    return [c for c in runs.values() if max(c) >= steps]


def _holds(ours: float, peer: float, peer_std: float) -> bool:
    return ours >= peer - max(3.0, peer_std)


def criterion(arm: dict[int, dict[int, float]], peer: dict[int, dict[int, float]], steps: int) -> list[str]:
    """The markdown rows: one per evaluation both sides reached with a common seed, then the
    second half's mean where every common seed has all its evaluations."""
    rows, started = [], False
    evaluations = sorted({s for c in peer.values() for s in c} & {s for c in arm.values() for s in c})
    for step in evaluations:
        seeds = [k for k in SEEDS if step in arm.get(k, {}) and step in peer.get(k, {})]
        if not seeds:
            continue
        ours, theirs = [arm[k][step] for k in seeds], [peer[k][step] for k in seeds]
        (m, _), (pm, psd) = _mean_std(ours), _mean_std(theirs)
        started = started or m > 15 or pm > 15
        verdict = ("**holds**" if _holds(m, pm, psd) else "**fails**") if started else "(before either exceeds 15)"
        rows.append(f"| {step:,} | {len(seeds)} | {_fmt(ours)} | {_fmt(theirs)} | {verdict} |")
    half = [s for s in evaluations if s > steps / 2]
    complete = [k for k in SEEDS if half and all(s in arm.get(k, {}) and s in peer.get(k, {}) for s in half)]
    if half and half[-1] == steps and complete:
        ours = [statistics.mean(arm[k][s] for s in half) for k in complete]
        theirs = [statistics.mean(peer[k][s] for s in half) for k in complete]
        (m, _), (pm, psd) = _mean_std(ours), _mean_std(theirs)
        verdict = "**holds**" if _holds(m, pm, psd) else "**fails**"
        rows.append(
            f"| mean over ({steps // 2:,}, {steps:,}] | {len(complete)} | {_fmt(ours)} | {_fmt(theirs)} | {verdict} |"
        )
    else:
        rows.append(f"| mean over ({steps // 2:,}, {steps:,}] | 0 | | | not reached by a common seed |")
    return rows


SUMMARIES = (  # (name, format, what it reads from one seed's curve {step -> score} up to the run's steps)
    ("first evaluation above 15", ",.0f", lambda c, steps: next((s for s in sorted(c) if c[s] > 15), float("nan"))),
    ("peak", ".1f", lambda c, steps: max(c.values())),
    ("step of the peak", ",.0f", lambda c, steps: max(c, key=c.get)),
    ("mean over all evaluations", ".1f", lambda c, steps: statistics.mean(c.values())),
    ("mean over the second half", ".1f", lambda c, steps: statistics.mean(v for s, v in c.items() if s > steps / 2)),
)
"""Each seed's curve read as a few numbers, which do not hinge on when a seed takes off (the
per-evaluation criterion compares seeds at one step, where one seed may be at its peak and another
already fallen)."""


def _welch(a: list[float], b: list[float]) -> float:
    """Welch's t of mean(a) − mean(b), with sample variances; nan below two values a side."""
    if len(a) < 2 or len(b) < 2:
        return float("nan")
    se = (statistics.variance(a) / len(a) + statistics.variance(b) / len(b)) ** 0.5
    return (statistics.mean(a) - statistics.mean(b)) / se if se else float("nan")


def summaries(arm: dict[int, dict[int, float]], peer: dict[int, dict[int, float]], steps: int) -> list[str]:
    """The markdown rows of :data:`SUMMARIES` over the seeds that reached ``steps``, on each side:
    mean ± population std and Welch's t of enoto − d3rlpy (a seed that never passes 15 is left out
    of the first row)."""
    ours, theirs = _finished(arm, steps), _finished(peer, steps)
    rows = []
    for name, spec, f in SUMMARIES:
        a = [v for v in (f(c, steps) for c in ours) if v == v]
        b = [v for v in (f(c, steps) for c in theirs) if v == v]
        cell = lambda vs: _fmt(vs, spec) + f" ({len(vs)})" if vs else "–"  # noqa: E731
        rows.append(f"| {name} | {cell(a)} | {cell(b)} | {_welch(a, b):.1f} |")
    return rows


def per_seed(runs: dict[str, dict[int, dict[int, float]]]) -> list[str]:
    """The markdown table of every seed's score at each evaluation, one row per side (label ->
    :func:`curves`) and seed."""
    evaluations = sorted({s for by_seed in runs.values() for c in by_seed.values() for s in c})
    rows = [
        "| seed | side | " + " | ".join(f"{s / 1000:g}k" for s in evaluations) + " |",
        "|---|---|" + "---|" * len(evaluations),
    ]
    for seed in SEEDS:
        for label, by_seed in runs.items():
            if seed in by_seed:
                cells = [f"{by_seed[seed][s]:.1f}" if s in by_seed[seed] else "" for s in evaluations]
                rows.append(f"| {seed} | {label.removeprefix('CQL-10 ')} | " + " | ".join(cells) + " |")
    return rows


def draw(root: Path, steps: int, out: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
    peer = curves(root, PEER, steps)
    for ax, label in zip(axes, ARMS):
        for i, (name, runs) in enumerate(((label, curves(root, label, steps)), (PEER, peer))):
            color = f"C{i}"
            for seed, points in runs.items():
                ax.plot(list(points), list(points.values()), color=color, lw=0.8, alpha=0.35)
            done = _finished(runs, steps)  # a seed still running: its thin line only
            common = sorted(set.intersection(*(set(p) for p in done))) if done else []
            if common:
                stats = [_mean_std([p[s] for p in done]) for s in common]
                ax.plot(
                    common,
                    [m for m, _ in stats],
                    color=color,
                    marker="o",
                    ms=3,
                    label=f"{name}: mean of {len(done)} seed(s) to {steps:,}",
                )
                ax.fill_between(
                    common, [m - sd for m, sd in stats], [m + sd for m, sd in stats], color=color, alpha=0.15
                )
        ax.axhline(29.2, color="gray", ls=":", lw=1, label="dataset mean (29.2)")
        ax.set_title(f"{label.removeprefix('CQL-10 ')} against d3rlpy")
        ax.set_xlabel("offline: gradient steps")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("normalised return (10 episodes)")
    fig.suptitle("CQL-10 on the cpu hopper-medium-v5 data: mean ± std over seeds, thin lines each seed")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120, bbox_inches="tight")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--root", type=Path, default=Path(__file__).resolve().parents[2] / "docs" / "results" / "cpu-long" / "records"
    )
    p.add_argument("--steps", type=int, default=40_000)
    p.add_argument("--out", type=Path, default=Path("docs/results/cpu-long/parity-long.png"))
    a = p.parse_args()
    peer = curves(a.root, PEER, a.steps)
    runs = {label: curves(a.root, label, a.steps) for label in ARMS}
    for label, arm in runs.items():
        reached = ", ".join(f"seed {k} to {max(c):,}" for k, c in arm.items()) or "none"
        print(
            f"\n**{label}** ({reached}) against **{PEER}** "
            f"({', '.join(f'seed {k} to {max(c):,}' for k, c in peer.items()) or 'none'})\n"
        )
        print("| step | seeds | enoto | d3rlpy | criterion |\n|---|---|---|---|---|")
        print("\n".join(criterion(arm, peer, a.steps)))
        print(f"\nEach seed's curve to {a.steps:,} as numbers (mean ± std over seeds (how many); Welch's t):\n")
        print("| per seed | enoto | d3rlpy | t |\n|---|---|---|---|")
        print("\n".join(summaries(arm, peer, a.steps)))
    print("\nEach seed's normalised score at each evaluation:\n")
    print("\n".join(per_seed({**runs, PEER: peer})))
    draw(a.root, a.steps, a.out)
    print(f"\n{a.out}")


if __name__ == "__main__":
    main()

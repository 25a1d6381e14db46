"""The paper's claims about the switch, one verdict each, by the rule docs/results/cpu-claims.md
fixed before the runs ("The verdicts at five seeds").

    python benchmarks/long/claims_table.py RECORDS --controls cql10=DIR cql2=DIR \
        [--labels ENOTO:cql10,CQLN-SACN:cql10,CQL-SAC:cql2,CQL-CQL:cql2] [--online-steps 30000]

RECORDS holds ``LABEL/seed<s>/`` fine-tunings (the grid's runs of one task, as
``docs/results/cpu-claims/records/claims-<task>/`` keeps them); each ``--controls`` folder holds
``seed<s>/`` offline continuations of that pre-training family (``offline_control.py --seed S``),
which ``--labels`` names per label. Prints per label the switch score, the fall and its control,
the online mean and the final score (IQM with its 95 % stratified-bootstrap interval), then the
claims × verdicts table.

Statistics per run: the fall (the step-0 score less the lowest evaluation after the first update
within the first 5,000 online steps, every 1,000, beside the continuation's fall over as many
updates), the online mean (the mean score over the evaluations at 1,000, 2,000, …, 30,000) and the
final score. δ = 10 % of the mean switch score of the first label's runs.
"""

from __future__ import annotations

import argparse
import math
import statistics
from pathlib import Path

from drop_controls import continuation_start, curve, falls, paired_interval

from enoto.views.aggregates import iqm_interval, probability_of_improvement_interval

Z = 1.96 + 0.84
"""z of a two-sided 5 % test plus z of power 0.8."""


def drop_present(diff: tuple[float, float, float], delta: float) -> str:
    """Claim 'drops at the switch' from the paired difference of falls (mean, low, high)."""
    mean, low, high = diff
    if low > 0 and mean > delta:
        return "holds"
    if high < delta:
        return "not reproduced"
    return "not decided"


def no_drop(diff: tuple[float, float, float], delta: float) -> str:
    """Claim 'does not drop' from the paired difference of falls (mean, low, high)."""
    _, low, high = diff
    if high < delta:
        return "holds"
    if low > delta:
        return "not reproduced"
    return "not decided"


def better(p: tuple[float, float, float]) -> str:
    """Claim 'X is above Y' from P(X > Y) and its interval."""
    _, low, high = p
    if low > 0.5:
        return "holds"
    if high < 0.5:
        return "not reproduced"
    return "not decided"


def seeds_needed_paired(xs: list[float], bound: float) -> float:
    """Seeds for a paired test at power 0.8 to tell the mean of ``xs`` from ``bound``."""
    d = abs(statistics.mean(xs) - bound)
    return math.inf if d == 0 else (Z * statistics.stdev(xs) / d) ** 2


def seeds_needed_welch(x: list[float], y: list[float]) -> float:
    """Seeds a side for a two-sample test at power 0.8 to tell the two means apart."""
    d = abs(statistics.mean(x) - statistics.mean(y))
    s = math.sqrt((statistics.variance(x) + statistics.variance(y)) / 2)
    return math.inf if d == 0 else 2 * (Z * s / d) ** 2


def run_stats(seed_dir: Path, control_dir: Path, online_steps: int, learning_starts: int = 1000) -> dict:
    ft = curve(seed_dir, "online")
    switch, lowest, lowest_control = falls(
        {t: v for t, v in ft.items() if t <= 5000},
        curve(control_dir, "offline"),
        continuation_start(control_dir),
        learning_starts,
        1000,
    )
    evals = [ft[t] for t in range(1000, online_steps + 1, 1000)]
    return {
        "switch": switch,
        "fall": switch - lowest,
        "control_fall": switch - lowest_control,
        "online_mean": statistics.mean(evals),
        "final": ft[online_steps],
    }


def _fmt(interval) -> str:
    return f"{interval[0]:.1f} [{interval[1]:.1f}, {interval[2]:.1f}]"


def _p(interval) -> str:
    return f"{interval[0]:.2f} [{interval[1]:.2f}, {interval[2]:.2f}]"


def _n(n: float) -> str:
    return "∞" if math.isinf(n) else f"{math.ceil(n)}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("records", type=Path)
    p.add_argument("--controls", nargs="+", required=True, help="FAMILY=DIR, e.g. cql10=DIR cql2=DIR")
    p.add_argument("--labels", default="ENOTO:cql10,CQLN-SACN:cql10,CQL-SAC:cql2,CQL-CQL:cql2")
    p.add_argument("--online-steps", type=int, default=30000)
    p.add_argument(
        "--pairs",
        default="",
        help="A>B,...: P(A > B) for these pairs of labels too, each judged on the online mean as claim 3",
    )
    a = p.parse_args()
    controls = dict(c.split("=", 1) for c in a.controls)
    labels = dict(x.split(":") for x in a.labels.split(","))
    stats: dict[str, list[dict]] = {}
    for label, family in labels.items():
        seeds = sorted(int(d.name[4:]) for d in (a.records / label).glob("seed*"))
        stats[label] = [
            run_stats(a.records / label / f"seed{s}", Path(controls[family]) / f"seed{s}", a.online_steps)
            for s in seeds
        ]
    first = next(iter(labels))
    delta = 0.1 * statistics.mean(r["switch"] for r in stats[first])
    print(f"seeds a label: {', '.join(f'{k} {len(v)}' for k, v in stats.items())}; δ = {delta:.2f}\n")
    print(
        "| label | switch | fall | its offline continuation's | fall − continuation's (paired, 95 %) "
        "| online mean, IQM [95 %] | final, IQM [95 %] |"
    )
    print("|---|---|---|---|---|---|---|")
    diffs = {}
    for label, rows in stats.items():
        ms = lambda k: f"{statistics.mean(r[k] for r in rows):.1f} ± {statistics.stdev(r[k] for r in rows):.1f}"  # noqa: E731
        diffs[label] = [r["fall"] - r["control_fall"] for r in rows]
        print(
            f"| {label} | {ms('switch')} | {ms('fall')} | {ms('control_fall')} | {_fmt(paired_interval(diffs[label]))} "
            f"| {_fmt(iqm_interval([[r['online_mean'] for r in rows]]))} "
            f"| {_fmt(iqm_interval([[r['final'] for r in rows]]))} |"
        )
    col = lambda label, k: [r[k] for r in stats[label]]  # noqa: E731
    print("\n| claim | statistic | estimate [95 %] | verdict | seeds a side power 0.8 would need |")
    print("|---|---|---|---|---|")
    for label, claim, rule in (
        ("CQL-SAC", "CQL→SAC drops at the switch", drop_present),
        ("CQLN-SACN", "CQL-N→SAC-N does not drop", no_drop),
    ):
        if label not in stats:
            continue
        d = paired_interval(diffs[label])
        verdict = rule(d, delta)
        bound = 0.0 if (rule is drop_present and d[1] <= 0) else delta
        need = "" if verdict != "not decided" else _n(seeds_needed_paired(diffs[label], bound))
        print(
            f"| {claim} | fall − continuation's fall (paired t) "
            f"| {d[0]:+.1f} [{d[1]:+.1f}, {d[2]:+.1f}] | {verdict} | {need} |"
        )
    pairs = [(first, other) for other in ("CQLN-SACN", "CQL-SAC", "CQL-CQL") if other in stats]
    for above, below in pairs + parse_pairs(a.pairs):
        for key, judged in (("online_mean", True), ("final", False)):
            pi = probability_of_improvement_interval([col(above, key)], [col(below, key)])
            verdict = better(pi) if judged else "(beside)"
            need = _n(seeds_needed_welch(col(above, key), col(below, key))) if verdict == "not decided" else ""
            name = f"{above} above {below}" if judged else ""
            print(f"| {name} | P({above} > {below}), {key.replace('_', ' ')} | {_p(pi)} | {verdict} | {need} |")


def parse_pairs(text: str) -> list[tuple[str, str]]:
    """``A>B,C>D`` as [(A, B), (C, D)]; blank for none."""
    pairs = [tuple(x.split(">")) for x in text.split(",") if x.strip()]
    if any(len(p) != 2 or not all(p) for p in pairs):
        raise SystemExit(f"--pairs '{text}': expected A>B,C>D")
    return [(a.strip(), b.strip()) for a, b in pairs]


if __name__ == "__main__":
    main()

"""The README's results figure, drawn from docs/results/cpu-claims/records/ (no run needed).

    python benchmarks/long/headline_figure.py [--records DIR] [--out FILE.png]

Left: the shipped CQL-N agent fine-tuned by `enoto-cql` (online seeds 0-9, `explore/exploration=none`)
against the same agent's offline training continued from the same checkpoint (seeds 0-4,
`offline-control/`), both against gradient updates since the switch (online updates start after
1,000 environment steps, so online step t has made t - 1,000 of them). Right: SAC-10 (MinQ)
fine-tuning the same weights in enoto and in d3rlpy 2.8.1 (seeds 0-4, `peer-control/`), against
online steps. Lines are means over seeds, bands one standard deviation.
"""

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from drop_controls import continuation_start, curve  # noqa: E402  (the records' readers, shared)
from peer_table import peer_curve  # noqa: E402

LEARNING_STARTS = 1000
"""Online steps before the first update in the runs the records hold."""


def band(ax, curves: list[dict[int, float]], shift: int, label: str, color: str) -> None:
    steps = sorted(set.intersection(*(set(c) for c in curves)))
    steps = [s for s in steps if s - shift >= 0]
    values = np.array([[c[s] for s in steps] for c in curves])
    x = np.array(steps) - shift
    mean, std = values.mean(0), values.std(0)
    ax.plot(x, mean, color=color, label=f"{label} ({len(curves)} seeds)")
    ax.fill_between(x, mean - std, mean + std, color=color, alpha=0.2)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--records", type=Path, default=Path("docs/results/cpu-claims/records"))
    p.add_argument("--out", type=Path, default=Path("docs/results/cpu-claims/headline.png"))
    a = p.parse_args()
    r = a.records
    online = [curve(d, "online") for d in sorted((r / "explore/exploration=none").glob("seed*"))]
    control = sorted((r / "offline-control").glob("seed*"))
    offline = [curve(d, "offline") for d in control]
    (start,) = {continuation_start(d) for d in control}  # the shipped agent's step, where both start
    enoto_peer = [curve(d, "online") for d in sorted((r / "peer-control/enoto").glob("seed*"))]
    d3rlpy = [peer_curve(f) for f in sorted((r / "peer-control").glob("d3rlpy-seed*.jsonl"))]

    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    band(left, online, LEARNING_STARTS, "fine-tuned online (enoto-cql)", "tab:red")
    band(left, offline, start, "offline training continued", "tab:blue")
    left.set_xlabel("gradient updates since the switch")
    left.set_ylabel("normalised return")
    left.set_title("the shipped CQL-10 agent (Hopper-v5, cpu data)")
    band(right, enoto_peer, 0, "enoto", "tab:red")
    band(right, d3rlpy, 0, "d3rlpy 2.8.1", "tab:green")
    right.axvline(LEARNING_STARTS, color="grey", lw=0.8, ls=":")
    right.set_xlabel("online environment steps (updates from 1,000)")
    right.set_title("SAC-10 (MinQ) fine-tuning the same weights")
    for ax in (left, right):
        ax.legend(loc="lower right", fontsize=8)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(a.out, dpi=110)
    print(a.out)


if __name__ == "__main__":
    main()

"""The switch score of pre-trainings over more episodes, beside their 10-episode figure, and the
scores of the checkpoints kept around it (``keep_offline_checkpoints``): is the switch taken at
a peak of the offline curve? (docs/results/cpu-claims.md, "Controls").

    python benchmarks/long/switch_scores.py RUN [RUN ...] [--episodes 50] [--json OUT.jsonl]

For each RUN (a pre-training's folder), every ``checkpoints/offline_step<N>.ckpt`` and
``offline_final.ckpt`` is evaluated over ``--episodes`` deterministic episodes on the run's
evaluation seeds (its 10-episode evaluation's episodes are the first ten of them); prints one
table row per run: the 10-episode score at each kept step, the ``--episodes`` one, and where the
final one ranks among them.
"""

import argparse
import json
from pathlib import Path

from enoto.api import Agent
from enoto.run.folder import RunFolder


def run_scores(run: Path, episodes: int) -> dict:
    folder = RunFolder(run)
    ten = {r["step"]: r["normalized_score"] for r in folder.records("eval") if r["phase"] == "offline"}
    kept = folder.kept_checkpoints()
    final = folder.checkpoint("offline_final")
    points = kept or [(max(ten), final)]  # the kept ones end with the final step's
    more = {s: Agent.load(p).evaluate(episodes)["normalized_score"] for s, p in points}
    last = max(more)
    rank = 1 + sum(v > more[last] for v in more.values())
    return {
        "run": str(run),
        "episodes": episodes,
        "steps": sorted(more),
        "ten": [ten.get(s) for s in sorted(more)],
        "more": [more[s] for s in sorted(more)],
        "final_rank": rank,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", type=Path, nargs="+")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args()
    rows = [run_scores(r, a.episodes) for r in a.runs]
    print(f"| run | steps | 10-episode scores | {a.episodes}-episode scores | rank of the last among them |")
    print("|---|---|---|---|---|")
    for r in rows:
        fmt = lambda xs: ", ".join("—" if x is None else f"{x:.1f}" for x in xs)  # noqa: E731
        print(
            f"| {r['run']} | {', '.join(f'{s:,}' for s in r['steps'])} | {fmt(r['ten'])} | {fmt(r['more'])} "
            f"| {r['final_rank']} of {len(r['steps'])} |"
        )
    if a.json:
        a.json.write_text("".join(json.dumps(r) + "\n" for r in rows))


if __name__ == "__main__":
    main()

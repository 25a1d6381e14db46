"""Learning-curve plots from ``metrics.jsonl``."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from enoto.logger import read_metrics  # noqa: E402


def plot_run(out_dir: str | Path, path: str | Path | None = None) -> Path:
    """Normalised return (raw return when the task has no reference) against steps: offline
    gradient steps to the left of 0, online environment steps to the right, the switch marked."""
    out_dir = Path(out_dir)
    records = [r for r in read_metrics(out_dir / "metrics.jsonl") if r.get("kind") == "eval"]
    use_score = all(r.get("normalized_score") is not None for r in records) and records
    key = "normalized_score" if use_score else "return"
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    last_offline = None
    for phase, color in (("offline", "tab:blue"), ("online", "tab:orange")):
        pts = sorted((r.get("total_step", r["step"]), r[key]) for r in records if r["phase"] == phase)
        if phase == "offline" and pts:
            last_offline = pts[-1]
        elif last_offline is not None and pts and pts[0][0] > 0:
            pts = [(0, last_offline[1]), *pts]  # the online phase starts from the pre-trained policy
        if pts:
            xs, ys = zip(*pts)
            ax.plot(xs, ys, marker="o", ms=3, color=color, label=f"{phase} ({'gradient' if phase == 'offline' else 'environment'} steps)")
    if any(r["phase"] == "offline" for r in records):
        ax.axvline(0, color="k", ls="--", lw=1)
        ax.annotate("offline → online", xy=(0, 1), xycoords=("data", "axes fraction"), xytext=(4, -12),
                    textcoords="offset points", fontsize=8)
    ax.set_xlabel("steps (offline < 0 ≤ online)")
    ax.set_ylabel("normalised return" if use_score else "return")
    ax.set_title(out_dir.name)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    path = Path(path) if path else out_dir / "curve.png"
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_returns_histogram(dataset, path: str | Path, env_id: str | None = None) -> Path:
    """Histogram of the dataset's episode returns (normalised when the task has a reference)."""
    from enoto.envs import normalized_score, reference_scores

    returns = dataset.episode_returns
    ref = reference_scores(env_id, dataset.metadata) if env_id else None
    if ref is not None:
        returns = [normalized_score(env_id, float(r), dataset.metadata) for r in returns]
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=110)
    ax.hist(returns, bins=40, color="tab:blue", alpha=0.85)
    ax.set_xlabel(f"episode return (normalised, {ref[2]} reference)" if ref else "episode return")
    ax.set_ylabel("episodes")
    ax.set_title(f"{Path(dataset.source).name}: {dataset.num_episodes} episodes, {len(dataset)} transitions", fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)

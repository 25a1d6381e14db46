"""Learning-curve plots from ``metrics.jsonl``."""

from __future__ import annotations

import functools
import os
from pathlib import Path
from typing import Any, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from enoto.run.folder import RunFolder  # noqa: E402
from enoto.views.aggregates import (  # noqa: E402
    iqm_interval,
    mean_interval,
    performance_profile_interval,
    probability_of_improvement_interval,
)
from enoto.views.style import legend_outside  # noqa: E402


def plot_run(out_dir: str | Path, path: str | Path | None = None) -> Path:
    """Normalised return (raw return when the task has no reference; the success rate in % on a
    maze) against steps: offline gradient steps to the left of 0, online environment steps to the
    right, the switch marked; the legend outside the axes."""
    out_dir = Path(out_dir)
    records = RunFolder(out_dir).records("eval")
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
            ax.plot(
                xs,
                ys,
                marker="o",
                ms=3,
                color=color,
                label=f"{phase} ({'gradient' if phase == 'offline' else 'environment'} steps)",
            )
    if any(r["phase"] == "offline" for r in records):
        ax.axvline(0, color="k", ls="--", lw=1)
        ax.annotate(
            "offline → online",
            xy=(0, 1),
            xycoords=("data", "axes fraction"),
            xytext=(4, -12),
            textcoords="offset points",
            fontsize=8,
        )
    ax.set_xlabel(step_axis_label({r["phase"] for r in records}))
    ax.set_ylabel(
        score_axis_label([_is_maze((RunFolder(out_dir).stored_json() or {}).get("env_id"))]) if use_score else "return"
    )
    ax.set_title(_run_title(out_dir))
    if not records:  # a run stopped before its first evaluation: say so rather than draw empty axes
        ax.text(0.5, 0.5, "no evaluation yet", transform=ax.transAxes, ha="center", va="center", color="0.4")
    ax.grid(alpha=0.3)
    if ax.has_data():
        legend_outside(ax, fontsize=8)
    fig.tight_layout()
    path = Path(path) if path else out_dir / "curve.png"
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path


STEP_AXIS = {"offline": "offline: gradient steps", "online": "online: environment steps"}
"""What a curve's steps count in each phase: pre-training evaluations are logged at gradient
steps (drawn at ``step - offline_steps`` ≤ 0 beside an online phase), fine-tuning evaluations
at environment steps (> 0)."""


def step_axis_label(phases) -> str:
    """The x axis of a curve figure: :data:`STEP_AXIS` of each phase drawn, offline first, joined
    by " | " ("offline: gradient steps | online: environment steps" when both are drawn)."""
    return " | ".join(STEP_AXIS[p] for p in STEP_AXIS if p in set(phases)) or STEP_AXIS["online"]


def score_axis_label(mazes) -> str:
    """The y axis of normalised scores, given whether each task drawn is a maze: "success rate
    (%)" when all are (a maze's normalised score is 100 × the share of evaluation episodes that
    reach the goal, :func:`enoto.envs.reference_scores`), "normalised return" when none is, and
    both names when the figure mixes them."""
    mazes = list(mazes)
    if mazes and all(mazes):
        return "success rate (%)"
    return "normalised score (success rate % on mazes)" if any(mazes) else "normalised return"


def _is_maze(env_id: str | None) -> bool:
    """Whether ``env_id`` is a maze of gymnasium-robotics (PointMaze_*, AntMaze_*: :data:`enoto.envs.MAZES`)."""
    from enoto.envs import MAZES, task_family

    return bool(env_id and task_family(env_id) in MAZES)


def _run_title(out_dir: Path) -> str:
    """ "method on dataset (environment), seed s" from the folder's config.json (its name without one)."""
    run = RunFolder(out_dir).stored_json()
    if not run:
        return out_dir.name
    data = Path(run["dataset"]).stem if run.get("dataset") else None
    where = f"{data} ({run['env_id']})" if data else run["env_id"]
    return f"{run['method']} on {where}, seed {run['seed']}"


def plot_returns_histogram(dataset, path: str | Path, env_id: str | None = None) -> Path:
    """Histogram of the dataset's episode returns (normalised when the task has a reference)."""
    from enoto.envs import normalized_score, reference_scores

    returns = dataset.episode_returns
    ref = reference_scores(env_id, dataset.metadata) if env_id else None
    if ref is not None:
        assert env_id is not None  # a reference is looked up only for an environment
        returns = [normalized_score(env_id, float(r), dataset.metadata) for r in returns]
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=110)
    ax.hist(returns, bins=40, color="tab:blue", alpha=0.85)
    ax.set_xlabel(f"episode return (normalised, {ref[2]} reference)" if ref else "episode return")
    ax.set_ylabel("episodes")
    ax.set_title(
        f"{Path(dataset.source).name}: {dataset.num_episodes} episodes, {len(dataset)} transitions", fontsize=9
    )
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


# ---------------------------------------------------------------------------------------------
# Sweeps: the paper's figures (curves mean ± std across seeds, aggregated over datasets, dataset
# Q during fine-tuning, policy-to-dataset action distances) and the table of scores.


def _eval_curve(run_dir: Path, pretrained: str | None) -> list[tuple[int, float]]:
    """Normalised scores against steps: the pre-training's offline evaluations at steps ≤ 0 (from
    ``pretrained``, a sweep's shared pre-training, or the run's own folder), then the online ones.
    A folder with no online evaluation (a pre-training alone) keeps its offline gradient steps.
    At step 0 the pre-training's last evaluation comes before the fine-tuning's evaluation of the
    loaded agent (its online step 0, which acts as the online method does: PEX's expanded policy
    set, LAPO's online decoder), so :func:`_seed_scores` can tell them apart."""
    pts = []
    own = RunFolder(run_dir).records("eval")
    if not any(r["phase"] == "online" for r in own):
        return sorted((r["step"], r["normalized_score"]) for r in own if r["normalized_score"] is not None)
    if pretrained:
        pts += [
            (r.get("total_step", r["step"]), r["normalized_score"])
            for r in RunFolder(pretrained).records("eval")
            if r["phase"] == "offline"
        ]
    pts += [(r["step"], r["normalized_score"]) for r in RunFolder(run_dir).records("eval") if r["phase"] == "online"]
    return sorted((p for p in pts if p[1] is not None), key=lambda p: p[0])  # stable: offline first at step 0


def _train_curve(run_dir: Path, key: str) -> list[tuple[int, float]]:
    return [(r["step"], r[key]) for r in RunFolder(run_dir).records("train") if r["phase"] == "online" and key in r]


def _table(curves: list[list[tuple[int, float]]]):
    """(steps, values (seeds, steps)) on the steps every curve has."""
    import numpy as np

    steps = sorted(set.intersection(*[{s for s, _ in c} for c in curves])) if curves else []
    return np.array(steps), np.array([[dict(c)[s] for s in steps] for c in curves]).reshape(len(curves), len(steps))


def _mean_over_datasets(per_dataset: list[list[list[tuple[int, float]]]]) -> list[list[tuple[int, float]]]:
    """Seed k's curve averaged over datasets, on the steps all of them have (paper's aggregate)."""
    import numpy as np

    out = []
    for k in range(min(len(curves) for curves in per_dataset)):
        seed_curves = [dict(curves[k]) for curves in per_dataset]
        steps = sorted(set.intersection(*[set(c) for c in seed_curves]))
        out.append([(s, float(np.mean([c[s] for c in seed_curves]))) for s in steps])
    return out


SCORE_COLUMNS = {
    "offline": "end of offline",
    "early_min": "lowest in first 25 % online",
    "late_mean": "mean of 2nd half online",
    "final": "final",
    "best": "best after updates start",
}
"""The table's scores per seed: the last offline evaluation; the lowest online evaluation in the
first quarter of the online steps (the paper's drop at the switch); the mean of the online
evaluations in the second half (steadier than the last one alone); the last; and the best
evaluation after online updates start (before that the policy is the pre-trained one)."""


def _seed_scores(
    curves: list[list[tuple[int, float]]], learning_starts: int = 0, pretrained: bool = True
) -> dict[str, list[float]]:
    """Per seed; steps ≤ 0 are offline when ``pretrained`` (else step 0 is the untrained policy).
    *end of offline* is the first evaluation at step 0 (the pre-training's last, where the run has
    one; :func:`_eval_curve`), else the last before it: never the online step-0 evaluation of a
    sweep's fine-tuning, which took the larger of the two until 2026-12-22."""
    out: dict[str, list[float]] = {key: [] for key in SCORE_COLUMNS}
    for curve in curves:
        offline = ([v for s, v in curve if s < 0] + [v for s, v in curve if s == 0][:1]) if pretrained else []
        online = [(s, v) for s, v in curve if s > 0]
        if not online:
            continue
        end = online[-1][0]
        out["offline"].append(offline[-1] if offline else float("nan"))
        out["early_min"].append(min([online[0][1]] + [v for s, v in online if s <= end / 4]))
        late = [v for s, v in online if s >= end / 2]
        out["late_mean"].append(sum(late) / len(late))
        out["final"].append(online[-1][1])
        out["best"].append(max([v for s, v in online if s > learning_starts] or [online[-1][1]]))
    return out


def _offline_scores(curves: list[list[tuple[int, float]]]) -> dict[str, list[float]]:
    """Per seed of pre-trainings alone: the last offline evaluation; no online columns."""
    out: dict[str, list[float]] = {key: [float("nan")] * len(curves) for key in SCORE_COLUMNS}
    out["offline"] = [curve[-1][1] for curve in curves]
    return out


IQM_COLUMNS = ("final_iqm", "final_iqm_low", "final_iqm_high")
"""scores.csv's IQM of the final scores over the row's runs and its 95 % interval (:func:`iqm_interval`)."""
MEAN_INTERVAL_COLUMNS = ("final_mean_estimate", "final_mean_low", "final_mean_high")
"""scores.csv's mean final score as rliable computes it over the row's strata (each dataset's mean
over all its seeds, averaged over datasets: :func:`mean_interval`) and its 95 % interval."""


def _score_row(label: str, dataset: str, per_seed: dict[str, list[float]], strata=None) -> dict[str, Any]:
    """Mean and std over seeds of each score column, and the IQM of the final scores of
    ``strata`` (default: the row's seeds) with its interval."""
    import numpy as np

    row: dict[str, Any] = {"label": label, "dataset": dataset, "seeds": len(per_seed["final"])}
    for key in SCORE_COLUMNS:
        values = np.asarray(per_seed[key], dtype=float)
        ok = values.size and not np.isnan(values).any()
        row[f"{key}_mean"] = float(values.mean()) if ok else None
        row[f"{key}_std"] = float(values.std()) if ok else None
    strata = [per_seed["final"]] if strata is None else strata
    row.update(zip(IQM_COLUMNS, iqm_interval(strata) or (None,) * len(IQM_COLUMNS)))
    row.update(zip(MEAN_INTERVAL_COLUMNS, mean_interval(strata) or (None,) * len(MEAN_INTERVAL_COLUMNS)))
    return row


FIGURE_FORMATS = ("png", "pdf", "svg")
"""The file formats of :func:`plot_sweep`'s figures (``enoto plot --format``)."""


def _scores(datasets: list[str], labels: list[str], per_label_dataset: dict, offline_only: bool):
    """(curves per (label, dataset), per-seed scores per label, per (label, dataset), the table's
    rows) of the runs that have evaluations."""
    curves_of: dict[tuple[str, str], list] = {}
    per_label_scores: dict[str, list] = {}
    per_seed_of: dict[tuple[str, str], dict] = {}
    rows = []
    for dataset in datasets:
        for label in labels:
            group = per_label_dataset.get((label, dataset), [])
            curves = [c for c in (_eval_curve(Path(r["out"]), r["pretrained"]) for r in group) if c]
            if len(_table(curves)[0]):
                curves_of[(label, dataset)] = curves
                per_seed = (
                    _offline_scores(curves)
                    if offline_only
                    else _seed_scores(curves, _learning_starts(group[0]), pretrained=bool(group[0]["pretrained"]))
                )
                per_label_scores.setdefault(label, []).append(per_seed)
                per_seed_of[(label, dataset)] = per_seed
                rows.append(_score_row(label, Path(dataset).stem, per_seed))
    return curves_of, per_label_scores, per_seed_of, rows


def plot_sweep(
    sweep_dir: str | Path | list, out: str | Path | None = None, fmt: str = "png", states: list[str] | None = None
) -> dict[str, Any]:
    """Draw every figure (as ``fmt`` files, one of :data:`FIGURE_FORMATS`) and write scores.md /
    scores.csv into ``out`` (default DIR/plots): the curves of every label, and those of each
    group of labels the sweep file's ``figures`` names. Several sweep folders are drawn as one
    (their runs together, figure groups of one name joined), for a comparison whose parts were
    run as separate sweeps. The labels ``states`` names (default: the sweep files' ``states``)
    also get, per dataset, the t-SNE of their online states against the dataset's, and their
    distances to it in states.csv and scores.md (:mod:`enoto.views.state_coverage`)."""
    from enoto.views import state_coverage

    if fmt not in FIGURE_FORMATS:
        from enoto.errors import EnotoError

        raise EnotoError(f"figure format '{fmt}': expected one of {', '.join(FIGURE_FORMATS)}")

    dirs = [Path(d) for d in (sweep_dir if isinstance(sweep_dir, (list, tuple)) else [sweep_dir])]
    runs, figures = _read_all(dirs)
    out = Path(out) if out else dirs[0] / "plots"
    datasets = list(dict.fromkeys(r["dataset"] for r in runs))
    labels = list(dict.fromkeys(r["label"] for r in runs))
    states = list(dict.fromkeys(states or state_coverage.sweep_file_states(dirs)))
    if states:  # refused before anything is written
        state_coverage.check_labels(states, labels)
    out.mkdir(parents=True, exist_ok=True)
    canvas = _Canvas(out, labels, fmt)
    per_label_dataset: dict[tuple[str, str], list] = {}  # (label, dataset) -> its runs
    for r in runs:
        per_label_dataset.setdefault((r["label"], r["dataset"]), []).append(r)
    canvas.mazes = {d: any(_is_maze(_row_env_id(r)) for r in runs if r["dataset"] == d) for d in datasets}
    offline_only = not any(e["phase"] == "online" for r in runs for e in RunFolder(r["out"]).records("eval"))
    curves_of, per_label_scores, per_seed_of, rows = _scores(datasets, labels, per_label_dataset, offline_only)
    for dataset in datasets if not offline_only else []:
        _dataset_figures(
            canvas, Path(dataset).stem, {label: per_label_dataset.get((label, dataset), []) for label in labels}
        )
    _curve_figures(canvas, labels, datasets, curves_of, "curves-", "", offline_only)
    for name, group in figures.items():
        _curve_figures(
            canvas,
            [label for label in group if label in labels],
            datasets,
            curves_of,
            f"curves-{name}-",
            f" ({name})",
            offline_only,
        )
    if not offline_only:
        _profile_figure(canvas, labels, per_label_scores, len(datasets))
    if len(datasets) > 1:
        rows += _mean_over_datasets_rows(per_label_scores, len(datasets))
    state_files, state_rows = (
        state_coverage.state_figures(out, fmt, datasets, states, per_label_dataset, canvas.colors, _load_dataset)
        if states
        else ([], [])
    )
    improvement = [] if offline_only else improvement_rows(labels, datasets, per_seed_of, curves_of)
    more = [*improvement_section(improvement), *state_coverage.scores_section(state_rows)]
    return {
        "files": canvas.files + state_files + _write_scores(out, rows, more),
        "rows": rows,
        "figures": figures,
        "states": state_rows,
        "improvement": improvement,
    }


def improvement_rows(labels: list[str], datasets: list[str], per_seed_of: dict, curves_of: dict) -> list[dict]:
    """The first label against each other one: the probability that a run of it scores above a run
    of the other (rliable's, :func:`enoto.views.aggregates.probability_of_improvement_interval`), over the
    datasets both ran, on the final score and on the mean over the online evaluations (the area
    under the online curve over its length)."""
    if len(labels) < 2:
        return []
    reference, rows = labels[0], []

    def online_means(key):
        return [sum(v for s, v in c if s > 0) / max(1, sum(1 for s, _ in c if s > 0)) for c in curves_of[key]]

    for other in labels[1:]:
        tasks = [d for d in datasets if (reference, d) in per_seed_of and (other, d) in per_seed_of]
        if not tasks:
            continue
        final = probability_of_improvement_interval(
            [per_seed_of[(reference, d)]["final"] for d in tasks], [per_seed_of[(other, d)]["final"] for d in tasks]
        )
        area = probability_of_improvement_interval(
            [online_means((reference, d)) for d in tasks], [online_means((other, d)) for d in tasks]
        )
        rows.append(
            {
                "label": reference,
                "against": other,
                "datasets": len(tasks),
                **dict(zip(("final_p", "final_p_low", "final_p_high"), final or (None,) * 3)),
                **dict(zip(("online_p", "online_p_low", "online_p_high"), area or (None,) * 3)),
            }
        )
    return rows


def improvement_section(rows: list[dict]) -> list[str]:
    """scores.md's lines for :func:`improvement_rows`."""
    if not rows:
        return []

    def fmt(p, low, high):
        return "—" if p is None else f"{p:.2f} [{low:.2f}, {high:.2f}]"

    lines = [
        "",
        f"Probability that a run of {rows[0]['label']} scores above a run of each other label (rliable's "
        "probability of improvement, ties ½, averaged over the datasets both ran; 95 % stratified bootstrap):",
        "",
        "| against | datasets | final score | mean over the online evaluations |",
        "|---|---|---|---|",
    ]
    lines += [
        f"| {r['against']} | {r['datasets']} | {fmt(r['final_p'], r['final_p_low'], r['final_p_high'])} | "
        f"{fmt(r['online_p'], r['online_p_low'], r['online_p_high'])} |"
        for r in rows
    ]
    return lines


def _read_all(dirs: list[Path]) -> tuple[list[dict], dict[str, list[str]]]:
    """The summary rows of several folders drawn as one, and their figure groups, those of one
    name joined."""
    runs: list[dict] = []
    figures: dict[str, list[str]] = {}
    names = _method_labels(dirs)
    for d in dirs:
        more_runs, more_figures = _read_summary(d, names[d])
        runs += more_runs
        for name, group in more_figures.items():
            figures[name] = list(dict.fromkeys(figures.get(name, []) + group))
    return runs, figures


def _mean_over_datasets_rows(per_label_scores: dict[str, list], n_datasets: int) -> list[dict]:
    """The "mean over datasets" row of each label that ran on every dataset: each seed's scores
    averaged over datasets, then mean ± std over seeds (the IQM over seeds × datasets)."""
    import numpy as np

    rows = []
    for label, per_dataset in per_label_scores.items():
        if len(per_dataset) == n_datasets:
            k = min(len(d["final"]) for d in per_dataset)
            rows.append(
                _score_row(
                    label,
                    "mean over datasets",
                    {key: np.mean([d[key][:k] for d in per_dataset], axis=0) for key in SCORE_COLUMNS},
                    strata=[d["final"] for d in per_dataset],
                )
            )
    return rows


def _method_labels(dirs: list[Path]) -> dict[Path, str]:
    """The label of each run or ``--seeds`` folder: its method, or "method (folder)" where
    several folders ran one method (a sweep's folder keeps its grid's labels). Folders whose runs
    differ in their seeds and tasks only (one run's seeds made one at a time, ``enoto pretrain
    --seed S`` for each S, on each dataset) are one label, their seeds pooled; where the method has
    other folders it is named by their names less the seed (``cql10-hopper-seed0``, ``-seed1`` →
    ``cql10-hopper``), or by their names joined where that name is taken or a name does not end in
    its seed."""
    import collections

    runs = {d: _folder_runs(d) for d in dirs}
    folders = _folder_labels(dirs)
    groups: dict[tuple, list[Path]] = {}  # (method, the runs' settings but seed and task) -> its folders
    for d, rs in runs.items():
        settings = {_without_seed(r) for r in rs}
        if rs and rs[0].get("method") is not None:  # a folder of several settings is a group of its own
            groups.setdefault((rs[0].get("method"), settings.pop() if len(settings) == 1 else str(d)), []).append(d)
    for key, members in list(groups.items()):
        seeds = [(r.get("dataset") or r.get("env_id"), r["seed"]) for d in members for r in runs[d]]
        if len(set(seeds)) < len(seeds):  # a seed twice on a dataset: each folder its own label
            del groups[key]
            groups.update({(key[0], str(d)): [d] for d in members})
    names = {key: _group_name([folders[d] for d in members]) for key, members in groups.items()}
    for key, members in groups.items():  # a group's name that another group of its method has: its folders' names
        if len(members) > 1 and any(k[0] == key[0] and k != key and names[k] == names[key] for k in groups):
            names[key] = ", ".join(folders[d] for d in members)
    per_method = collections.Counter(method for method, _ in groups)
    labels = {d: m if per_method[m] == 1 else f"{m} ({names[m, k]})" for (m, k), ds in groups.items() for d in ds}
    return {d: labels.get(d, folders[d]) for d in dirs}


def _folder_runs(folder: Path) -> list[dict]:
    """The stored runs (config.json's ``run``) of a run folder or a ``--seeds`` folder; none for
    any other folder."""
    if (folder / "summary.json").exists():
        return []
    runs = [folder] if RunFolder(folder).config.exists() else sorted(folder.glob("seed*"), key=lambda d: d.name)
    return [stored for stored in (RunFolder(run).stored_json() for run in runs) if stored is not None]


def _without_seed(run: dict) -> str:
    """A stored run's settings but its seed and its task (dataset and environment: a label's rows
    are per dataset already), as one comparable string."""
    import json

    return json.dumps(
        {k: v for k, v in run.items() if k not in ("seed", "dataset", "env_id")}, sort_keys=True, default=str
    )


def _group_name(names: list[str]) -> str:
    """A group's folder name, or for several, their names' common stem where each ends in its seed
    (``cql10-hopper-seed0``, ``cql10-hopper-seed1`` → ``cql10-hopper``), else their names joined."""
    import re

    stems = {re.sub(r"[-_ ]?seed\d+$", "", name) for name in names}
    stem = stems.pop() if len(stems) == 1 else ""
    return names[0] if len(names) == 1 else stem if stem and stem not in names else ", ".join(names)


def _folder_labels(dirs: list[Path]) -> dict[Path, str]:
    """Each folder's label: its name as given (a symbolic link's own name), or its path below the
    folders' common parent where names repeat."""
    paths = [Path(os.path.abspath(d)) for d in dirs]
    if len({p.name for p in paths}) == len(paths):
        return {d: p.name for d, p in zip(dirs, paths)}
    common = Path(os.path.commonpath([str(p) for p in paths]))
    return {d: str(p.relative_to(common)) if p != common else p.name for d, p in zip(dirs, paths)}


def _read_summary(sweep_dir: Path, label: str | None = None) -> tuple[list[dict], dict[str, list[str]]]:
    """The runs of a folder and the label groups its ``figures`` names: a sweep's (its
    summary.json), or a run folder's or a ``--seeds`` folder's (its seed*/ run folders), labelled
    with the folder's name, each run's own offline part read from its folder."""
    import json

    summary_path = sweep_dir / "summary.json"
    if not summary_path.exists():
        seeds = (
            [sweep_dir]
            if RunFolder(sweep_dir).config.exists()
            else sorted((d for d in sweep_dir.glob("seed*") if RunFolder(d).config.exists()), key=lambda d: d.name)
        )
        if not seeds:
            from enoto.errors import EnotoError

            raise EnotoError(
                f"'{sweep_dir}' holds no run: expected a run folder (config.json), a --seeds folder "
                "(seed*/config.json) or the --out folder of `enoto sweep` (summary.json)"
            )
        return [_run_row(d, label or Path(os.path.abspath(sweep_dir)).name) for d in seeds], {}
    summary = json.loads(summary_path.read_text())
    figures = {str(k): list(v) for k, v in dict(summary.get("spec", {}).get("figures") or {}).items()}
    # a grid run in parts (``--only``, ``--only-datasets``, ``--only-seeds``) draws the runs it has
    return [r for r in summary["runs"] if RunFolder(r["out"]).config.exists()], figures


def _row_env_id(row: dict) -> str | None:
    """The environment of a summary row's run: its config.json's ``env_id`` (its dataset's name without one)."""
    run = RunFolder(row["out"]).stored_json() if row.get("out") else None
    return run["env_id"] if run else row.get("env") or row.get("dataset")


def _run_row(run_dir: Path, label: str) -> dict:
    """A run folder as a sweep's summary row (its pre-training, if any, in its own folder)."""
    run = RunFolder(run_dir).stored_json()
    assert run is not None  # the caller's folders have their config.json
    return {
        "label": label,
        "dataset": run.get("dataset") or run["env_id"],
        "seed": run["seed"],
        "out": str(run_dir),
        "pretrained": str(run_dir) if run.get("offline") else None,
        "has_dataset": bool(run.get("dataset")),
    }


class _Canvas:
    """Where a sweep's figures go and in which format, one colour and line style per label,
    whether each dataset's task is a maze, and the files written."""

    def __init__(self, out: Path, labels: list[str], fmt: str = "png"):
        self.files: list[str]
        self.mazes: dict[str, bool]
        self.out, self.fmt, self.files, self.mazes = out, fmt, [], {}
        self.colors = {label: plt.get_cmap("tab10")(i % 10) for i, label in enumerate(labels)}
        self.dashes = {label: ("-", "--", ":")[i // 10 % 3] for i, label in enumerate(labels)}  # past ten labels

    def band(self, ax, steps, table, label, show_n: bool = True, bounds: tuple[float, float] | None = None):
        """One label's mean curve over its seeds' ``table`` (seeds, steps) and its ± std band,
        the band's edges drawn thin so that overlapping bands stay apart. The band stays within the
        seeds' own lowest and highest value at each step (it shows no score that no seed had) and
        within ``bounds`` (a success rate's 0–100 %); the legend gives n, the seeds, with ``show_n``."""
        mean, std = table.mean(0), table.std(0)
        low, high = (mean - std).clip(table.min(0), None), (mean + std).clip(None, table.max(0))
        if bounds is not None:
            low, high = low.clip(*bounds), high.clip(*bounds)
        color = self.colors[label]
        name = f"{label} (n = {len(table)})" if show_n else label
        ax.plot(steps, mean, color=color, ls=self.dashes[label], lw=1.6, label=name)
        ax.fill_between(steps, low, high, color=color, alpha=0.12, lw=0)
        for edge in (low, high):
            ax.plot(steps, edge, color=color, lw=0.5, alpha=0.6)

    def finish(self, ax, fig, title, ylabel, name, xlabel, switch=True):
        """Label, put the legend outside the axes and save as ``name``.<format>, legend included."""
        if switch:
            ax.axvline(0, color="k", ls="--", lw=1)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        if ax.has_data():
            legend_outside(ax)
        fig.tight_layout()
        path = self.out / f"{name}.{self.fmt}"
        fig.savefig(path, bbox_inches="tight")
        plt.close(fig)
        self.files.append(str(path))


def _dataset_figures(canvas: _Canvas, stem: str, groups: dict[str, list[dict]]) -> None:
    """One dataset's Q(s, a) over dataset samples during fine-tuning, and the final policies'
    distances to the dataset's actions, per label."""
    import numpy as np

    fig_q, ax_q = plt.subplots(figsize=(7, 4), dpi=110)
    fig_d, ax_d = plt.subplots(figsize=(7, 4), dpi=110)
    for label, group in groups.items():
        # a run shared by the datasets of its environment logged Q on its own dataset's samples only
        own = [r for r in group if r.get("run_dataset", r["dataset"]) == r["dataset"]]
        q_steps, q_table = _table([c for c in (_train_curve(Path(r["out"]), "dataset_q") for r in own) if c])
        if len(q_steps):
            canvas.band(ax_q, q_steps, q_table, label)
        distances = np.concatenate([_action_distances(r) for r in group] or [np.zeros(0)])
        if distances.size:
            ax_d.hist(
                distances,
                bins=40,
                histtype="step",
                lw=1.4,
                color=canvas.colors[label],
                ls=canvas.dashes[label],
                label=label,
                density=True,
            )
    canvas.finish(
        ax_q,
        fig_q,
        f"{stem}: Q(s, a) over dataset samples during fine-tuning",
        "average Q",
        f"q-{stem}",
        step_axis_label({"online"}),
        switch=False,
    )
    canvas.finish(
        ax_d,
        fig_d,
        f"{stem}: distance between policy and dataset actions",
        "density",
        f"action-distance-{stem}",
        "‖π(s) − a‖ on dataset samples, final policy",
        switch=False,
    )


def _curve_figures(
    canvas: _Canvas,
    group: list[str],
    datasets: list[str],
    curves_of: dict,
    prefix: str,
    what: str,
    offline_only: bool = False,
) -> None:
    """Per dataset and aggregated over datasets: normalised return (success rate on mazes), mean
    ± std over seeds (against offline gradient steps from 0 when no run has an online phase)."""
    for dataset in datasets:
        fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
        drawn, most_seeds = [], 0
        for label in group:
            if (label, dataset) in curves_of:
                steps, table = _table(curves_of[(label, dataset)])
                canvas.band(ax, steps, table, label, bounds=(0.0, 100.0) if canvas.mazes.get(dataset, False) else None)
                drawn += list(steps)
                most_seeds = max(most_seeds, len(table))
        ylabel = score_axis_label([canvas.mazes.get(dataset, False)])
        spread = "mean ± std over seeds" if most_seeds > 1 else "one seed"
        canvas.finish(
            ax,
            fig,
            f"{Path(dataset).stem}{what}: {ylabel} ({spread})",
            ylabel,
            f"{prefix}{Path(dataset).stem}",
            step_axis_label(_drawn_phases(drawn, offline_only)),
            switch=not offline_only,
        )
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    drawn, drawn_datasets = [], []
    for label in group:
        per_dataset = [curves_of[(label, d)] for d in datasets if (label, d) in curves_of]
        drawn_datasets += [d for d in datasets if (label, d) in curves_of]
        if per_dataset:
            steps, per_seed = _table(_mean_over_datasets(per_dataset))
            if len(steps):
                mazes = all(canvas.mazes.get(d, False) for d in datasets if (label, d) in curves_of)
                canvas.band(ax, steps, per_seed, label, bounds=(0.0, 100.0) if mazes else None)
                drawn += list(steps)
    ylabel = score_axis_label([canvas.mazes.get(d, False) for d in dict.fromkeys(drawn_datasets)])
    canvas.finish(
        ax,
        fig,
        f"aggregated over {len(datasets)} dataset(s){what}",
        ylabel,
        f"{prefix}aggregate",
        step_axis_label(_drawn_phases(drawn, offline_only)),
        switch=not offline_only,
    )


PROFILE_THRESHOLDS = 101
"""Points of the performance profile's threshold axis (:func:`profile_thresholds`)."""


def profile_thresholds(finals: Sequence[float]):
    """The profile's τ axis: :data:`PROFILE_THRESHOLDS` points from 5 % of the scores' range below
    the lowest (every run above it) to 5 % above the highest (none)."""
    import numpy as np

    margin = 0.05 * ((max(finals) - min(finals)) or 1.0)
    return np.linspace(min(finals) - margin, max(finals) + margin, PROFILE_THRESHOLDS)


def _profile_figure(canvas: _Canvas, labels: list[str], per_label_scores: dict[str, list], n_datasets: int) -> None:
    """profile.<format>: each label's performance profile of its final scores over every dataset it
    ran (per dataset the share of runs scoring above τ, averaged over datasets:
    :func:`performance_profile_interval`) with its 95 % stratified-bootstrap band, τ over
    :func:`profile_thresholds` of every label's final scores. A run without a final score (NaN) is
    left out, and the legend counts the runs drawn."""
    import numpy as np

    strata_of = {
        label: [s for s in ([v for v in d["final"] if not np.isnan(v)] for d in per_label_scores[label]) if s]
        for label in labels
        if label in per_label_scores
    }
    finals = [v for strata in strata_of.values() for stratum in strata for v in stratum]
    if not finals:
        return
    taus = profile_thresholds(finals)
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    for label, strata in strata_of.items():
        profile = performance_profile_interval(strata, taus)
        if profile is None:
            continue
        share, low, high = profile
        color = canvas.colors[label]
        name = f"{label} (n = {sum(len(s) for s in strata)} runs, {len(strata)} dataset(s))"
        ax.plot(taus, share, color=color, ls=canvas.dashes[label], lw=1.6, label=name)
        ax.fill_between(taus, low, high, color=color, alpha=0.12, lw=0)
    canvas.finish(
        ax,
        fig,
        f"performance profile of the final scores over {n_datasets} dataset(s) (95 % stratified bootstrap)",
        "share of runs with final score > τ",
        "profile",
        "τ, final score",
        switch=False,
    )


def _drawn_phases(steps, offline_only: bool = False) -> set[str]:
    """The phases a curve figure shows: offline alone for pre-trainings alone (gradient steps
    from 0), else online, and offline too when a curve has steps below 0 (its pre-training)."""
    if offline_only:
        return {"offline"}
    return {"online", "offline"} if any(s < 0 for s in steps) else {"online"}


def _write_scores(out: Path, rows: list[dict], more: Sequence[str] = ()) -> list[str]:
    """scores.csv and scores.md: each row's score columns as mean ± std over seeds (of each seed's
    mean over datasets in the "mean over datasets" rows), and the IQM of the final scores of the
    row's runs (its seeds; every seed on every dataset in the "mean over datasets" rows) with its
    95 % interval over :data:`IQM_RESAMPLES` resamples stratified by dataset (:func:`iqm_interval`);
    and the mean final score with its interval (:func:`mean_interval`, the same resamples);
    scores.md's lines ``more`` after the table."""
    import csv

    fields = [
        "label",
        "dataset",
        "seeds",
        *(f"{c}_{m}" for c in SCORE_COLUMNS for m in ("mean", "std")),
        *IQM_COLUMNS,
        *MEAN_INTERVAL_COLUMNS,
    ]
    with open(out / "scores.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)

    def fmt(mean, std, seeds):  # one seed has no spread to show
        return "—" if mean is None else f"{mean:.1f}" if seeds == 1 else f"{mean:.1f} ± {std:.1f}"

    def fmt_iqm(value, low, high):
        return "—" if None in (value, low, high) else f"{value:.1f} [{low:.1f}, {high:.1f}]"

    lines = [
        "| label | dataset | seeds | "
        + " | ".join(SCORE_COLUMNS.values())
        + " | final IQM [95 % CI] | final mean [95 % CI] |",
        "|---|---|---|" + "---|" * (len(SCORE_COLUMNS) + 2),
    ]
    lines += [
        f"| {r['label']} | {r['dataset']} | {r['seeds']} | "
        + " | ".join(fmt(r[f"{c}_mean"], r[f"{c}_std"], r["seeds"]) for c in SCORE_COLUMNS)
        + f" | {fmt_iqm(*(r[c] for c in IQM_COLUMNS))}"
        + f" | {fmt_iqm(*(r[c] for c in MEAN_INTERVAL_COLUMNS))} |"
        for r in rows
    ]
    (out / "scores.md").write_text("\n".join([*lines, *more]) + "\n")
    return [str(out / "scores.csv"), str(out / "scores.md")]


def _learning_starts(row: dict) -> int:
    run = RunFolder(row["out"]).stored_json()
    return int(run["learning_starts"]) if run else 0


@functools.lru_cache(maxsize=4)
def _load_dataset(name: str):
    from enoto import data

    return data.load(name)


def _action_distances(row: dict):
    """Per-sample ‖tanh μ(s) − a‖ of the run's final policy on up to 2,000 dataset transitions."""
    import numpy as np

    ckpt = RunFolder(row["out"]).checkpoint("online_final")
    if not ckpt.exists() or not row.get("has_dataset", True):
        return np.zeros(0)
    from enoto.agents import learner as learners
    from enoto.run import checkpoints

    state = checkpoints.load(ckpt)[0]
    dataset = _load_dataset(row["dataset"])
    idx = np.random.default_rng(0).choice(len(dataset), size=min(2000, len(dataset)), replace=False)
    actions = np.asarray(learners.eval_action(state, dataset.observations[idx]))
    return np.linalg.norm(actions - dataset.actions[idx], axis=-1)

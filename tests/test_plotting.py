"""The score table's per-seed scores, against hand-made learning curves; the figures' axes,
legends and file formats and the IQM column, on run folders written by hand (no training)."""

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from enoto.views.plotting import _score_row, _seed_scores


def test_seed_scores_read_the_switch_the_end_and_the_best():
    pretrained = [(-1000, 10.0), (0, 20.0), (1000, 5.0), (2000, 8.0), (3000, 12.0), (4000, 30.0), (5000, 25.0)]
    scratch = [(1000, 3.0), (2000, 1.0), (3000, 0.5), (8000, 9.0)]
    scores = _seed_scores([pretrained, scratch], learning_starts=1000)
    assert math.isnan(_seed_scores([[(0, 2.0), *scratch]], pretrained=False)["offline"][0])  # step 0: untrained
    assert scores["offline"][0] == 20.0 and math.isnan(scores["offline"][1])
    assert scores["early_min"] == [5.0, 1.0]  # first quarter: steps ≤ 1250, and ≤ 2000
    assert scores["late_mean"] == [(12.0 + 30.0 + 25.0) / 3, 9.0]  # steps ≥ 2500, and ≥ 4000
    assert scores["final"] == [25.0, 9.0] and scores["best"] == [30.0, 9.0]


def test_end_of_offline_is_the_pretrainings_not_the_fine_tunings_start(tmp_path):
    """A sweep's fine-tuning evaluates the loaded agent as its online step 0 (PEX's expanded
    policy set, LAPO's online decoder): the score table's *end of offline* is the pre-training's
    last evaluation whichever is larger (it took the larger until 2026-12-22)."""
    from enoto.views.plotting import _eval_curve

    def folder(name, records):
        (tmp_path / name).mkdir()
        (tmp_path / name / "metrics.jsonl").write_text(
            "".join(json.dumps({"kind": "eval", **r}) + "\n" for r in records)
        )
        return tmp_path / name

    pre = folder(
        "pre",
        [
            {"phase": "offline", "step": s, "total_step": s - 2000, "normalized_score": v}
            for s, v in ((1000, 3.0), (2000, 4.0))
        ],
    )
    for start in (9.0, 1.0):  # the online step 0 above and below the pre-training's end
        run = folder(
            f"run{start}",
            [{"phase": "online", "step": s, "normalized_score": v} for s, v in ((0, start), (1000, 5.0), (2000, 6.0))],
        )
        curve = _eval_curve(run, str(pre))
        assert curve == [(-1000, 3.0), (0, 4.0), (0, start), (1000, 5.0), (2000, 6.0)]
        assert _seed_scores([curve], learning_starts=1000)["offline"] == [4.0]


def test_best_counts_only_evaluations_after_updates_start():
    scores = _seed_scores([[(0, 40.0), (1000, 40.0), (2000, 10.0), (3000, 12.0)]], learning_starts=1000)
    assert scores["best"] == [12.0]


def test_score_row_is_mean_and_std_over_seeds_and_blank_without_an_offline_phase():
    row = _score_row("X", "d", _seed_scores([[(1000, 2.0), (2000, 4.0)], [(1000, 6.0), (2000, 8.0)]]))
    assert row["seeds"] == 2 and row["final_mean"] == 6.0 and row["final_std"] == 2.0
    assert row["offline_mean"] is None and row["early_min_mean"] == 4.0


def test_a_run_curve_is_titled_by_method_dataset_and_seed(tmp_path):
    from enoto.run.methods import build_run_config
    from enoto.views.plotting import _run_title

    run = build_run_config("cql-sac", "Hopper-v5", "data/hopper-medium-v5.hdf5", seed=2, preset="smoke")
    (tmp_path / "config.json").write_text(json.dumps({"run": run.to_json()}))
    assert _run_title(tmp_path) == "cql-sac on hopper-medium-v5 (Hopper-v5), seed 2"
    assert _run_title(tmp_path / "nowhere") == "nowhere"


# --- figures for a talk: axis labels, legends outside the axes, file formats, the IQM table ----

MAZE = ("enoto-lapo", "PointMaze_UMaze-v3", "data/pointmaze-umaze.hdf5")
HOPPER = ("cql-sac", "Hopper-v5", "data/hopper-medium-v5.hdf5")


def _run_folder(path: Path, task=HOPPER, seed: int = 0, final: float = 50.0, online: bool = True) -> Path:
    """A run folder as `enoto run` leaves it, without training: config.json and the evaluation
    lines of metrics.jsonl (offline at gradient steps 20 and 40, drawn at -20 and 0; online at
    environment steps 100 and 200, the last scoring ``final``)."""
    from enoto.run.methods import build_run_config

    path.mkdir(parents=True)
    run = build_run_config(*task, seed=seed, preset="smoke")
    (path / "config.json").write_text(json.dumps({"run": run.to_json()}))
    lines = [("offline", 20, -20, 10.0), ("offline", 40, 0, 20.0)]
    lines += [("online", 100, 100, 30.0), ("online", 200, 200, final)] if online else []
    (path / "metrics.jsonl").write_text(
        "".join(
            json.dumps(
                {
                    "kind": "eval",
                    "phase": phase,
                    "step": step,
                    "total_step": total,
                    "return": score / 100,
                    "normalized_score": score,
                }
            )
            + "\n"
            for phase, step, total, score in lines
        )
    )
    return path


def _seeds_folder(path: Path, task=HOPPER, finals=(40.0, 60.0), online: bool = True) -> Path:
    for seed, final in enumerate(finals):
        _run_folder(path / f"seed{seed}", task, seed, final, online)
    return path


@pytest.fixture
def saved(monkeypatch):
    """Every figure saved while the test runs, laid out as it is saved: its file's name, its first
    axes' labels, the axes' and the legend's extents (pixels), the extent the file keeps (inches)
    and savefig's keywords."""
    from matplotlib.figure import Figure

    seen, original = [], Figure.savefig

    def spy(fig, fname, **kwargs):
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        ax, legend = fig.axes[0], fig.axes[0].get_legend()
        seen.append(
            {
                "name": Path(fname).name,
                "xlabel": ax.get_xlabel(),
                "ylabel": ax.get_ylabel(),
                "axes": ax.get_window_extent(renderer),
                "legend": legend and legend.get_window_extent(renderer),
                "kept": fig.get_tightbbox(renderer),
                "dpi": fig.dpi,
                "kwargs": kwargs,
            }
        )
        return original(fig, fname, **kwargs)

    monkeypatch.setattr(Figure, "savefig", spy)
    return seen


def test_step_axis_names_each_phase_in_its_own_steps():
    from enoto.views.plotting import step_axis_label

    assert step_axis_label({"online", "offline"}) == "offline: gradient steps | online: environment steps"
    assert step_axis_label(["offline"]) == "offline: gradient steps"
    assert step_axis_label(["online"]) == "online: environment steps"


def test_score_axis_says_success_rate_on_mazes_because_their_score_is_one():
    from enoto.envs import normalized_score
    from enoto.views.plotting import _is_maze, score_axis_label

    # a maze episode's return is 1 at the goal, 0 otherwise: the normalised score is 100 × the success rate
    assert normalized_score("AntMaze_UMaze-v4", 0.25, {"ref_min_score": 3.0, "ref_max_score": 9.0}) == 25.0
    assert _is_maze("PointMaze_UMaze-v3") and _is_maze("AntMaze_Medium_Diverse_GR-v4") and not _is_maze("Hopper-v5")
    assert score_axis_label([True, True]) == "success rate (%)"
    assert score_axis_label([False]) == "normalised return"
    assert "success rate" in score_axis_label([True, False]) and "normalised" in score_axis_label([True, False])


def _outside_and_kept(figure: dict) -> bool:
    """The legend lies apart from the axes (it covers no curve) and inside what the file keeps."""
    legend, kept, px = figure["legend"], figure["kept"], figure["dpi"]
    inside = (
        kept.x0 * px - 0.5 <= legend.x0
        and legend.x1 <= kept.x1 * px + 0.5  # half a pixel of rounding
        and kept.y0 * px - 0.5 <= legend.y0
        and legend.y1 <= kept.y1 * px + 0.5
    )
    return not legend.overlaps(figure["axes"]) and inside and figure["kwargs"].get("bbox_inches") == "tight"


def test_a_run_curve_labels_its_steps_by_phase_its_maze_score_and_keeps_its_legend_off_the_curves(tmp_path, saved):
    from enoto.views.plotting import plot_run

    plot_run(_run_folder(tmp_path / "maze", MAZE))
    plot_run(_run_folder(tmp_path / "hopper", HOPPER, online=False))
    maze, hopper = saved
    assert maze["xlabel"] == "offline: gradient steps | online: environment steps"
    assert maze["ylabel"] == "success rate (%)"
    assert hopper["xlabel"] == "offline: gradient steps" and hopper["ylabel"] == "normalised return"
    assert _outside_and_kept(maze) and _outside_and_kept(hopper)


def test_sweep_curves_label_their_steps_and_maze_scores_and_keep_every_legend_off_the_curves(tmp_path, saved):
    from enoto.views.plotting import plot_sweep

    plot_sweep([_seeds_folder(tmp_path / "maze", MAZE), _seeds_folder(tmp_path / "hopper", HOPPER)], tmp_path / "plots")
    figures = {f["name"]: f for f in saved}
    assert figures["curves-pointmaze-umaze.png"]["ylabel"] == "success rate (%)"
    assert figures["curves-hopper-medium-v5.png"]["ylabel"] == "normalised return"
    assert "success rate" in figures["curves-aggregate.png"]["ylabel"]  # a maze and a locomotion task
    for name in ("curves-pointmaze-umaze.png", "curves-hopper-medium-v5.png", "curves-aggregate.png"):
        assert figures[name]["xlabel"] == "offline: gradient steps | online: environment steps"
    assert figures["q-hopper-medium-v5.png"]["xlabel"] == "online: environment steps"
    assert all(_outside_and_kept(f) for f in saved if f["legend"] is not None)
    assert (
        sum(f["legend"] is not None for f in saved) == 4
    )  # curves, profile; Q and distances have none without training
    drawn = len(saved)
    plot_sweep([_seeds_folder(tmp_path / "pre", HOPPER, online=False)], tmp_path / "pre-plots")  # pre-trainings alone
    assert [f["xlabel"] for f in saved[drawn:]] == ["offline: gradient steps"] * 2  # the dataset's and the aggregate


MAGIC = {"png": b"\x89PNG\r\n\x1a\n", "pdf": b"%PDF"}


@pytest.mark.parametrize("fmt", ["png", "pdf", "svg"])
def test_enoto_plot_writes_every_figure_in_the_chosen_format(tmp_path, capsys, monkeypatch, fmt):
    import signal

    from enoto.cli.main import main

    monkeypatch.setattr(signal, "signal", lambda *args: None)  # main's SIGTERM handler stays out of pytest
    folder = _seeds_folder(tmp_path / "runs")
    main(["plot", str(folder), "--out", str(tmp_path / "plots"), *(["--format", fmt] if fmt != "png" else [])])
    files = [Path(f) for f in json.loads(capsys.readouterr().out)["files"]]
    figures = [f for f in files if not f.name.startswith("scores.")]
    assert len(figures) == 5 and {f.suffix for f in figures} == {f".{fmt}"}  # curves, aggregate, profile, Q, distances
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == sorted(f.name for f in files)
    for f in figures:
        head = f.read_bytes()[:200]
        assert head.startswith(MAGIC[fmt]) if fmt in MAGIC else (head.startswith(b"<?xml") and b"<svg" in head)


def test_plot_sweep_refuses_an_unknown_format(tmp_path):
    from enoto.errors import EnotoError
    from enoto.views.plotting import plot_sweep

    with pytest.raises(EnotoError, match="png, pdf, svg"):
        plot_sweep(_seeds_folder(tmp_path / "runs"), tmp_path / "plots", fmt="jpg")


def test_iqm_is_the_mean_of_the_middle_half_of_the_scores_pooled():
    from enoto.views.aggregates import iqm

    # sorted: 0 1 | 2 3 4 5 | 6 10 — a quarter (2 of 8) cut from each end
    assert iqm([[10, 0, 3, 4, 5, 6, 1, 2]]) == pytest.approx((2 + 3 + 4 + 5) / 4)
    assert iqm([[10, 0, 3, 4], [5, 6, 1, 2]]) == pytest.approx(3.5)  # strata pooled
    assert iqm([[1.0, 2.0, 9.0]]) == pytest.approx(4.0)  # ⌊3 / 4⌋ = 0 cut: the mean


def test_iqm_interval_is_a_reproducible_stratified_bootstrap():
    from enoto.views.aggregates import iqm_interval

    rng = np.random.default_rng(1)
    strata = [rng.normal(50, 10, 5), rng.normal(20, 5, 5)]
    value, low, high = iqm_interval(strata)
    assert low < value < high and low < high
    assert iqm_interval(strata) == (value, low, high)  # a fixed seed
    assert iqm_interval(strata, seed=1) != (value, low, high)
    assert iqm_interval([[7.0] * 5]) == (7.0, 7.0, 7.0)  # equal scores: no width
    # every resample keeps each stratum's count: four 0s and four 100s, IQM 50 every time
    assert iqm_interval([[0.0] * 4, [100.0] * 4]) == (50.0, 50.0, 50.0)
    assert iqm_interval([[1.0, float("nan")]]) is None and iqm_interval([[]]) is None


def test_scores_carry_the_iqm_of_the_final_scores_over_seeds_and_datasets(tmp_path):
    from enoto.views.aggregates import iqm_interval, mean_interval
    from enoto.views.plotting import plot_sweep

    maze = _seeds_folder(tmp_path / "runs" / "maze", MAZE, finals=(10.0, 30.0, 80.0))
    for seed, final in enumerate((40.0, 60.0, 70.0)):  # the same label (the folder's name) on a second dataset
        _run_folder(maze / f"seed{seed + 3}", HOPPER, seed, final)
    result = plot_sweep(maze, tmp_path / "plots")
    pooled = iqm_interval([[10.0, 30.0, 80.0], [40.0, 60.0, 70.0]])
    rows = {r["dataset"]: r for r in csv.DictReader(open(tmp_path / "plots" / "scores.csv"))}
    assert [
        float(rows["mean over datasets"][c]) for c in ("final_iqm", "final_iqm_low", "final_iqm_high")
    ] == pytest.approx(pooled)
    assert float(rows["pointmaze-umaze"]["final_iqm"]) == pytest.approx(40.0)  # three seeds: nothing cut
    means = mean_interval([[10.0, 30.0, 80.0], [40.0, 60.0, 70.0]])
    mean_columns = ("final_mean_estimate", "final_mean_low", "final_mean_high")
    assert [float(rows["mean over datasets"][c]) for c in mean_columns] == pytest.approx(means)
    table = (tmp_path / "plots" / "scores.md").read_text()
    assert table.splitlines()[0].endswith("| final IQM [95 % CI] | final mean [95 % CI] |")
    assert (
        f"| {pooled[0]:.1f} [{pooled[1]:.1f}, {pooled[2]:.1f}] | {means[0]:.1f} [{means[1]:.1f}, {means[2]:.1f}] |"
        in table
    )
    assert plot_sweep(maze, tmp_path / "again")["rows"] == result["rows"]
    assert f"{means[0]:.1f}" == f"{(40.0 + 170.0 / 3) / 2:.1f}"  # each dataset's mean, then their mean
    assert (tmp_path / "again" / "scores.md").read_text() == table


def test_evaluations_csv_has_a_success_rate_column_and_old_files_stay_readable(tmp_path):
    from enoto.run.logger import MetricsLogger

    logger = MetricsLogger(tmp_path / "maze")
    logger.log("eval", "online", 10, {"return": 0.25, "normalized_score": 25.0, "success_rate": 0.25}, total_step=10)
    logger.log("eval", "online", 20, {"return": 3.0, "normalized_score": 1.0}, total_step=20)  # a task without goals
    logger.close()
    rows = list(csv.DictReader(open(tmp_path / "maze" / "evaluations.csv")))
    assert [r["success_rate"] for r in rows] == ["0.25", ""]
    old = tmp_path / "old"  # written before the column: a resumed run goes on with the file's columns
    old.mkdir()
    (old / "evaluations.csv").write_text("phase,step,total_step,return,normalized_score\r\nonline,10,10,1.0,2.0\r\n")
    (old / "metrics.jsonl").write_text("")
    logger = MetricsLogger(old, append=True)
    logger.log("eval", "online", 20, {"return": 0.5, "normalized_score": 50.0, "success_rate": 0.5}, total_step=20)
    logger.close()
    lines = list(csv.reader(open(old / "evaluations.csv")))
    assert {len(line) for line in lines} == {5} and lines[-1] == ["online", "20", "20", "0.5", "50.0"]


def test_curves_name_their_seeds_and_a_success_rate_band_stays_within_0_to_100(tmp_path, monkeypatch):
    from matplotlib.axes import Axes

    from enoto.views.plotting import plot_sweep

    bands, legends = [], []
    original_fill, original_legend = Axes.fill_between, Axes.legend

    def fill(ax, x, low, high, **kwargs):
        bands.append((np.asarray(low), np.asarray(high)))
        return original_fill(ax, x, low, high, **kwargs)

    def legend(ax, *args, **kwargs):
        legends.append([t for t in ax.get_legend_handles_labels()[1]])
        return original_legend(ax, *args, **kwargs)

    monkeypatch.setattr(Axes, "fill_between", fill)
    monkeypatch.setattr(Axes, "legend", legend)
    maze = _seeds_folder(tmp_path / "maze", MAZE, finals=(0.0, 100.0, 0.0))  # a spread past both bounds
    plot_sweep(maze, tmp_path / "plots")
    assert bands and all(low.min() >= 0.0 and high.max() <= 100.0 for low, high in bands)
    assert any("enoto-lapo (n = 3)" in labels for labels in legends)  # the method, not the folder's name


def test_legends_name_methods_and_a_band_shows_no_score_that_no_seed_had(tmp_path, monkeypatch):
    from matplotlib.axes import Axes

    from enoto.views.plotting import plot_sweep

    bands, legends = [], []
    original_fill, original_legend = Axes.fill_between, Axes.legend
    monkeypatch.setattr(
        Axes, "fill_between", lambda ax, x, lo, hi, **k: bands.append((lo, hi)) or original_fill(ax, x, lo, hi, **k)
    )
    monkeypatch.setattr(
        Axes,
        "legend",
        lambda ax, *a, **k: legends.append(ax.get_legend_handles_labels()[1]) or original_legend(ax, *a, **k),
    )
    cql = _seeds_folder(tmp_path / "a", HOPPER, finals=(-5.0, -5.0, 60.0))  # skewed: mean − std is −13.9
    also = _seeds_folder(tmp_path / "b", HOPPER, finals=(30.0, 31.0))
    lapo = _seeds_folder(tmp_path / "c", MAZE, finals=(0.0, 100.0))
    plot_sweep([cql, also], tmp_path / "plots")
    curve_legends = [labels for labels in legends if any("(n = " in label for label in labels)]
    assert ["cql-sac (a) (n = 3)", "cql-sac (b) (n = 2)"] in curve_legends  # one method: the folders tell them apart
    finals = [(float(np.min(lo)), float(np.max(hi))) for lo, hi in bands]
    assert min(lo for lo, _ in finals) == pytest.approx(-5.0)  # within the seeds' range, below 0 where a seed is
    legends.clear()
    plot_sweep([cql, lapo], tmp_path / "plots2")
    assert any(set(labels) >= {"cql-sac (n = 3)", "enoto-lapo (n = 2)"} for labels in legends)


def test_one_seed_is_not_called_a_spread_and_an_unevaluated_run_says_so(tmp_path, monkeypatch):
    from matplotlib.axes import Axes

    from enoto.views.plotting import plot_run, plot_sweep

    titles, texts = [], []
    original_title, original_text = Axes.set_title, Axes.text
    monkeypatch.setattr(Axes, "set_title", lambda ax, t, *a, **k: titles.append(t) or original_title(ax, t, *a, **k))
    monkeypatch.setattr(
        Axes, "text", lambda ax, x, y, s, *a, **k: texts.append(s) or original_text(ax, x, y, s, *a, **k)
    )
    one = _run_folder(tmp_path / "one")
    plot_sweep(one, tmp_path / "plots")
    assert any(t.endswith("(one seed)") for t in titles) and not any("over seeds" in t for t in titles)
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "config.json").write_text((one / "config.json").read_text())
    (empty / "metrics.jsonl").write_text("")
    plot_run(empty)
    assert "no evaluation yet" in texts


def test_folders_of_one_runs_seeds_are_one_label_whose_name_no_other_folder_has(tmp_path):
    """`enoto pretrain --seed S` folders (names ending in their seeds, settings the same) pool their
    seeds under one label; where that label's name (``x``) is another folder's, of other settings,
    the group is named by its folders' names, so that the two never pool."""
    from enoto.views.plotting import plot_sweep

    seeds = [_run_folder(tmp_path / f"x-seed{s}", seed=s, final=40.0 + s) for s in (0, 1)]
    other = _run_folder(tmp_path / "x", seed=0)
    config = json.loads((other / "config.json").read_text())
    config["run"]["online_steps"] += 1  # other settings, the same method
    (other / "config.json").write_text(json.dumps(config))
    rows = plot_sweep([*seeds, other], tmp_path / "plots")["rows"]
    assert sorted((r["label"], r["seeds"]) for r in rows) == [("cql-sac (x)", 1), ("cql-sac (x-seed0, x-seed1)", 2)]
    rows = plot_sweep(seeds, tmp_path / "alone")["rows"]
    assert [(r["label"], r["seeds"]) for r in rows] == [("cql-sac", 2)]

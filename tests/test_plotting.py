"""The score table's per-seed scores, against hand-made learning curves."""

import math

from enoto.plotting import _score_row, _seed_scores


def test_seed_scores_read_the_switch_the_end_and_the_best():
    pretrained = [(-1000, 10.0), (0, 20.0), (1000, 5.0), (2000, 8.0), (3000, 12.0), (4000, 30.0), (5000, 25.0)]
    scratch = [(1000, 3.0), (2000, 1.0), (3000, 0.5), (8000, 9.0)]
    scores = _seed_scores([pretrained, scratch], learning_starts=1000)
    assert math.isnan(_seed_scores([[(0, 2.0), *scratch]], pretrained=False)["offline"][0])  # step 0: untrained
    assert scores["offline"][0] == 20.0 and math.isnan(scores["offline"][1])
    assert scores["early_min"] == [5.0, 1.0]  # first quarter: steps ≤ 1250, and ≤ 2000
    assert scores["late_mean"] == [(12.0 + 30.0 + 25.0) / 3, 9.0]  # steps ≥ 2500, and ≥ 4000
    assert scores["final"] == [25.0, 9.0] and scores["best"] == [30.0, 9.0]


def test_best_counts_only_evaluations_after_updates_start():
    scores = _seed_scores([[(0, 40.0), (1000, 40.0), (2000, 10.0), (3000, 12.0)]], learning_starts=1000)
    assert scores["best"] == [12.0]


def test_score_row_is_mean_and_std_over_seeds_and_blank_without_an_offline_phase():
    row = _score_row("X", "d", _seed_scores([[(1000, 2.0), (2000, 4.0)], [(1000, 6.0), (2000, 8.0)]]))
    assert row["seeds"] == 2 and row["final_mean"] == 6.0 and row["final_std"] == 2.0
    assert row["offline_mean"] is None and row["early_min_mean"] == 4.0


def test_a_run_curve_is_titled_by_method_dataset_and_seed(tmp_path):
    import json

    from enoto.methods import build_run_config
    from enoto.plotting import _run_title

    run = build_run_config("cql-sac", "Hopper-v5", "data/hopper-medium-v5.hdf5", seed=2, preset="smoke")
    (tmp_path / "config.json").write_text(json.dumps({"run": run.to_json()}))
    assert _run_title(tmp_path) == "cql-sac on hopper-medium-v5 (Hopper-v5), seed 2"
    assert _run_title(tmp_path / "nowhere") == "nowhere"

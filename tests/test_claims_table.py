"""The claims' verdict rules (docs/results/cpu-claims.md, "The verdicts at five seeds"), as
benchmarks/long/claims_table.py applies them."""

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks" / "long"))

import claims_table as ct  # noqa: E402


def test_a_drop_holds_only_above_zero_and_delta_and_is_refuted_below_delta():
    assert ct.drop_present((5.8, 2.7, 8.9), delta=3.2) == "holds"
    assert ct.drop_present((2.0, 0.5, 3.5), delta=3.2) == "not decided"  # above 0, mean below δ
    assert ct.drop_present((1.0, -1.0, 3.0), delta=3.2) == "not reproduced"  # the whole interval below δ
    assert ct.drop_present((4.0, -1.0, 9.0), delta=3.2) == "not decided"


def test_no_drop_holds_below_delta_and_is_refuted_above_it():
    assert ct.no_drop((-2.1, -3.7, -0.5), delta=3.2) == "holds"
    assert ct.no_drop((6.0, 4.0, 8.0), delta=3.2) == "not reproduced"
    assert ct.no_drop((3.0, 1.0, 5.0), delta=3.2) == "not decided"


def test_better_reads_the_probability_of_improvement_against_one_half():
    assert ct.better((0.9, 0.6, 1.0)) == "holds"
    assert ct.better((0.1, 0.0, 0.4)) == "not reproduced"
    assert ct.better((0.56, 0.0, 1.0)) == "not decided"


def test_seeds_needed_follow_the_normal_approximation():
    # difference 3, pooled std 6: 2 (2.8 · 6 / 3)² = 62.72 a side
    x, y = [0.0, 6.0 * math.sqrt(2)], [3.0, 3.0 + 6.0 * math.sqrt(2)]
    assert math.isclose(ct.seeds_needed_welch(x, y), 2 * (2.8 * 6 / 3) ** 2)
    assert math.isclose(ct.seeds_needed_paired([1.0, 3.0], bound=0.0), (2.8 * math.sqrt(2) / 2) ** 2)
    assert ct.seeds_needed_welch([1.0, 2.0], [1.0, 2.0]) == math.inf


def test_pairs_name_which_label_is_judged_above_which():
    import pytest

    assert ct.parse_pairs("A+B>A, C > D") == [("A+B", "A"), ("C", "D")] and ct.parse_pairs("") == []
    for bad in ("A", "A>", "A>B>C"):
        with pytest.raises(SystemExit):
            ct.parse_pairs(bad)

"""Comparing two sets of runs against their run-to-run spread (analysis.ensemble)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heapflow.analysis import compare_sets


def rows(values, key="A"):
    return [{key: v} for v in values]


def test_same_distribution_agrees_and_shifted_one_does_not():
    rng = np.random.default_rng(3)
    a = rng.normal(0.05, 0.004, 6)
    b = rng.normal(0.05, 0.004, 6)
    same = compare_sets(rows(a), rows(b), ["A"])["A"]
    assert same["agree"] is True and same["p"] > 0.05
    far = compare_sets(rows(a), rows(b + 0.02), ["A"])["A"]  # five sds apart
    assert far["agree"] is False and far["p"] < 1e-3
    assert far["ratio"] > 3.0


def test_figures_match_a_hand_computation():
    a, b = [1.0, 2.0, 3.0], [2.0, 4.0]
    r = compare_sets(rows(a), rows(b), ["A"])["A"]
    assert r["mean_a"] == pytest.approx(2.0) and r["mean_b"] == pytest.approx(3.0)
    assert r["sd_a"] == pytest.approx(1.0) and r["sd_b"] == pytest.approx(math.sqrt(2.0))
    pooled = math.sqrt((2 * 1.0 + 1 * 2.0) / 3)
    assert r["pooled_sd"] == pytest.approx(pooled)
    assert r["ratio"] == pytest.approx(1.0 / pooled)
    # Welch: t = -1 / sqrt(1/3 + 2/2); dof from Welch-Satterthwaite
    va, vb = 1.0 / 3, 2.0 / 2
    t = -1.0 / math.sqrt(va + vb)
    dof = (va + vb) ** 2 / (va**2 / 2 + vb**2 / 1)
    from scipy import stats

    assert r["p"] == pytest.approx(2 * stats.t.sf(abs(t), dof))


def test_non_finite_runs_are_left_out_and_single_runs_give_no_verdict():
    r = compare_sets([{"C": 0.1}, {"C": float("nan")}], [{"C": 0.11}, {"C": 0.12}], ["C"])["C"]
    assert r["n_a"] == 1 and r["n_b"] == 2
    assert r["mean_a"] == pytest.approx(0.1)
    assert math.isnan(r["p"]) and r["agree"] is None
    missing = compare_sets([{}], [{"C": 1.0}], ["C"])["C"]
    assert missing["n_a"] == 0 and math.isnan(missing["mean_a"])


def test_bad_alpha_is_refused():
    with pytest.raises(ValueError, match="alpha"):
        compare_sets(rows([1, 2]), rows([1, 2]), ["A"], alpha=1.5)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3), min_size=2, max_size=6),
       st.lists(st.floats(-1e3, 1e3), min_size=2, max_size=6),
       st.floats(-1e3, 1e3))
def test_shifting_both_sets_changes_nothing_but_the_means(a, b, shift):
    r0 = compare_sets(rows(a), rows(b), ["A"])["A"]
    r1 = compare_sets(rows([x + shift for x in a]), rows([x + shift for x in b]), ["A"])["A"]
    assert r1["diff"] == pytest.approx(r0["diff"], abs=1e-6)
    assert r1["sd_a"] == pytest.approx(r0["sd_a"], abs=1e-6)
    if r0["pooled_sd"] > 1e-3:
        assert r1["p"] == pytest.approx(r0["p"], abs=1e-6)


def test_sets_without_scatter_agree_only_when_equal():
    same = compare_sets(rows([0.1, 0.1, 0.1]), rows([0.1, 0.1]), ["A"])["A"]
    assert same["agree"] is True and same["ratio"] == 0.0
    apart = compare_sets(rows([0.1, 0.1]), rows([0.2, 0.2]), ["A"])["A"]
    assert apart["agree"] is False and math.isinf(apart["ratio"])

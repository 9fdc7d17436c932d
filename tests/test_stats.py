"""scripts/stats.py against values worked out by hand: the interquartile
mean, the probability of improvement, stratified-bootstrap intervals (against
the exact bootstrap distribution, enumerated), the verdicts and the flatness
number."""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))

import stats  # noqa: E402


def test_iqm_cuts_a_quarter_of_the_runs_from_each_end():
    assert stats.iqm([1, 2, 3, 4]) == 2.5  # cuts 1 each side: mean of 2, 3
    assert stats.iqm([10, 1, 2, 3, 4, 100, 5, 6]) == 4.5  # sorted 1..6, 10, 100: mean of 3, 4, 5, 6
    assert stats.iqm([7, -1, 3]) == 3.0  # floor(3 / 4) = 0 cut: the plain mean
    assert stats.iqm([0, 1, 2, 3, 50]) == 2.0  # 5 seeds: cuts 1 each side
    # Two tasks: the IQM is over every run of every task together.
    assert stats.iqm([[1, 5], [2, 6], [3, 7], [4, 8]]) == 4.5


def test_probability_of_improvement_counts_pairs_and_ties_half():
    # pairs (1,2)=0, (1,0)=1, (2,2)=1/2, (2,0)=1 -> 2.5 / 4
    assert stats.probability_of_improvement([1, 2], [2, 0]) == 0.625
    assert stats.probability_of_improvement([5, 6], [1, 2]) == 1.0
    assert stats.probability_of_improvement([3, 3], [3, 3]) == 0.5
    # Averaged over tasks: task 0 gives 1, task 1 gives 0.
    assert stats.probability_of_improvement([[5, 0], [6, 0]], [[1, 9], [2, 9]]) == 0.5
    with pytest.raises(ValueError, match="x has 2 tasks and y 1"):
        stats.probability_of_improvement([[1, 2]], [1])


def test_bootstrap_interval_matches_the_exact_bootstrap_distribution():
    scores = [1.0, 2.0, 3.0, 4.0, 5.0]
    # Every one of the 5^5 resamples is equally likely: their means' quantiles.
    exact = np.array([np.mean(c) for c in itertools.product(scores, repeat=5)])
    low, high = np.quantile(exact, [0.025, 0.975])
    got = stats.bootstrap_interval(scores, stats.mean, reps=20000, seed=7)
    assert got[0] == pytest.approx(low, abs=0.1) and got[1] == pytest.approx(high, abs=0.1)
    assert (low, high) == pytest.approx((1.8, 4.2), abs=1e-9)  # hand check: 9/5 and 21/5


def test_bootstrap_is_stratified_by_task_and_fixed_by_its_seed():
    # Each task is constant: a resample within tasks never changes the mean,
    # where pooling the six runs would.
    table = [[0.0, 10.0], [0.0, 10.0], [0.0, 10.0]]
    assert stats.bootstrap_interval(table, stats.mean, reps=500) == (5.0, 5.0)
    scores = [0.3, 1.9, 2.2, 2.5, 4.0, 7.1, 9.4]
    draw = stats.bootstrap_interval(scores, stats.mean, seed=3)
    assert draw == stats.bootstrap_interval(scores, stats.mean, seed=3)
    assert draw != stats.bootstrap_interval(scores, stats.mean, seed=4)


def test_comparison_verdicts_read_the_interval_of_the_difference():
    ahead = stats.compare([10, 11, 12, 13, 14], [0, 1, 2, 3, 4], reps=2000)
    assert ahead.verdict == "holds"
    assert ahead.difference.value == 10.0
    assert (ahead.improvement.value, ahead.improvement.low, ahead.improvement.high) == (1.0, 1.0, 1.0)
    behind = stats.compare([0, 1, 2, 3, 4], [10, 11, 12, 13, 14], reps=2000)
    assert behind.verdict == "reversed" and behind.improvement.value == 0.0
    mixed = stats.compare([0, 5, 1, 6, 2], [1, 4, 2, 5, 3], reps=2000)
    assert mixed.verdict == "not resolved"
    assert mixed.difference.low < 0 < mixed.difference.high
    # A resample of [1, 2, 3, 4] with three or four 1s has IQM 1: probability
    # 13/256 > 2.5%, so the interval's low end is 1 (and, mirrored, 4 its high).
    assert stats.estimate_iqm([1, 2, 3, 4]).text() == "2.50 [1.00, 4.00]"


def test_flatness_is_the_rise_over_the_last_fifth_against_the_seed_spread():
    steps = np.arange(0, 10001, 1000.0)
    rising = np.vstack([steps / 1000 + offset for offset in (-0.5, 0.0, 0.5)])
    f = stats.flatness(steps, rising)
    assert f.window == (8000.0, 10000.0)
    assert f.change == pytest.approx(2.0)  # slope 1 per 1,000 steps over 2,000 steps
    assert f.spread == pytest.approx(0.5)  # per-seed window means 8.5, 9, 9.5: sd 0.5
    assert not f.flat
    level = np.vstack([np.full(steps.size, 20.0) + offset for offset in (-0.5, 0.0, 0.5)])
    level[:, -1] += 0.1  # a small last wiggle stays within the spread
    assert stats.flatness(steps, level).flat


def test_dips_count_the_seeds_that_collapse_after_the_first_fifth_and_recover():
    steps = np.arange(0, 10001, 500.0)
    steady = np.full(steps.size, 20.0)
    collapse = steady.copy()
    collapse[15] = -30.0  # at 7,500 steps, then back to 20
    early = steady.copy()
    early[1] = 0.0  # at 500 steps: still the first fifth, not counted
    d = stats.dips(steps, np.vstack([steady, collapse, early]))
    assert (d.seeds, d.judged, d.worst) == (1, 3, -30.0)
    assert d.text() == "1 of 3 (worst -30.0)"
    # Exactly half the final level is not a dip; a final level at or below 0 is not judged.
    half = steady.copy()
    half[12] = 10.0
    assert stats.dips(steps, np.vstack([half])).seeds == 0
    d = stats.dips(steps, np.vstack([steady, np.full(steps.size, -5.0)]))
    assert (d.seeds, d.judged, d.worst) == (0, 1, 20.0)
    assert stats.dips(steps, np.vstack([np.full(steps.size, -5.0)])).text() == "-"


def test_bad_tables_are_clear_errors():
    with pytest.raises(ValueError, match="at least one run"):
        stats.iqm([])
    with pytest.raises(ValueError, match="finite"):
        stats.iqm([1.0, float("nan")])
    with pytest.raises(ValueError, match="one curve per seed over 3 steps"):
        stats.flatness([0, 1, 2], [[1, 2]])
    with pytest.raises(ValueError, match="one curve per seed over 3 steps"):
        stats.dips([0, 1, 2], [[1, 2]])


def test_an_interval_bound_that_rounds_to_zero_keeps_its_sign():
    # A "holds" verdict whose lower bound is 0.003 read "[0.00, 0.75]".
    assert stats.Estimate(0.49, 0.003, 0.75, 5).text() == "0.49 [0.003, 0.75]"
    assert stats.Estimate(-0.2, -0.0004, 0.1, 5).text() == "-0.20 [-0.0004, 0.10]"
    # A bound far below the last digit (a probe's R² gain from a feature the
    # observation already holds) read "-0.000000".
    assert stats.Estimate(-0.0, -1.2e-6, -3e-8, 5).text() == "-0.00 [-1e-06, -3e-08]"
    assert stats.Estimate(0.5, 0.00004, 0.9, 5).text() == "0.50 [0.00004, 0.90]"
    # An exact 0 (a probability of improvement) stays as it was.
    assert stats.Estimate(0.12, 0.0, 0.4, 5).text() == "0.12 [0.00, 0.40]"


def test_the_rliable_crosscheck_reads_last_10_means_and_says_what_it_lacks(tmp_path):
    import crosscheck_rliable

    for seed, level in enumerate([18.0, 19.0]):
        run = tmp_path / "convergence" / "ddpg" / str(seed)
        run.mkdir(parents=True)
        (run / "summary.json").write_text("{}")
        rows = "".join(f"{200 * (k + 1)},{level - 5.0 if k < 2 else level}\n" for k in range(12))
        (run / "metrics.csv").write_text("step,avg_reward\n" + rows)
    scores, subjects = crosscheck_rliable.learners(tmp_path, "convergence")
    assert list(scores) == ["ddpg"] and scores["ddpg"].tolist() == [18.0, 19.0]  # the first 2 of 12 are cut
    assert subjects == []  # ConComm, the subject, has no runs here
    with pytest.raises(SystemExit, match="no experiments"):
        crosscheck_rliable.learners(tmp_path, "no-such-experiment")
    try:
        import rliable  # noqa: F401
    except ImportError:
        with pytest.raises(SystemExit, match="rliable is not importable"):
            crosscheck_rliable.main(["--results", str(tmp_path)])

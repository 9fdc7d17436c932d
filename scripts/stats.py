"""Statistics of the report: interquartile mean, stratified-bootstrap
confidence intervals and the probability of improvement over seeds.

These are the aggregate metrics of the rliable protocol (Agarwal et al.,
"Deep Reinforcement Learning at the Edge of the Statistical Precipice",
NeurIPS 2021), written here from their definitions in a few lines of NumPy
rather than taken from the ``rliable`` package, whose dependencies (arch,
scipy, pandas, seaborn) the test venv does not otherwise need:

* **interquartile mean (IQM)**: the mean of the middle half of all runs,
  after cutting ``floor(n / 4)`` runs from each end of the sorted scores
  (``scipy.stats.trim_mean(x, 0.25)``, which is what rliable calls);
* **stratified bootstrap**: each resample draws, task by task, as many runs
  as that task has, with replacement, from that task's runs only; the
  interval is the percentile interval (2.5% and 97.5% quantiles for 95%);
* **probability of improvement** ``P(X > Y)``: for each task, the share of
  pairs ``(x_i, y_j)`` of X's and Y's runs with ``x_i > y_j``, ties counting
  one half (the Mann-Whitney U statistic over ``n m``), averaged over tasks.

A *score table* is an array of shape ``(runs, tasks)``: one row per training
seed, one column per task (a map, a scenario); most experiments here are
one task. Every random draw comes from ``numpy.random.default_rng(seed)``,
so a report is the same from the same runs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: bootstrap resamples per interval; rliable's default is 50,000, which the
#: report does not need for two decimals (the interval's ends move by under
#: 0.01 from 2,000 to 50,000 resamples on our tables).
REPS = 5000
CONFIDENCE = 0.95


def as_table(scores) -> np.ndarray:
    """``scores`` as a float array of shape (runs, tasks): a 1-D list is one
    task. Raises ValueError on an empty table or a NaN."""
    table = np.asarray(scores, dtype=float)
    if table.ndim == 1:
        table = table[:, None]
    if table.ndim != 2 or table.shape[0] == 0 or table.shape[1] == 0:
        raise ValueError(f"expected a (runs, tasks) table of scores with at least one run, got shape {table.shape}")
    if not np.isfinite(table).all():
        raise ValueError("scores must be finite; got a NaN or an infinity")
    return table


def _iqm(tables: np.ndarray) -> np.ndarray:
    """IQM of each table of a stack ``(..., runs, tasks)``."""
    values = np.sort(tables.reshape(tables.shape[:-2] + (-1,)), axis=-1)
    cut = int(0.25 * values.shape[-1])
    return values[..., cut : values.shape[-1] - cut].mean(-1)


def _mean(tables: np.ndarray) -> np.ndarray:
    return tables.reshape(tables.shape[:-2] + (-1,)).mean(-1)


def _improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) of each pair of tables of two stacks ``(..., runs, tasks)``."""
    a, b = x[..., :, None, :], y[..., None, :, :]
    pairs = (a > b) + 0.5 * (a == b)  # (..., runs_x, runs_y, tasks)
    return pairs.mean(axis=(-3, -2)).mean(-1)


def iqm(scores) -> float:
    """Interquartile mean of every run of every task: the mean after cutting
    ``floor(n / 4)`` of the ``n`` scores from each end."""
    return float(_iqm(as_table(scores)))


def mean(scores) -> float:
    return float(_mean(as_table(scores)))


def probability_of_improvement(x, y) -> float:
    """``P(X > Y)``: per task, the share of (x run, y run) pairs where x's
    score is higher (ties count 1/2), averaged over tasks."""
    x, y = as_table(x), as_table(y)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"x has {x.shape[1]} tasks and y {y.shape[1]}; expected the same tasks")
    return float(_improvement(x, y))


def iqm_difference(x, y) -> float:
    return iqm(x) - iqm(y)


#: The statistics above on stacks of resampled tables, all resamples at once.
_BATCHED: dict[Callable, Callable] = {
    iqm: _iqm,
    mean: _mean,
    probability_of_improvement: _improvement,
    iqm_difference: lambda x, y: _iqm(x) - _iqm(y),
}


def resample(table: np.ndarray, rng: np.random.Generator, reps: int = 1) -> np.ndarray:
    """``reps`` stratified bootstrap resamples, shape ``(reps, runs, tasks)``:
    each task's runs drawn with replacement from that task's own runs."""
    runs, tasks = table.shape
    rows = rng.integers(0, runs, size=(reps, runs, tasks))
    return table[rows, np.arange(tasks)]


def percentile_interval(samples: np.ndarray, confidence: float = CONFIDENCE) -> tuple[float, float]:
    tail = (1.0 - confidence) / 2.0
    low, high = np.quantile(samples, [tail, 1.0 - tail])
    return float(low), float(high)


def _statistic_of_stack(statistic: Callable, *stacks: np.ndarray) -> np.ndarray:
    if statistic in _BATCHED:
        return _BATCHED[statistic](*stacks)
    return np.array([statistic(*(s[i] for s in stacks)) for i in range(stacks[0].shape[0])])


def bootstrap_interval(
    scores, statistic: Callable[[np.ndarray], float] = iqm, *, reps: int = REPS, seed: int = 0
) -> tuple[float, float]:
    """The 95% stratified-bootstrap percentile interval of ``statistic``."""
    table = as_table(scores)
    rng = np.random.default_rng(seed)
    return percentile_interval(_statistic_of_stack(statistic, resample(table, rng, reps)))


def paired_bootstrap(
    x, y, statistic: Callable[[np.ndarray, np.ndarray], float], *, reps: int = REPS, seed: int = 0
) -> tuple[float, float]:
    """The 95% interval of a two-sample ``statistic(x, y)``, resampling x's
    and y's runs independently (stratified by task) in each repetition."""
    x, y = as_table(x), as_table(y)
    rng = np.random.default_rng(seed)
    return percentile_interval(_statistic_of_stack(statistic, resample(x, rng, reps), resample(y, rng, reps)))


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its 95% stratified-bootstrap interval."""

    value: float
    low: float
    high: float
    runs: int

    def text(self, digits: int = 2) -> str:
        """``value [low, high]``; a bound that is not 0 but rounds to it
        gets the digits that show its sign, since a verdict reads whether
        the interval excludes 0 (``[0.003, 0.75]`` holds, ``[0.00, 0.75]``
        would look as if it did not)."""
        return f"{self.value:.{digits}f} [{_bound(self.low, digits)}, {_bound(self.high, digits)}]"


def _bound(value: float, digits: int) -> str:
    shown = digits
    while value != 0 and round(value, shown) == 0 and shown < digits + 3:
        shown += 1
    if value != 0 and round(value, shown) == 0:
        # Below a thousandth of the last digit shown: powers of ten read
        # better than a row of zeros ("-0.000000" for -3e-8).
        return f"{value:.0e}"
    return f"{value:.{shown}f}"


def estimate_iqm(scores, *, reps: int = REPS, seed: int = 0) -> Estimate:
    table = as_table(scores)
    low, high = bootstrap_interval(table, iqm, reps=reps, seed=seed)
    return Estimate(iqm(table), low, high, table.shape[0])


@dataclass(frozen=True)
class Comparison:
    """X against Y: the IQM difference and P(X > Y), each with its interval,
    and the verdict those intervals allow."""

    difference: Estimate
    improvement: Estimate

    @property
    def verdict(self) -> str:
        """``holds`` when the difference's interval lies above 0, ``reversed``
        when it lies below, else ``not resolved``."""
        if self.difference.low > 0:
            return "holds"
        if self.difference.high < 0:
            return "reversed"
        return "not resolved"


def compare(x, y, *, reps: int = REPS, seed: int = 0) -> Comparison:
    """X against Y over their runs (the rows of two score tables with the
    same tasks): IQM(X) - IQM(Y) and P(X > Y) with 95% intervals."""
    x, y = as_table(x), as_table(y)
    low, high = paired_bootstrap(x, y, iqm_difference, reps=reps, seed=seed)
    difference = Estimate(iqm_difference(x, y), low, high, min(x.shape[0], y.shape[0]))
    low, high = paired_bootstrap(x, y, probability_of_improvement, reps=reps, seed=seed + 1)
    improvement = Estimate(probability_of_improvement(x, y), low, high, min(x.shape[0], y.shape[0]))
    return Comparison(difference, improvement)


@dataclass(frozen=True)
class Flatness:
    """Whether a learning curve has levelled off: the change of the mean
    curve over the last ``share`` of the budget (a least-squares line's rise
    across that window), against the spread over seeds of each seed's mean
    over the same window (their standard deviation, ddof 1). Flat when the
    change is within that spread."""

    change: float
    spread: float
    window: tuple[float, float]

    @property
    def flat(self) -> bool:
        return abs(self.change) <= self.spread


def _seed_curves(steps, curves) -> tuple[np.ndarray, np.ndarray]:
    """``steps`` and ``curves`` (one row per seed over those steps) as float
    arrays, or a ``ValueError`` that names the shapes."""
    steps = np.asarray(steps, dtype=float)
    curves = np.asarray(curves, dtype=float)
    if curves.ndim != 2 or curves.shape[1] != steps.size or steps.size == 0:
        raise ValueError(f"expected one curve per seed over {steps.size} steps, got shape {curves.shape}")
    return steps, curves


def flatness(steps, curves, share: float = 0.2) -> Flatness:
    """``curves`` is one row per seed of the evaluations at ``steps``; the
    window is the evaluations at or after ``(1 - share)`` of the last step."""
    steps, curves = _seed_curves(steps, curves)
    start = (1.0 - share) * steps[-1]
    window = steps >= start
    xs, mean_curve = steps[window], curves[:, window].mean(0)
    if xs.size >= 2:
        slope = np.polyfit(xs, mean_curve, 1)[0]
        change = float(slope * (xs[-1] - xs[0]))
    else:
        change = 0.0
    per_seed = curves[:, window].mean(1)
    spread = float(per_seed.std(ddof=1)) if per_seed.size > 1 else 0.0
    return Flatness(change, spread, (float(xs[0]), float(xs[-1])))


@dataclass(frozen=True)
class Dips:
    """Collapses that a curve recovers from, which a mean over its last
    evaluations hides: a seed dips when one of its evaluations after the
    first ``skip`` of the budget falls below ``fraction`` of its own final
    level (the mean of its last ``last`` evaluations). Seeds whose final
    level is not above 0 cannot be judged by that rule and are left out of
    ``judged``."""

    seeds: int
    judged: int
    worst: float

    def text(self) -> str:
        return f"{self.seeds} of {self.judged} (worst {self.worst:.1f})" if self.judged else "-"


def dips(steps, curves, *, skip: float = 0.2, fraction: float = 0.5, last: int = 10) -> Dips:
    """``curves`` is one row per seed of the evaluations at ``steps``."""
    steps, curves = _seed_curves(steps, curves)
    after = curves[:, steps >= skip * steps[-1]]
    final = curves[:, -last:].mean(1)
    judged = final > 0
    dipped = (after < fraction * final[:, None]).any(1) & judged
    worst = float(after[judged].min()) if judged.any() else float("nan")
    return Dips(int(dipped.sum()), int(judged.sum()), worst)

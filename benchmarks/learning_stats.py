"""
The learning report's formulas, each written once (``learning_report.py``, ``paper_budget.py`` and ``aggregates.py``
import them): what one run's evaluations say (its first, final and average score, the window of its last
evaluations, its value at a step), and what the runs of a method say (mean ± standard error over seeds, the
difference of two methods with its verdict, the mean of per-seed differences).

A run is a cell's dict (a results file's, or a running cell's read from its checkpoint): ``timesteps`` and, at each
of them, ``normalized_score`` and ``q_value``.
"""

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

Cell = Mapping[str, Any]
Measure = Callable[[Sequence[float]], float]


def first(series: Sequence[float]) -> float:
    """A run's first evaluation (how fast learning starts)."""
    return float(series[0])


def final(series: Sequence[float]) -> float:
    """A run's last evaluation: the score of the report's headline table and of its verdicts."""
    return float(series[-1])


def average(series: Sequence[float]) -> float:
    """The mean over a run's evaluations (the area under its learning curve)."""
    return float(np.mean(series))


def per_run(cells: Sequence[Cell], measure: Measure, key: str = "normalized_score", last: int = 0) -> list[float]:
    """
    ``measure`` of each run's series, for the runs that have one.

    :param cells: the runs
    :param measure: series -> value (``first``, ``final``, ``average``, ``min``)
    :param key: the series: ``normalized_score`` or ``q_value``
    :param last: measure only the last ``last`` evaluations of each run (0: all of them)
    :return: one value per run with a non-empty series, in the order of ``cells``
    """
    return [float(measure(cell[key][-last:] if last else cell[key])) for cell in cells if cell[key]]


def series_at(cell: Cell, key: str = "normalized_score") -> dict[int, float]:
    """A run's ``key`` (score or Q) by evaluation step, as far as the series goes."""
    return dict(zip(cell["timesteps"][: len(cell[key])], cell[key], strict=True))


def value_at(cell: Cell, step: int, key: str = "normalized_score") -> float | None:
    """A run's ``key`` at its evaluation of ``step``; None where it has none."""
    return series_at(cell, key).get(step)


def values_at(cells: Sequence[Cell], step: int, key: str = "normalized_score") -> list[float]:
    """Each run's ``key`` at its evaluation of ``step``, for the runs that have one."""
    return [value for cell in cells if (value := value_at(cell, step, key)) is not None]


def standard_error(values: np.ndarray, axis: int = 0) -> Any:
    """The standard error of the mean along ``axis`` (sample standard deviation, ``ddof=1``, over sqrt(n))."""
    return values.std(axis=axis, ddof=1) / np.sqrt(values.shape[axis])


def mean_se(values: Sequence[float]) -> tuple[float, float]:
    """The mean and its standard error (NaN with fewer than 2 values)."""
    array = np.asarray(values, dtype=float)
    se = float(standard_error(array)) if len(array) > 1 else float("nan")
    return float(array.mean()), se


def format_runs(values: Sequence[float], seeds: int) -> str:
    """
    Mean ± standard error over the runs, as the report's tables write it, with the number of runs where some of
    the ``seeds`` are missing; "missing" without a run.
    """
    if not values:
        return "missing"
    if len(values) == 1:
        return f"{values[0]:.1f} (1/{seeds} seeds)"
    mean, se = mean_se(values)
    missing = "" if len(values) >= seeds else f" ({len(values)}/{seeds} seeds)"
    return f"{mean:.1f} ± {se:.1f}{missing}"


def delta_se(ours: Sequence[float], theirs: Sequence[float]) -> tuple[float, float]:
    """Difference of the means (``ours`` minus ``theirs``) and their combined standard error (NaN with fewer than 2 a side)."""
    (mean_a, se_a), (mean_b, se_b) = mean_se(ours), mean_se(theirs)
    return mean_a - mean_b, float(np.hypot(se_a, se_b))


def difference(ours: Sequence[float], theirs: Sequence[float]) -> str:
    """
    Difference of the means (``ours`` minus ``theirs``) ± their combined standard error, with its verdict: win / loss
    where it is more than two combined standard errors from 0, tie otherwise (the rule of docs/moorl.md's verdicts);
    "missing" where a side has no run.
    """
    if not ours or not theirs:
        return "missing"
    delta, se = delta_se(ours, theirs)
    if min(len(ours), len(theirs)) < 2:
        return f"{delta:+.1f} (too few seeds for an error)"
    verdict = "win" if delta > 2 * se else "loss" if delta < -2 * se else "tie"
    return f"{delta:+.1f} ± {se:.1f} ({verdict})"


def paired_difference(pairs: Sequence[tuple[float, float]]) -> str:
    """The mean of the per-seed differences ± their standard error (none with one pair), and how many pairs."""
    if not pairs:
        return "—"
    differences = [ours - theirs for ours, theirs in pairs]
    if len(differences) == 1:
        return f"{differences[0]:+.1f} (n = 1)"
    mean, se = mean_se(differences)
    return f"{mean:+.1f} ± {se:.1f} (n = {len(differences)})"


def curves(cells: Sequence[Cell], key: str = "normalized_score") -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """
    The runs' mean curve of ``key`` and its standard error at each evaluation (0 with one run), over the evaluations
    every run has.

    :return: the steps, the mean, the standard error, the number of runs
    """
    length = min(len(cell[key]) for cell in cells)
    steps = np.asarray(cells[0]["timesteps"][:length])
    values = np.asarray([cell[key][:length] for cell in cells], dtype=float)
    mean = values.mean(axis=0)
    se = standard_error(values) if len(cells) > 1 else np.zeros_like(mean)
    return steps, mean, se, len(cells)

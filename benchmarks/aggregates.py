"""
Aggregate statistics over tasks for the learning benchmark (issue #38), with rliable: the interquartile mean, mean,
median and optimality gap with stratified bootstrap confidence intervals, performance profiles and the probability of
improvement, as "Deep Reinforcement Learning at the Edge of the Statistical Precipice" (Agarwal et al., NeurIPS 2021,
https://arxiv.org/abs/2108.13264) recommends for few runs over many tasks.

The score of a run is its final evaluation, the score of the report's headline table and of its verdicts, so that the
aggregates restate those verdicts over tasks rather than measure something else. rliable takes it as a fraction of the
D4RL normalisation (1 = the dataset's ``ref_max_score``), which the optimality gap (threshold 1) and the profiles'
thresholds assume; the tables and figures show it x100, as the rest of the report.
"""

import contextlib
import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from learning_stats import final

METRICS = ("IQM", "mean", "median", "optimality gap")
CONFIDENCE = 0.95
# Bootstrap replications: rliable's default for profiles (2,000) and the paper's notebooks' for the probability of
# improvement, whose statistic (a Mann-Whitney U per task) is the slow one; 10,000 for the aggregate metrics (rliable's
# default is 50,000: about 35 s per method here, for the second decimal of a CI's bound)
INTERVAL_REPS = 10_000
PROFILE_REPS = 2_000
IMPROVEMENT_REPS = 2_000
SEED = 0
INSTALL = "pip install -e '.[plots]'"


@dataclass(frozen=True)
class Aggregate:
    """
    A group of tasks whose runs are aggregated (one table and two figures).

    :param title: the subsection's heading
    :param tasks: its tasks
    :param methods: the methods to aggregate; those without a finished cell on every (task, seed) are left out, and
        the report says which cells they miss (a score matrix must be complete: runs x tasks)
    :param seeds: the seeds of a complete matrix (the runs)
    :param pairs: (X, Y): the probability that X improves on Y, where both are complete
    :param name: stem of its figures' file names
    :param note: a sentence the table opens with (why these tasks)
    """

    title: str
    tasks: Sequence[str]
    methods: Sequence[str]
    seeds: Sequence[int]
    pairs: Sequence[tuple[str, str]]
    name: str
    note: str = ""

    @property
    def figures(self) -> tuple[str, str]:
        """The aggregate-interval figure, and the one with the performance profiles and the probability of improvement."""
        return f"aggregate_{self.name}.png", f"profiles_{self.name}.png"


@dataclass
class Estimates:
    """rliable's estimates for one aggregate, on fractions of the normalised score."""

    points: dict[str, np.ndarray]  # method -> the METRICS
    intervals: dict[str, np.ndarray | None]  # method -> (2, len(METRICS)) lower and upper bounds; None with one run
    improvements: dict[tuple[str, str], tuple[float, np.ndarray | None]]  # (X, Y) -> P(X > Y), its (lower, upper)
    taus: np.ndarray  # the profiles' thresholds
    profiles: dict[str, np.ndarray]  # method -> fraction of runs above each threshold
    profile_intervals: dict[str, np.ndarray | None]


@dataclass
class AggregateResult:
    aggregate: Aggregate
    scores: dict[str, np.ndarray]  # the complete methods' (runs x tasks) final scores, as fractions
    left_out: dict[str, list[str]] = field(default_factory=dict)  # method -> its missing cells
    estimates: Estimates | None = None  # None where rliable is missing or no method is complete


def final_score(cell: Mapping[str, Any]) -> float:
    """A run's score in the aggregates: its final evaluation, as a fraction of the D4RL normalisation."""
    return final(cell["normalized_score"]) / 100


def score_matrix(
    by_key: Mapping[tuple[str, str], Sequence[Mapping[str, Any]]], tasks: Sequence[str], method: str, seeds: Sequence[int]
) -> tuple[np.ndarray | None, list[str]]:
    """
    ``method``'s (runs x tasks) matrix of final scores (rows in the order of ``seeds``), or None and the cells it
    misses ("task seed N") where a (task, seed) has no finished cell.
    """
    runs = {(cell["task"], cell["seed"]): cell for task in tasks for cell in by_key.get((task, method), [])}
    missing = [f"{task} seed {seed}" for task in tasks for seed in seeds if (task, seed) not in runs]
    missing += [f"{task} seed {seed} (no evaluation)" for (task, seed), cell in runs.items() if not cell["normalized_score"]]
    if missing or not tasks or not seeds:
        return None, missing
    return np.array([[final_score(runs[task, seed]) for task in tasks] for seed in seeds]), []


@contextlib.contextmanager
def _seeded(seed: int) -> Iterator[None]:
    """
    numpy's global generator seeded, then restored. rliable 1.2.0 resamples with ``np.random.choice``
    (``StratifiedBootstrap.update_indices``), not with the ``random_state`` it passes to arch, so that argument does
    not make its intervals reproducible: the global seed does.
    """
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def thresholds(scores: Mapping[str, np.ndarray]) -> np.ndarray:
    """The profiles' thresholds: 0 to the highest score (at least 1, the reference maximum), in steps of 0.01."""
    top = max([1.0, *(float(matrix.max()) for matrix in scores.values())])
    return np.linspace(0.0, np.ceil(top * 10) / 10, round(np.ceil(top * 10) * 10) + 1)


def estimate(
    scores: Mapping[str, np.ndarray],
    pairs: Sequence[tuple[str, str]],
    interval_reps: int | None = None,
    profile_reps: int | None = None,
    improvement_reps: int | None = None,
    seed: int = SEED,
) -> Estimates:
    """
    rliable's point estimates and 95 % stratified bootstrap CIs (resampling runs within each task) of the METRICS, the
    performance profiles (fraction of runs above a threshold) and the probability of improvement of each pair whose
    methods are both in ``scores``. Each bootstrap is seeded with ``seed`` on its own, so that a method's interval
    does not depend on which other methods are aggregated with it. With one run per task there is nothing to resample:
    the intervals are None.

    :param scores: method -> (runs x tasks) matrix of scores as fractions of the normalisation
    :param interval_reps: bootstrap replications of the METRICS (default ``INTERVAL_REPS``, read at the call)
    :param profile_reps: of the profiles (default ``PROFILE_REPS``)
    :param improvement_reps: of the probabilities of improvement (default ``IMPROVEMENT_REPS``)
    :param seed: numpy's seed for each bootstrap
    """
    from rliable import library, metrics

    interval_reps = INTERVAL_REPS if interval_reps is None else interval_reps
    profile_reps = PROFILE_REPS if profile_reps is None else profile_reps
    improvement_reps = IMPROVEMENT_REPS if improvement_reps is None else improvement_reps

    def aggregate_metrics(matrix: np.ndarray) -> np.ndarray:
        return np.array(
            [
                metrics.aggregate_iqm(matrix),
                metrics.aggregate_mean(matrix),
                metrics.aggregate_median(matrix),
                metrics.aggregate_optimality_gap(matrix),
            ]
        )

    taus = thresholds(scores)
    points: dict[str, np.ndarray] = {}
    intervals: dict[str, np.ndarray | None] = {}
    profiles: dict[str, np.ndarray] = {}
    profile_intervals: dict[str, np.ndarray | None] = {}
    for method, matrix in scores.items():
        if len(matrix) < 2:
            points[method], intervals[method] = aggregate_metrics(matrix), None
            profiles[method], profile_intervals[method] = library.score_distributions(matrix, taus), None
            continue
        with _seeded(seed):
            point, interval = library.get_interval_estimates(
                {method: matrix}, aggregate_metrics, reps=interval_reps, confidence_interval_size=CONFIDENCE
            )
        points[method], intervals[method] = point[method], interval[method]
        with _seeded(seed):
            profile, profile_interval = library.create_performance_profile(
                {method: matrix}, taus, reps=profile_reps, confidence_interval_size=CONFIDENCE
            )
        profiles[method], profile_intervals[method] = profile[method], profile_interval[method]
    improvements: dict[tuple[str, str], tuple[float, np.ndarray | None]] = {}
    for first, second in pairs:
        if first not in scores or second not in scores:
            continue
        x, y = scores[first], scores[second]
        if min(len(x), len(y)) < 2:
            improvements[first, second] = (float(metrics.probability_of_improvement(x, y)), None)
            continue
        key = f"{first},{second}"
        with _seeded(seed):
            probability, interval = library.get_interval_estimates(
                {key: [x, y]}, metrics.probability_of_improvement, reps=improvement_reps, confidence_interval_size=CONFIDENCE
            )
        improvements[first, second] = (float(probability[key]), np.ravel(interval[key]))
    return Estimates(points, intervals, improvements, taus, profiles, profile_intervals)


def rliable_missing() -> str | None:
    """Why rliable cannot be used here, or None where it can."""
    try:
        from rliable import library, metrics  # noqa: F401
    except ImportError as error:
        return f"rliable is not installed ({error}; `{INSTALL}`)"
    except TypeError as error:
        # rliable 1.2.0 needs arch < 8, and arch 7 does not import with pandas 3 (pandas' deprecate_kwarg takes the
        # warning class first since 3.0): setup.cfg's plots extra pins pandas < 3 for this
        return f"rliable does not import ({error}: arch < 8 with pandas >= 3; `{INSTALL}` pins pandas < 3)"
    return None


def compute(
    aggregates: Sequence[Aggregate], by_key: Mapping[tuple[str, str], Sequence[Mapping[str, Any]]]
) -> tuple[list[AggregateResult], str | None]:
    """Each aggregate's complete score matrices and rliable's estimates, and why they are left out (None if not)."""
    missing = rliable_missing()
    results = []
    for aggregate in aggregates:
        result = AggregateResult(aggregate, {})
        for method in aggregate.methods:
            matrix, cells = score_matrix(by_key, aggregate.tasks, method, aggregate.seeds)
            if matrix is None:
                result.left_out[method] = cells
            else:
                result.scores[method] = matrix
        if result.scores and missing is None:
            result.estimates = estimate(result.scores, aggregate.pairs)
        results.append(result)
    return results, missing


def _interval(point: float, interval: np.ndarray | None, scale: float, digits: int) -> str:
    if interval is None:
        return f"{point * scale:.{digits}f} (one run: no interval)"
    lower, upper = interval
    return f"{point * scale:.{digits}f} [{lower * scale:.{digits}f}, {upper * scale:.{digits}f}]"


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'}"


def _reading(probability: float, interval: np.ndarray | None) -> str:
    if interval is None:
        return "one run: no interval"
    lower, upper = interval
    if lower > 0.5:
        return "X better (CI above 0.5)"
    if upper < 0.5:
        return "Y better (CI below 0.5)"
    return "no clear order (CI includes 0.5)"


def report_lines(results: Sequence[AggregateResult], missing: str | None, labels: Mapping[str, str]) -> list[str]:
    """The report's section: one table of the METRICS and one of the probabilities of improvement per aggregate."""
    percent = f"{CONFIDENCE:.0%}"
    lines = [
        "",
        "## Aggregates over tasks (rliable, issue #38)",
        "",
        "Each run's final evaluation (the headline table's score), D4RL-normalised x100 (rliable computes on the "
        "fraction; optimality gap: 100 minus the mean score clipped at 100, lower is better). IQM: the mean of the "
        "middle 50 % of all runs x tasks; mean and median: of the per-task means. "
        f"[brackets]: {percent} stratified bootstrap confidence interval (runs resampled within each task; "
        f"{INTERVAL_REPS} replications, {IMPROVEMENT_REPS} for the probability of improvement and {PROFILE_REPS} for "
        f"the profiles, numpy seed {SEED}). P(X > Y): the probability that a run of X on a task scores above a run "
        "of Y on it (ties count half), averaged over tasks (Agarwal et al., NeurIPS 2021). A method enters an "
        "aggregate only with every (task, seed) finished.",
    ]
    if missing is not None:
        lines += ["", f"Left out: {missing}. No aggregate tables or figures."]
        return lines
    for result in results:
        aggregate = result.aggregate
        lines += ["", f"### {aggregate.title}", ""]
        if aggregate.note:
            lines += [aggregate.note, ""]
        if not result.scores or result.estimates is None:
            lines.append(
                f"No complete score matrix yet ({_count(len(aggregate.tasks), 'task')} x seeds {list(aggregate.seeds)}); "
                + "; ".join(f"{labels.get(m, m)} misses {_count(len(cells), 'cell')}" for m, cells in result.left_out.items())
                + "."
            )
            continue
        estimates = result.estimates
        lines += [
            f"Tasks: {', '.join(aggregate.tasks)}; seeds {list(aggregate.seeds)}.",
            "",
            "| method | runs x tasks | " + " | ".join(METRICS) + " |",
            "| --- | --- | " + " | ".join("---" for _ in METRICS) + " |",
        ]
        for method, matrix in result.scores.items():
            interval = estimates.intervals[method]
            row = [
                _interval(estimates.points[method][i], None if interval is None else interval[:, i], 100, 1)
                for i in range(len(METRICS))
            ]
            lines.append(f"| {labels.get(method, method)} | {matrix.shape[0]} x {matrix.shape[1]} | " + " | ".join(row) + " |")
        for method, cells in result.left_out.items():
            shown = ", ".join(cells[:6]) + (f" and {len(cells) - 6} more" if len(cells) > 6 else "")
            lines.append(f"\nLeft out, incomplete: {labels.get(method, method)} (missing {shown}).")
        if estimates.improvements:
            lines += [
                "",
                f"| X | Y | P(X > Y) [{percent} CI] | reading |",
                "| --- | --- | --- | --- |",
            ]
            for (first, second), (probability, interval) in estimates.improvements.items():
                lines.append(
                    f"| {labels.get(first, first)} | {labels.get(second, second)} | "
                    f"{_interval(probability, interval, 1, 2)} | {_reading(probability, interval)} |"
                )
        lines.append("\nFigures: " + ", ".join(f"`{name}`" for name in aggregate.figures) + ".")
    return lines


def figures(results: Sequence[AggregateResult]) -> list[str]:
    """The file names of the figures ``plot`` writes."""
    return [name for result in results if result.estimates is not None for name in result.aggregate.figures]


def plot(results: Sequence[AggregateResult], colors: Mapping[str, str], output: str) -> None:
    """
    rliable's figures of each aggregate with estimates: the METRICS' intervals; then the performance profiles beside
    the probabilities of improvement. Methods are named by their ids in ``learning.py`` (the table gives their labels).
    Needs matplotlib's backend set (Agg) before rliable's plot_utils imports pyplot.
    """
    import matplotlib.pyplot as plt
    from rliable import plot_utils

    for result in results:
        estimates = result.estimates
        if estimates is None:
            continue
        aggregate = result.aggregate
        methods = list(result.scores)
        method_colors = {method: colors[method] for method in methods}
        points = {method: estimates.points[method] * 100 for method in methods}
        intervals = {
            method: estimates.points[method][None].repeat(2, axis=0) * 100 if interval is None else interval * 100
            for method, interval in estimates.intervals.items()
        }
        fig, _ = plot_utils.plot_interval_estimates(
            points,
            intervals,
            metric_names=METRICS,
            algorithms=methods,
            colors=method_colors,
            xlabel=f"normalised final score x100 ({CONFIDENCE:.0%} stratified bootstrap CIs)",
            subfigure_width=3.6,
            row_height=max(0.5, 2.4 / len(methods)),  # at least 2.4 inches high
            xlabel_y_coordinate=-0.16,
        )
        fig.suptitle(f"{aggregate.title}: seeds {list(aggregate.seeds)}", x=0.4, y=1.12, fontsize="x-large")
        fig.savefig(os.path.join(output, aggregate.figures[0]), dpi=110, bbox_inches="tight")
        plt.close(fig)

        improvements = estimates.improvements
        fig, axes = plt.subplots(1, 2 if improvements else 1, figsize=(13 if improvements else 7, 4.6), squeeze=False)
        profile_ax = axes[0, 0]
        plot_utils.plot_performance_profiles(
            estimates.profiles,
            estimates.taus * 100,
            performance_profile_cis={m: ci for m, ci in estimates.profile_intervals.items() if ci is not None},
            ax=profile_ax,
            colors=method_colors,
            xlabel=r"normalised final score x100 ($\tau$)",
            ylabel=r"fraction of runs with score $> \tau$",
            labelsize="large",
            ticklabelsize="medium",
        )
        profile_ax.legend(fontsize="small", loc="lower left")
        profile_ax.set_title(f"Performance profiles ({len(aggregate.tasks)} tasks, {len(aggregate.seeds)} seeds)")
        if improvements:
            pairs = {f"{x};{y}": probability for (x, y), (probability, _) in improvements.items()}
            pair_intervals = {
                f"{x};{y}": np.array([probability, probability]) if interval is None else interval
                for (x, y), (probability, interval) in improvements.items()
            }
            improvement_ax = axes[0, 1]
            plot_utils.plot_probability_of_improvement(
                pairs,
                pair_intervals,
                pair_separator=";",
                ax=improvement_ax,
                colors=[colors[x] for x, _ in improvements],
                xticks=[0.0, 0.25, 0.5, 0.75, 1.0],
                left_ylabel="X",
                right_ylabel="Y",
                labelsize="large",
                ticklabelsize="medium",
                ylabel_x_coordinate=0.12,
            )
            for ax in fig.axes[1:]:  # the pairs' axis and its twin (Y's labels): bars of the same height for any count
                ax.set_ylim(-0.75, len(improvements) - 0.25)
            improvement_ax.axvline(0.5, color="gray", linestyle="--", linewidth=1)
            improvement_ax.set_title("Probability of improvement P(X > Y)")
        fig.suptitle(aggregate.title)
        fig.tight_layout()
        fig.savefig(os.path.join(output, aggregate.figures[1]), dpi=110, bbox_inches="tight")
        plt.close(fig)

"""The learning report's aggregates over tasks (issue #38): rliable's numbers against numpy on a fixed score matrix."""

import os
import sys
from collections import defaultdict
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), os.pardir, "benchmarks"))
import aggregates  # type: ignore[import-not-found]
from aggregates import Aggregate, score_matrix  # type: ignore[import-not-found]
from learning_report import Study, default_aggregates, write_report  # type: ignore[import-not-found]

# 3 runs x 4 tasks, as fractions of the normalisation; X's run 0 ties with Y's run 0 on the first task
X = np.array([[0.1, 0.5, 0.9, 1.2], [0.2, 0.4, 0.7, 1.0], [0.3, 0.6, 0.8, 1.1]])
Y = np.array([[0.1, 0.3, 0.95, 0.6], [0.25, 0.4, 0.65, 0.9], [0.0, 0.55, 0.85, 0.7]])


def _cell(task: str, method: str, seed: int, final: float) -> dict[str, Any]:
    return {
        "task": task,
        "method": method,
        "seed": seed,
        "timesteps": [5_000, 10_000],
        "normalized_score": [0.0, final],
        "q_value": [1.0, 2.0],
        "commit": "0123456789abcdef",
        "versions": {"sb3_moorl": "test"},
    }


def _by_key(cells: list[dict[str, Any]]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    by_key: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for cell in cells:
        by_key[(cell["task"], cell["method"])].append(cell)
    return by_key


def _iqm(matrix: np.ndarray) -> float:
    """The mean of the middle half of all runs x tasks: 12 scores, the 3 lowest and the 3 highest cut."""
    ordered = np.sort(matrix.ravel())
    return float(ordered[3:9].mean())


def _probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y) + P(X = Y) / 2 over all pairs of runs, task by task, averaged over tasks."""
    per_task = [
        np.mean((x[:, None, task] > y[None, :, task]) + 0.5 * (x[:, None, task] == y[None, :, task]))
        for task in range(x.shape[1])
    ]
    return float(np.mean(per_task))


def test_score_matrix_is_runs_by_tasks_of_final_scores_and_names_missing_cells() -> None:
    cells = [_cell(task, "moorl", seed, 10.0 * seed + i) for i, task in enumerate(("a", "b")) for seed in (0, 1)]
    matrix, missing = score_matrix(_by_key(cells), ("a", "b"), "moorl", (0, 1))
    assert missing == []
    np.testing.assert_allclose(matrix, [[0.0, 0.01], [0.1, 0.11]])  # x100 -> fraction
    matrix, missing = score_matrix(_by_key(cells[:3]), ("a", "b"), "moorl", (0, 1))
    assert matrix is None and missing == ["b seed 1"]
    assert score_matrix({}, ("a",), "moorl", (0,)) == (None, ["a seed 0"])


def test_rliable_estimates_match_numpy_on_a_fixed_matrix() -> None:
    pytest.importorskip("rliable")
    estimates = aggregates.estimate({"x": X, "y": Y}, [("x", "y")], interval_reps=500, profile_reps=50, improvement_reps=100)
    iqm, mean, median, gap = estimates.points["x"]
    assert iqm == pytest.approx(_iqm(X))
    assert mean == pytest.approx(X.mean(axis=0).mean())
    assert median == pytest.approx(np.median(X.mean(axis=0)))
    assert gap == pytest.approx(1 - np.minimum(X, 1).mean())  # scores above the reference maximum count as 1
    probability, interval = estimates.improvements["x", "y"]
    assert probability == pytest.approx(_probability_of_improvement(X, Y))
    assert probability == pytest.approx((6.5 / 9 + 6.5 / 9 + 4 / 9 + 1) / 4)  # by hand, task by task

    # The stratified bootstrap, seeded: runs resampled with replacement within each task from numpy's global
    # generator, then the 2.5 and 97.5 percentiles of the statistic
    np.random.seed(aggregates.SEED)
    iqms = [_iqm(X[np.random.choice(3, X.shape), np.arange(4)]) for _ in range(500)]
    np.testing.assert_allclose(estimates.intervals["x"][:, 0], np.percentile(iqms, [2.5, 97.5]))
    np.random.seed(aggregates.SEED)
    probabilities = []
    for _ in range(100):
        x_runs, y_runs = np.random.choice(3, X.shape), np.random.choice(3, Y.shape)
        probabilities.append(_probability_of_improvement(X[x_runs, np.arange(4)], Y[y_runs, np.arange(4)]))
    np.testing.assert_allclose(interval, np.percentile(probabilities, [2.5, 97.5]))
    # The same seed gives the same intervals, and numpy's global generator is left as it was
    state = np.random.get_state()[1].copy()
    again = aggregates.estimate({"x": X}, [], interval_reps=500, profile_reps=50)
    np.testing.assert_array_equal(again.intervals["x"], estimates.intervals["x"])
    np.testing.assert_array_equal(again.profile_intervals["x"], estimates.profile_intervals["x"])
    np.testing.assert_array_equal(np.random.get_state()[1], state)
    # The profile: the fraction of all runs x tasks above each threshold
    np.testing.assert_allclose(estimates.profiles["x"], [(X > tau).mean() for tau in estimates.taus])


def test_one_run_per_task_has_point_estimates_and_no_interval() -> None:
    pytest.importorskip("rliable")
    estimates = aggregates.estimate({"x": X[:1], "y": Y[:1]}, [("x", "y")], interval_reps=50, profile_reps=10)
    assert estimates.intervals["x"] is None and estimates.profile_intervals["x"] is None
    assert estimates.points["x"][1] == pytest.approx(X[0].mean())
    assert estimates.improvements["x", "y"] == (pytest.approx(_probability_of_improvement(X[:1], Y[:1])), None)


def test_default_aggregates_follow_the_grid_its_validation_and_the_longer_budgets() -> None:
    tasks = {"tuning": None, "held-out": None}
    studies = [
        Study("Screening", ("tuning",), ("symmetric", "moorl", "variant"), ("symmetric", "moorl"), (0, 1), "s.png"),
        Study(
            "Validation",
            ("held-out",),
            ("symmetric", "moorl", "variant"),
            ("symmetric", "moorl"),
            (0, 1, 2),
            "v.png",
            protocol={"tuning": (0, 1), "held-out": (0, 1, 2)},
        ),
        Study("100K", ("tuning-100k",), ("moorl", "symmetric"), ("symmetric",), (0, 1, 2), "l.png", {"tuning-100k": "tuning"}),
    ]
    grid, validation, longer = default_aggregates(tasks, ("sac", "symmetric", "moorl"), (0, 1, 2), studies)
    assert grid.tasks == ("tuning", "held-out") and grid.methods == ("sac", "symmetric", "moorl", "variant")
    assert grid.pairs == [("moorl", "symmetric"), ("moorl", "sac"), ("variant", "symmetric"), ("variant", "moorl")]
    assert validation.tasks == ("held-out",) and validation.methods == grid.methods and validation.name == "v"
    assert validation.pairs == [("variant", "symmetric"), ("variant", "moorl")]
    assert (longer.tasks, longer.methods, longer.pairs) == (("tuning-100k",), ("moorl", "symmetric"), [("moorl", "symmetric")])
    assert longer.figures == ("aggregate_l.png", "profiles_l.png")


def _report(tmp_path: Any, cells: list[dict[str, Any]]) -> str:
    tasks = {"a": SimpleNamespace(timesteps=10_000), "b": SimpleNamespace(timesteps=10_000)}
    grid = Aggregate("Grid", ("a", "b"), ("symmetric", "moorl", "variant"), (0, 1), [("moorl", "symmetric")], "grid")
    nothing_yet = Aggregate("Longest", ("a-300k",), ("moorl", "symmetric"), (0,), [("moorl", "symmetric")], "longest")
    write_report(cells, tasks, ["symmetric", "moorl"], "a", ["moorl"], [0, 1], str(tmp_path), aggregates=[grid, nothing_yet])
    return (tmp_path / "results.md").read_text()


CELLS = [
    _cell(task, method, seed, score + 10 * seed)
    for task, base in (("a", 0.0), ("b", 40.0))
    for method, score in (("symmetric", base + 50), ("moorl", base + 30))
    for seed in (0, 1)
] + [_cell("a", "variant", 0, 60.0)]


def test_report_aggregates_complete_matrices_and_says_what_it_left_out(tmp_path: Any, monkeypatch: Any) -> None:
    pytest.importorskip("rliable")
    for name, reps in (("INTERVAL_REPS", 200), ("PROFILE_REPS", 20), ("IMPROVEMENT_REPS", 20)):
        monkeypatch.setattr(aggregates, name, reps)
    report = _report(tmp_path, CELLS)
    section = report[report.index("## Aggregates over tasks") :]
    # symmetric: a 50, 60; b 90, 100 -> IQM of the middle two (60, 90), mean 75, median of the task means 55 and 95
    assert "| SAC + symmetric sampling | 2 x 2 | 75.0 [" in section
    assert "| MOORL (K = 4) | 2 x 2 | 55.0 [" in section
    # every moorl run is below every symmetric run of its task
    assert "| MOORL (K = 4) | SAC + symmetric sampling | 0.00 [0.00, 0.00] | Y better (CI below 0.5) |" in section
    assert "Left out, incomplete: variant (missing a seed 1, b seed 0, b seed 1)." in section
    assert "No complete score matrix yet (1 task x seeds [0]); MOORL (K = 4) misses 1 cell" in section
    for figure in ("aggregate_grid.png", "profiles_grid.png"):
        assert (tmp_path / figure).stat().st_size > 0 and f"`{figure}`" in report
    assert not (tmp_path / "aggregate_longest.png").exists()


def test_report_without_rliable_says_what_it_left_out(tmp_path: Any, monkeypatch: Any) -> None:
    monkeypatch.setitem(sys.modules, "rliable", None)  # import rliable raises ImportError
    report = _report(tmp_path, CELLS)
    assert "Left out: rliable is not installed" in report and "pip install -e '.[plots]'" in report
    assert "### Grid" not in report
    assert (tmp_path / "curves.png").exists() and not (tmp_path / "aggregate_grid.png").exists()
    assert "aggregate_grid.png" not in report

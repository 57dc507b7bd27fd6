"""Issue #35's section of the learning report: the 300K cells, finished or still running (their latest checkpoint)."""

import json
import os
import sys
from typing import Any

sys.path.insert(0, os.path.join(os.path.dirname(__file__), os.pardir, "benchmarks"))
import paper_budget  # type: ignore[import-not-found]

from sb3_moorl.checkpoints import write_checkpoint

STEPS = [10_000 * (i + 1) for i in range(30)]  # a 300K run evaluated every 10K


def _cell(method: str, seed: int, scores: list[float], task: str = "cheetah") -> dict[str, Any]:
    return {
        "task": task,
        "method": method,
        "seed": seed,
        "timesteps": STEPS[: len(scores)],
        "normalized_score": scores,
        "q_value": [float(i) for i in range(len(scores))],
    }


def test_running_cells_come_from_their_latest_checkpoint(tmp_path: Any) -> None:
    grid = [("cheetah", "moorl", 0), ("cheetah", "symmetric", 0), ("cheetah", "moorl", 1)]
    finished = [_cell("symmetric", 0, [1.0] * 30)]
    history = {"timesteps": [10_000.0, 20_000.0], "normalized_score": [5.0, 7.0], "mean_reward": [0.0, 0.0]}
    folder = tmp_path / "cheetah__moorl__s0"
    write_checkpoint(str(folder), 20_000, lambda path: None, {"history": history, "q_value": [3.0, 4.0]})
    # a finished cell is never read from a checkpoint left beside it
    write_checkpoint(
        str(tmp_path / "cheetah__symmetric__s0"), 10_000, lambda path: None, {"history": history, "q_value": [1.0]}
    )

    cells = paper_budget.running_cells(grid, finished, lambda task, method, seed: str(tmp_path / f"{task}__{method}__s{seed}"))
    assert cells == [
        {
            "task": "cheetah",
            "method": "moorl",
            "seed": 0,
            "timesteps": [10_000, 20_000],
            "normalized_score": [5.0, 7.0],
            "q_value": [3.0, 4.0],
            "running": True,
            "num_timesteps": 20_000,
        }
    ]
    json.dumps(cells)  # plain values, as a results file's


def test_section_pairs_by_seed_at_the_steps_both_runs_reached() -> None:
    cells = [
        _cell("moorl", 0, [10.0 + i for i in range(30)]),
        _cell("symmetric", 0, [12.0 + i for i in range(30)]),
        _cell("moorl", 1, [20.0 + i for i in range(30)]),
        _cell("symmetric", 1, [16.0 + i for i in range(30)]),
        # seed 2: MOORL still running at 120K, symmetric at 250K
        {**_cell("moorl", 2, [0.0] * 12), "running": True, "num_timesteps": 120_000},
        {**_cell("symmetric", 2, [0.0] * 25), "running": True, "num_timesteps": 250_000},
    ]
    lines = paper_budget.section_lines("Budget", ["cheetah"], ("moorl", "symmetric"), [0, 1, 2], cells, 300_000)
    text = "\n".join(lines)
    assert "4 of 6 cells finished (a partial result: running cells are read from their latest checkpoint)." in text
    assert "| cheetah | MOORL (K = 4) | 2 | 120000 of 300000 | running (checkpoint at 120000) |" in text
    (row,) = [line for line in lines if line.startswith("| cheetah | ") and "(n = " in line]
    at_30k, at_100k, at_200k, at_300k = row.split(" | ")[1:]
    # 30K and 100K: three pairs (seed 2's runs reached both); the differences are -2, +4 and 0: mean 2/3, SE 1.76
    assert at_30k == at_100k == "+0.7 ± 1.8 (n = 3)"
    # 200K: MOORL's seed 2 has not reached it; 300K: the two finished pairs (-2 and +4: 1 ± 3)
    assert at_200k == "+1.0 ± 3.0 (n = 2)" and at_300k == "+1.0 ± 3.0 (n = 2) |"
    # per run: the two finished runs averaged (first evaluations 10 and 20, final 39 and 49), the running one alone
    finished = next(line for line in lines if line.startswith("| cheetah | MOORL (K = 4) | 2 finished |"))
    assert finished.split(" | ")[3:5] == ["15.0 ± 5.0 (2/3 seeds)", "44.0 ± 5.0 (2/3 seeds)"]
    running = next(line for line in lines if line.startswith("| cheetah | MOORL (K = 4) | seed 2, running at 120000 |"))
    assert running.split(" | ")[3:5] == ["0.0", "0.0"]


def test_section_without_cells() -> None:
    lines = paper_budget.section_lines("Budget", ["cheetah"], ("moorl", "symmetric"), [0, 1, 2], [], 300_000)
    assert "0 of 6 cells finished" in "\n".join(lines) and lines[-1] == "| cheetah | — | — | — | — |"
    assert "| cheetah | MOORL (K = 4) | 0 finished | missing | missing | missing | missing | missing | missing |" in lines


def test_figure_with_running_and_shorter_runs(tmp_path: Any) -> None:
    cells = [_cell("moorl", 0, [10.0] * 30), {**_cell("symmetric", 0, [12.0] * 5), "running": True, "num_timesteps": 50_000}]
    shorter = {"cheetah": ("cheetah-100k", [_cell("moorl", 0, [5.0] * 10, task="cheetah-100k")])}
    name = paper_budget.plot(["cheetah", "random"], ("moorl", "symmetric"), [0], cells, 300_000, str(tmp_path), shorter)
    assert (tmp_path / name).stat().st_size > 0


def test_the_legend_says_how_many_runs_a_mean_is_over_and_which_are_running() -> None:
    # "1 runs, 1 running" read as a finished run beside a running one
    assert paper_budget.runs_label(3, 0) == "3 runs"
    assert paper_budget.runs_label(1, 0) == "1 run"
    assert paper_budget.runs_label(0, 1) == "1 run, running"
    assert paper_budget.runs_label(0, 2) == "2 runs, running"
    assert paper_budget.runs_label(2, 1) == "2 runs; 1 running, dashed, not in the mean"


def test_the_mean_curve_leaves_a_running_run_out_beside_finished_ones() -> None:
    finished = _cell("moorl", 0, [10.0] * 30)
    running = {**_cell("moorl", 1, [20.0] * 5), "running": True, "num_timesteps": 50_000}
    # averaged in, the running run would lift the mean to 15 over its first 5 evaluations, then drop it to 10
    steps, means = paper_budget.mean_curve([finished, running], "normalized_score")
    assert steps == finished["timesteps"] and means == [10.0] * 30
    # with no run finished, the curve is the running runs' mean
    other = {**_cell("moorl", 2, [30.0] * 3), "running": True, "num_timesteps": 30_000}
    steps, means = paper_budget.mean_curve([running, other], "normalized_score")
    assert steps == running["timesteps"] and means == [25.0] * 3 + [20.0] * 2


def test_the_anneal_s_end_is_paired_on_finished_runs_and_the_evaluations_ahead_counted() -> None:
    cells = [
        # seed 0: MOORL 2 behind over the last 4 evaluations (270K to 300K), ahead at the 26 before
        _cell("moorl", 0, [11.0] * 26 + [10.0] * 4),
        _cell("symmetric", 0, [10.0] * 26 + [12.0] * 4),
        # seed 1: MOORL 4 ahead at the end, behind before
        _cell("moorl", 1, [9.0] * 26 + [14.0] * 4),
        _cell("symmetric", 1, [10.0] * 30),
        # seed 2 running: it counts in the evaluations ahead, not in the anneal's end
        {**_cell("moorl", 2, [20.0] * 12), "running": True, "num_timesteps": 120_000},
        {**_cell("symmetric", 2, [0.0] * 25), "running": True, "num_timesteps": 250_000},
    ]
    lines = paper_budget.anneal_end_lines(["cheetah"], ("moorl", "symmetric"), [0, 1, 2], cells, 300_000)
    assert "the evaluations from 270K, where MOORL's meta step 1 - t / 300K is at most 0.1" in "\n".join(lines)
    (row,) = [line for line in lines if line.startswith("| cheetah | ")]
    # -2 and +4: 1 ± 3 over two pairs; seed 0 ahead at 26 of 30, seed 1 at 4 of 30, seed 2 at the 12 both reached
    assert row == "| cheetah | +1.0 ± 3.0 (n = 2) | 0: 26 of 30; 1: 4 of 30; 2: 12 of 12 |"
    empty = paper_budget.anneal_end_lines(["cheetah"], ("moorl", "symmetric"), [0], [], 300_000)
    assert empty[-1] == "| cheetah | — | — |"


def test_across_budgets_pairs_the_final_scores_of_each_budget_s_runs() -> None:
    short = [10_000 * (i + 1) for i in range(3)]

    def shorter_cell(method: str, seed: int, final_score: float, task: str) -> dict[str, Any]:
        return {**_cell(method, seed, [0.0, 0.0, final_score], task), "timesteps": short}

    cells = [
        # the 30K runs: symmetric ahead on each seed, by 10 +- 0
        *(shorter_cell("moorl", seed, 20.0 + seed, "cheetah-30k") for seed in range(3)),
        *(shorter_cell("symmetric", seed, 30.0 + seed, "cheetah-30k") for seed in range(3)),
        # the 100K runs: differences +1, -1, +3: within two standard errors
        *(shorter_cell(m, seed, score, "cheetah-100k") for m, seed, score in [("moorl", 0, 51.0), ("symmetric", 0, 50.0)]),
        *(shorter_cell(m, seed, score, "cheetah-100k") for m, seed, score in [("moorl", 1, 49.0), ("symmetric", 1, 50.0)]),
        *(shorter_cell(m, seed, score, "cheetah-100k") for m, seed, score in [("moorl", 2, 53.0), ("symmetric", 2, 50.0)]),
        # the 300K runs: MOORL ahead on seeds 0 and 1; seed 2's MOORL still running (left out, and its pair with it)
        _cell("moorl", 0, [90.0] * 30),
        _cell("symmetric", 0, [80.0] * 30),
        _cell("moorl", 1, [91.0] * 30),
        _cell("symmetric", 1, [80.0] * 30),
        {**_cell("moorl", 2, [99.0] * 12), "running": True},
        _cell("symmetric", 2, [70.0] * 30),
        _cell("moorl", 0, [1.0] * 30, task="other"),  # another task, no shorter runs
    ]
    shorter = {"cheetah": [("cheetah-30k", 30_000), ("cheetah-100k", 100_000)]}
    lines = paper_budget.across_budgets_lines(["cheetah", "other"], ("moorl", "symmetric"), [0, 1, 2], cells, shorter, 300_000)
    rows = [line for line in lines if line.startswith("| cheetah") or line.startswith("| other")]
    assert rows == [
        "| cheetah | 30K (cheetah-30k) | 21.0 ± 0.6 | 31.0 ± 0.6 | -10.0 ± 0.0 (n = 3) | SAC + symmetric sampling ahead |",
        "| cheetah | 100K (cheetah-100k) | 51.0 ± 1.2 | 50.0 ± 0.0 | +1.0 ± 1.2 (n = 3) | within two SE |",
        # the seeds where both finished: symmetric's seed 2 is left out of its column, as of the difference
        "| cheetah | 300K (cheetah) | 90.5 ± 0.5 (2/3 seeds) | 80.0 ± 0.0 (2/3 seeds) | +10.5 ± 0.5 (n = 2) "
        "| MOORL (K = 4) ahead |",
        "| other | 300K (other) | missing | missing | — | — |",
    ]
    # a run that diverged gives no order
    diverged = [_cell("moorl", seed, [float("nan")] * 30) for seed in range(2)] + [
        _cell("symmetric", s, [1.0] * 30) for s in range(2)
    ]
    lines = paper_budget.across_budgets_lines(["cheetah"], ("moorl", "symmetric"), [0, 1], diverged, {}, 300_000)
    assert lines[-1].endswith("| +nan ± nan (n = 2) | — |")

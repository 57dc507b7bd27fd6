"""The learning benchmark's report (issue #6): table and figures rebuilt from whatever cells are done."""

import os
import sys
from types import SimpleNamespace
from typing import Any

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), os.pardir, "benchmarks"))
import aggregates  # type: ignore[import-not-found]
from learning_report import write_report  # type: ignore[import-not-found]


@pytest.fixture(autouse=True)
def _few_bootstrap_replications(monkeypatch: Any) -> None:
    """The report's aggregates (tests/test_aggregates.py checks them) with few replications: seconds, not minutes."""
    for name, reps in (("INTERVAL_REPS", 100), ("PROFILE_REPS", 10), ("IMPROVEMENT_REPS", 10)):
        monkeypatch.setattr(aggregates, name, reps)


def _cell(task: str, method: str, seed: int, scores: list[float], q_values: list[float]) -> dict[str, Any]:
    return {
        "task": task,
        "method": method,
        "seed": seed,
        "timesteps": [5_000 * (i + 1) for i in range(len(scores))],
        "normalized_score": scores,
        "q_value": q_values,
        "commit": "0123456789abcdef",
        "versions": {"sb3_moorl": "test"},
    }


def test_report_marks_missing_cells_and_plots_investigation_variants(tmp_path: Any) -> None:
    tasks = {"maze": SimpleNamespace(timesteps=10_000), "hopper": SimpleNamespace(timesteps=10_000)}
    cells = [
        _cell("maze", "symmetric", 0, [60.0, 90.0], [1.0, 2.0]),
        _cell("maze", "symmetric", 1, [50.0, 100.0], [1.0, 3.0]),
        _cell("maze", "moorl", 0, [30.0, 80.0], [2.0, 8.0]),
        _cell("maze", "moorl", 1, [40.0, 90.0], [2.0, 9.0]),
        # a cell of a later session: another install and a recorded machine
        {
            **_cell("maze", "moorl-symmetric", 0, [70.0, 95.0], [1.0, 2.5]),
            "versions": {"sb3_moorl": "test", "mujoco": "4.1.0"},
            "machine": {"cpu": "AMD EPYC"},
        },
    ]
    write_report(cells, tasks, ["sac", "symmetric", "moorl"], "hopper", ["moorl-k2", "moorl"], [0, 1], str(tmp_path))

    report = (tmp_path / "results.md").read_text()
    lines = report.splitlines()
    final_maze = next(line for line in lines if line.startswith("| maze | 10000 |"))
    # SAC has no cell: marked missing, and so is the MOORL - SAC difference; MOORL - symmetric is 85 - 95, within
    # two standard errors of 0: a tie
    assert final_maze.split(" | ")[2:] == ["missing", "95.0 ± 5.0", "85.0 ± 5.0", "-10.0 ± 7.1 (tie)", "missing |"]
    assert "| hopper | 10000 | missing | missing | missing | missing | missing |" in report
    # The per-(task, method) table gives the first evaluation and the final Q, a single seed marked as such
    assert "| maze | MOORL (K = 4) | 2 | 35.0 ± 5.0 | 85.0 ± 5.0 | 60.0 ± 5.0 | 8.5 ± 0.5 |" in report
    assert "| maze | MOORL on symmetric batches | 1 | 70.0 (1/2 seeds) |" in report
    assert "Cells done: 5." in report
    tally = "sb3_moorl test, mujoco 4.1.0 (1 of 5) / not recorded (4 of 5), cpu AMD EPYC (1 of 5) / not recorded (4 of 5)"
    assert f"Versions: {tally}; commits 0123456789." in report
    for figure in ("curves.png", "ablation_k.png", "q_values.png", "investigation.png"):
        assert (tmp_path / figure).stat().st_size > 0


def test_report_without_investigation_cells_writes_no_investigation_figure(tmp_path: Any) -> None:
    tasks = {"maze": SimpleNamespace(timesteps=10_000)}
    cells = [_cell("maze", "moorl", 0, [30.0, 80.0], [2.0, 8.0])]
    write_report(cells, tasks, ["sac", "symmetric", "moorl"], "maze", ["moorl"], [0, 1, 2], str(tmp_path))
    assert (tmp_path / "curves.png").exists()
    assert not (tmp_path / "investigation.png").exists()


def test_study_section_pairs_seeds_and_sets_the_longer_budget_beside_the_30k_grid(tmp_path: Any, monkeypatch: Any) -> None:
    """
    Issue #18's sections: only the study's seeds count, differences against each reference, the ordering at 30K, and
    the steadiness table.
    """
    import learning_report  # type: ignore[import-not-found]
    from learning_report import Study

    tasks = {"cheetah": SimpleNamespace(timesteps=10_000)}
    cells = [
        _cell("cheetah", "symmetric", 0, [40.0, 60.0], [1.0, 2.0]),
        _cell("cheetah", "symmetric", 1, [50.0, 70.0], [1.0, 2.0]),
        _cell("cheetah", "symmetric", 2, [0.0, 0.0], [1.0, 2.0]),  # not a screening seed: left out
        _cell("cheetah", "moorl-lookahead", 0, [30.0, 50.0], [3.0, 4.0]),
        _cell("cheetah", "moorl-lookahead", 1, [40.0, 60.0], [3.0, 6.0]),
        # a longer run: evaluations at 5K ... 40K, its 30K point the 6th
        _cell("cheetah-40k", "symmetric", 0, [10.0, 20, 30, 40, 50, 60, 70, 80], [1.0] * 8),
        _cell("cheetah-40k", "symmetric", 1, [10.0, 20, 30, 40, 50, 62, 70, 90], [1.0] * 8),
        _cell("cheetah-40k", "moorl", 0, [10.0, 20, 30, 40, 50, 50, 45, 100], [1.0, 2, 3, 4, 5, 6, 7, 8]),
        _cell("cheetah-40k", "moorl", 1, [10.0, 20, 30, 40, 50, 52, 70, 100], [2.0, 3, 4, 5, 6, 7, 8, 9]),
        _cell("cheetah", "moorl", 0, [20.0, 30.0], [1.0, 2.0]),
        _cell("cheetah", "moorl", 1, [20.0, 40.0], [1.0, 2.0]),
    ]
    studies = [
        Study("Screening", ["cheetah"], ["symmetric", "moorl-lookahead"], ["symmetric"], [0, 1], "screening.png"),
        Study(
            "Longer", ["cheetah-40k"], ["moorl", "symmetric"], ["symmetric"], [0, 1], "long.png", {"cheetah-40k": "cheetah"}
        ),
    ]
    monkeypatch.setattr(learning_report, "LAST_EVALUATIONS", 3)
    write_report(cells, tasks, ["symmetric", "moorl"], "cheetah", ["moorl"], [0, 1, 2], str(tmp_path), studies)
    report = (tmp_path / "results.md").read_text()
    screening = report[report.index("## Screening") : report.index("## Longer")]
    # symmetric on seeds 0 and 1 only: final 65 ± 5; the variant's final 55 ± 5, average 45 ± 5 against 55 ± 5
    assert (
        "| cheetah | SAC + symmetric sampling | 2/2 | 45.0 ± 5.0 | 65.0 ± 5.0 | 55.0 ± 5.0 | 2.0 ± 0.0 | — | — |" in screening
    )
    lookahead = next(line for line in screening.splitlines() if "Lookahead" in line)
    assert lookahead.endswith("| 5.0 ± 1.0 | -10.0 ± 7.1 (tie) | -10.0 ± 7.1 (tie) |")
    longer = report[report.index("## Longer") :]
    # MOORL - symmetric: 30K grid final 35 - 65 (a loss); this run at 30K 51 - 61 (a loss); final 100 - 85 (a win)
    ordering = next(line for line in longer.splitlines() if line.startswith("| cheetah-40k | -30.0"))
    assert ordering.split(" | ")[1:4] == ["-30.0 ± 7.1 (loss)", "-10.0 ± 1.4 (loss)", "+15.0 ± 5.0 (win)"]
    # steadiness: MOORL's score at 30K (the 6th evaluation) 50 and 52; over the last 3 evaluations its lowest 45 and
    # 52, means 65 and 74; Q at 30K 6 and 7; ahead of symmetric at the last evaluation only, on each seed
    table = longer[longer.index("Steadiness:") :].splitlines()
    steady = {line.split(" | ")[1]: line for line in table if line.startswith("| cheetah-40k | ")}
    # lowest 48.5 ± 3.5 against 61 ± 1 (-12.5 ± 3.6, a loss); means 69.5 ± 4.5 against 72 ± 2 (-2.5 ± 4.9, a tie)
    moorl_row = [
        "51.0 ± 1.0",
        "48.5 ± 3.5",
        "69.5 ± 4.5",
        "6.5 ± 0.5",
        "8.5 ± 0.5",
        "0: 1/8, 1: 1/8",
        "-12.5 ± 3.6 (loss)",
        "-2.5 ± 4.9 (tie) |",
    ]
    assert steady["MOORL (K = 4)"].split(" | ")[2:] == moorl_row
    symmetric_row = ["61.0 ± 1.0", "61.0 ± 1.0", "72.0 ± 2.0", "1.0 ± 0.0", "1.0 ± 0.0", "—", "—", "— |"]
    assert steady["SAC + symmetric sampling"].split(" | ")[2:] == symmetric_row
    assert (tmp_path / "screening.png").stat().st_size > 0 and (tmp_path / "long.png").stat().st_size > 0
    # the study's variants have their own figure: none left for investigation.png
    assert not (tmp_path / "investigation.png").exists()


def test_protocol_check_applies_issue_18_rule_on_each_measure(tmp_path: Any) -> None:
    """The rule for a new default, on final and average scores: never below symmetric by > 1 SE, above the default."""
    from learning_report import Study  # type: ignore[import-not-found]

    tasks = {"a": SimpleNamespace(timesteps=10_000), "b": SimpleNamespace(timesteps=10_000)}
    variant = "moorl-symmetric-paper-horizon"
    cells = [
        # task a, seeds 0 and 1 (a seed-2 cell is left out): the variant's final 61 ± 3 against symmetric's 65 ± 5
        # (-4 ± 5.8, within one SE), its average 43 ± 4 against 55 ± 5 (-12 ± 6.4, below by more than one SE)
        _cell("a", "symmetric", 0, [40.0, 60.0], [1.0, 1.0]),
        _cell("a", "symmetric", 1, [50.0, 70.0], [1.0, 1.0]),
        _cell("a", "symmetric", 2, [900.0, 900.0], [1.0, 1.0]),
        {**_cell("a", variant, 0, [20.0, 58.0], [1.0, 1.0]), "machine": {"cpu": "AMD EPYC"}},
        _cell("a", variant, 1, [30.0, 64.0], [1.0, 1.0]),
        _cell("a", "moorl", 0, [20.0, 40.0], [1.0, 1.0]),
        _cell("a", "moorl", 1, [30.0, 50.0], [1.0, 1.0]),
        # task b, seeds 0, 1, 2: the variant above both references on both measures
        *(_cell("b", "symmetric", seed, [10.0, 20.0 + 10 * seed], [1.0, 1.0]) for seed in range(3)),
        *(_cell("b", variant, seed, [30.0, 50.0 + 10 * seed], [1.0, 1.0]) for seed in range(3)),
        *(_cell("b", "moorl", seed, [0.0, 10.0 + 10 * seed], [1.0, 1.0]) for seed in range(3)),
        # a second variant with a cell missing on task b
        *(_cell(task, "moorl-lookahead", 0, [1.0, 1.0], [1.0, 1.0]) for task in ("a", "b")),
        _cell("a", "moorl-lookahead", 1, [1.0, 1.0], [1.0, 1.0]),
        # a third variant, as good as symmetric sampling on task a, with no cell on task b
        *(_cell("a", "moorl-critic-meta", seed, [45.0, 65.0 + 10 * seed], [1.0, 1.0]) for seed in range(2)),
    ]
    study = Study(
        "Validation",
        ["b"],
        ["symmetric", "moorl", variant, "moorl-lookahead", "moorl-critic-meta"],
        ["symmetric", "moorl"],
        [0, 1, 2],
        "validation.png",
        protocol={"a": [0, 1], "b": [0, 1, 2]},
    )
    write_report(cells, tasks, ["symmetric", "moorl"], "a", ["moorl"], [0, 1, 2], str(tmp_path), [study])
    report = (tmp_path / "results.md").read_text()
    ours = report[
        report.index("Protocol check for MOORL on symmetric batches") : report.index("Protocol check for MOORL, meta")
    ]
    # the last column: where the cells ran (the fixture's cells predate the machine record, but one)
    row_a = "| a | 0, 1 | -4.0 ± 5.8 (tie) | -12.0 ± 6.4 (tie) | +16.0 ± 5.8 (win) | +8.0 ± 6.4 (tie) |"
    assert row_a + " AMD EPYC, not recorded / not recorded |" in ours
    # final: never below; +16 on a, +40 on b against the default; average: below on a; +8 and +35
    assert (
        "- On the final score: below SAC + symmetric sampling by more than one SE on no task; +28.0 against MOORL (K = 4)"
        in ours
    )
    assert ours.rstrip().endswith("over the 2 tasks: does not meet the rule.")
    assert "- On the average score: below SAC + symmetric sampling by more than one SE on a; +21.5" in ours
    assert "over the 2 tasks: meets the rule." in ours
    # a variant with cells missing: below symmetric sampling on a complete task decides the rule ("on every task"),
    # otherwise the verdict waits for the cells
    lookahead = report[report.index("Protocol check for MOORL, meta") : report.index("Protocol check for MOORL, meta-update")]
    for measure in ("final", "average"):
        assert (
            f"- On the {measure} score: below SAC + symmetric sampling by more than one SE on a: does not meet the rule, "
            "whatever the missing cells (b) show." in lookahead
        )
        assert f"- On the {measure} score: not yet, cells are missing on b." in report.split("Protocol check")[-1]
    # a variant that misses seeds is compared on the seeds it has, in the study's table and in the protocol check:
    # its seed 0 (final 1, average 1) against the references' seed 0 (symmetric 20 / 15, the default 10 / 5), not
    # against their means over 3 seeds (30 / 20 and 20 / 10)
    validation = report.split("## Validation")[1].splitlines()
    lookahead_row = next(line for line in validation if line.startswith("| b | MOORL, meta step 0.5"))
    deltas = " | ".join(f"{delta} (too few seeds for an error)" for delta in ("-19.0", "-14.0", "-9.0", "-4.0"))
    assert lookahead_row.endswith(f"| {deltas} |")
    assert f"| b | 0, 1, 2 | {deltas} |" in report


def test_report_without_matplotlib_writes_the_tables_and_names_the_extra(tmp_path: Any, monkeypatch: Any) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # `import matplotlib` raises ImportError
    tasks = {"maze": SimpleNamespace(timesteps=10_000)}
    cells = [_cell("maze", "moorl", 0, [30.0, 80.0], [2.0, 8.0])]
    with pytest.raises(ImportError, match=r"figures need matplotlib .*results\.md is written.*pip install -e '\.\[plots\]'"):
        write_report(cells, tasks, ["symmetric", "moorl"], "maze", ["moorl"], [0], str(tmp_path))
    assert "Cells done: 1." in (tmp_path / "results.md").read_text()

"""``benchmarks/learning.py list --commands``: one runnable command per missing cell, for any scheduler (issue #17)."""

import os
import shlex
import subprocess
import sys

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(REPO, "benchmarks", "learning.py")


def _list(*arguments: str) -> list[str]:
    done = subprocess.run([sys.executable, SCRIPT, *arguments], capture_output=True, text=True, check=True, cwd=REPO)
    return done.stdout.splitlines()


def test_one_command_per_missing_cell(tmp_path):
    results = tmp_path / "results"
    (results / "cells").mkdir(parents=True)
    listing = _list("--results", str(results), "list")
    assert all(line.startswith("missing ") for line in listing)
    # one cell is done: it is listed as done and gets no command
    done_cell = listing[0].split()[1]
    (results / "cells" / f"{done_cell}.json").write_text("{}")
    commands = _list("--results", str(results), "--store", str(tmp_path / "store"), "list", "--commands")
    assert len(commands) == len(listing) - 1

    task, method, seed = done_cell.split("__")
    for command in commands:
        words = shlex.split(command)
        assert words[:3] == ["OMP_NUM_THREADS=1", "python", "benchmarks/learning.py"]
        assert words[words.index("--results") + 1] == str(results)
        assert words[words.index("--store") + 1] == str(tmp_path / "store")
        cell = (words[words.index("--task") + 1], words[words.index("--method") + 1], "s" + words[words.index("--seed") + 1])
        assert cell != (task, method, seed)
    # each command is a valid command line of the script: its parser takes every argument (the task and method
    # among its choices) before the final --help stops it short of running the cell
    for command in commands[:3]:
        words = shlex.split(command)[2:]
        help_run = subprocess.run([sys.executable, *words, "--help"], capture_output=True, text=True, cwd=REPO)
        assert help_run.returncode == 0 and "--task" in help_run.stdout, help_run.stderr
    bad = subprocess.run([sys.executable, SCRIPT, "cell", "--task", "nowhere", "--help"], capture_output=True, cwd=REPO)
    assert bad.returncode != 0


def test_every_method_builds_and_records_its_options():
    """Each method of the grid (screening variants included) is a valid MOORL setting, recorded as JSON."""
    import json

    sys.path.insert(0, os.path.join(REPO, "benchmarks"))
    import learning_grid  # type: ignore[import-not-found]
    import learning_report  # type: ignore[import-not-found]

    from sb3_moorl import MOORL
    from sb3_moorl.zoo.hyperparams import constructor_hyperparams

    for method, options in learning_grid.METHODS.items():
        assert method in learning_report.LABELS, method
        options = dict(options)
        options.pop("offline", None)
        json.dumps(options)  # what the cell file records
        model_options = constructor_hyperparams(dict(options))
        model_options["policy_kwargs"] = {"net_arch": [8], **model_options.get("policy_kwargs", {})}
        model = MOORL("MlpPolicy", "Pendulum-v1", **model_options)
        for name, value in options.items():
            if name == "policy_kwargs":
                assert all(model.policy_kwargs[key] == item for key, item in value.items()), method
            elif not isinstance(value, str):
                assert getattr(model, name) == value, (method, name)


def test_issue_18_grids_and_a_started_cell(tmp_path):
    """The screening, validation and long grids, and a checkpointed cell listed as started (its command resumes it)."""
    sys.path.insert(0, os.path.join(REPO, "benchmarks"))
    import learning_cell  # type: ignore[import-not-found]
    import learning_grid  # type: ignore[import-not-found]

    screening = learning_grid.screening_grid()
    assert {task for task, _, _ in screening} == set(learning_grid.SCREENING_TASKS)
    assert {seed for _, _, seed in screening} == {0, 1}
    # the paper horizon is a screening variant, but its cells are the main grid's (3 seeds): not run twice
    assert not set(screening) & set(learning_grid.default_grid())
    assert {method for _, method, _ in screening} == set(learning_grid.SCREENING_METHODS) - set(learning_grid.MAIN_METHODS)
    validation = learning_grid.validation_grid()
    # the protocol's validation: only tasks the screening did not use, 3 seeds, none of the main grid's cells
    assert {task for task, _, _ in validation} == set(learning_grid.MAIN_TASKS) - set(learning_grid.SCREENING_TASKS)
    assert {seed for _, _, seed in validation} == set(learning_grid.SEEDS)
    assert not set(validation) & set(learning_grid.default_grid())
    long_cells = learning_grid.long_grid()
    assert all(method in ("moorl", "symmetric") for _, method, _ in long_cells)
    # a pair at a time (`run --jobs 2` runs both sides of a paired difference on one machine, side by side)
    pairs = [long_cells[i : i + 2] for i in range(0, len(long_cells), 2)]
    assert all({a[0], a[2]} == {b[0], b[2]} and {a[1], b[1]} == {"moorl", "symmetric"} for a, b in pairs)
    assert all(learning_grid.TASKS[task].timesteps == 100_000 for task, _, _ in long_cells)
    assert not {task for task, _, _ in learning_grid.default_grid()} & {
        *learning_grid.LONG_TASKS,
        *learning_grid.PAPER_BUDGET_TASKS,
    }
    # issue #35: the paper's 300K steps, 2 tasks x 3 seeds, the halfcheetah-medium pairs first, seed by seed
    paper = learning_grid.paper_budget_grid()
    assert len(paper) == 12 and all(learning_grid.TASKS[task].timesteps == 300_000 for task, _, _ in paper)
    assert [(task, seed) for task, _, seed in paper[::2]] == [
        (task, seed) for task in ("halfcheetah-medium-300k", "halfcheetah-random-300k") for seed in learning_grid.SEEDS
    ]
    paper_pairs = [paper[i : i + 2] for i in range(0, len(paper), 2)]
    assert all({a[0], a[2]} == {b[0], b[2]} and {a[1], b[1]} == {"moorl", "symmetric"} for a, b in paper_pairs)
    assert learning_grid.TASKS["halfcheetah-random-300k"].dataset_id in learning_cell.DATASET_PINS

    results = tmp_path / "results"
    task, method, seed = long_cells[0]
    folder = results / "checkpoints" / learning_grid.cell_name(task, method, seed)
    (folder / "step_10000").mkdir(parents=True)
    (folder / "step_10000" / "state.json").write_text('{"num_timesteps": 10000}')
    (folder / "latest").write_text("step_10000")
    listing = _list("--results", str(results), "list", "--grid", "long")
    assert listing[0] == f"started {learning_grid.cell_name(task, method, seed)} (checkpoint at 10000 steps)"
    assert all(line.startswith("missing ") for line in listing[1:]) and len(listing) == len(long_cells)

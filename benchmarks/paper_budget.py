"""
The paper's own budget (issue #35): MOORL against symmetric sampling over 300K steps, from the finished cells and,
for the cells still running (5 to 7 h each, over several sessions), from their latest checkpoint. A running cell is
reported as such, at the step its checkpoint reached: a partial result, never a final one.

    python benchmarks/learning.py report   # writes this section into results.md, and paper_budget.png
"""

import os
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from learning_report import COLORS, LABELS, LAST_EVALUATIONS
from learning_stats import average, final, first, format_runs, mean_se, paired_difference, per_run, series_at, value_at
from learning_stats import values_at

# Where the issue compares the two methods inside the same runs, paired by seed
COMPARISON_STEPS = (30_000, 100_000, 200_000, 300_000)
# The anneal's end: the evaluations where MOORL's default meta step, 1 - t / budget, is at most this
ANNEAL_END_STEP = 0.1
FIGURE = "paper_budget.png"

Cell = dict[str, Any]


def running_cells(
    grid: Sequence[tuple[str, str, int]], finished: Sequence[Cell], checkpoint_folder: Callable[[str, str, int], str]
) -> list[Cell]:
    """
    The grid's unfinished cells that have a checkpoint, as cells: their evaluations so far, ``running`` set.

    :param grid: the (task, method, seed) cells
    :param finished: the finished cells (a cell with a results file is never read from a checkpoint)
    :param checkpoint_folder: ``(task, method, seed) -> folder`` of a cell's checkpoints
    :return: one dict per running cell, with the keys of a results file's that the report reads
    """
    from sb3_moorl.checkpoints import read_checkpoint

    done = {(cell["task"], cell["method"], cell["seed"]) for cell in finished}
    cells = []
    for task, method, seed in grid:
        if (task, method, seed) in done:
            continue
        state = read_checkpoint(checkpoint_folder(task, method, seed))
        if state is None:
            continue
        history = state["history"]
        cells.append(
            {
                "task": task,
                "method": method,
                "seed": seed,
                "timesteps": [int(step) for step in history["timesteps"]],
                "normalized_score": [float(score) for score in history["normalized_score"]],
                "q_value": [float(q) for q in state["q_value"]],
                "running": True,
                "num_timesteps": int(state["num_timesteps"]),
            }
        )
    return cells


def section_lines(
    title: str,
    tasks: Sequence[str],
    methods: tuple[str, str],
    seeds: Sequence[int],
    cells: Sequence[Cell],
    budget: int,
) -> list[str]:
    """
    The section: what ran and how far, a table per (task, method), and ``methods[0] - methods[1]`` at
    ``COMPARISON_STEPS`` inside the same runs, paired by seed.

    :param title: the section's heading
    :param tasks: its tasks
    :param methods: (method, reference)
    :param seeds: the seeds of a complete task
    :param cells: finished and running cells of these tasks (running ones have ``running`` set)
    :param budget: the cells' number of steps
    """
    method, reference = methods
    by_key = _by_task_and_method(tasks, methods, seeds, cells)
    n_seeds = len(seeds)
    n_finished = sum(not cell.get("running") for group in by_key.values() for cell in group)
    n_cells = len(tasks) * len(methods) * n_seeds
    lines = [
        "",
        f"## {title}",
        "",
        f"{n_finished} of {n_cells} cells finished"
        + (" (a partial result: running cells are read from their latest checkpoint)." if n_finished < n_cells else "."),
        "",
        "| task | method | seed | steps done | state |",
        "| --- | --- | --- | --- | --- |",
    ]
    for task in tasks:
        for name in methods:
            for cell in sorted(by_key.get((task, name), []), key=lambda cell: cell["seed"]):
                steps = cell["timesteps"][-1] if cell["timesteps"] else 0
                state = f"running (checkpoint at {cell['num_timesteps']})" if cell.get("running") else "finished"
                lines.append(f"| {task} | {LABELS[name]} | {cell['seed']} | {steps} of {budget} | {state} |")
    lines += [
        "",
        f"Per run: the finished runs (mean ± SE over their seeds), then each running one on its own row, at the step "
        f"its checkpoint reached (never averaged with runs at another step): the first evaluation, the latest (final "
        f"where finished), the average over its evaluations, the mean and lowest of its last {LAST_EVALUATIONS} "
        f"evaluations, and Q on dataset transitions at its latest evaluation.",
        "",
        f"| task | method | runs | first evaluation | latest score | average | mean of the last {LAST_EVALUATIONS} "
        f"| lowest of the last {LAST_EVALUATIONS} | latest Q |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for task in tasks:
        for name in methods:
            group = sorted((c for c in by_key.get((task, name), []) if c["normalized_score"]), key=lambda c: c["seed"])
            finished_runs, running_runs = split_running(group)
            rows: list[tuple[str, list[Cell], Callable[[list[float]], str]]] = []
            if finished_runs or not running_runs:  # "0 finished" (missing) only where nothing runs either
                rows.append((f"{len(finished_runs)} finished", finished_runs, lambda values: format_runs(values, n_seeds)))
            for cell in running_runs:
                rows.append(
                    (f"seed {cell['seed']}, running at {cell['timesteps'][-1]}", [cell], lambda values: f"{values[0]:.1f}")
                )
            for runs_label, runs, formatted in rows:
                row = [
                    task,
                    LABELS[name],
                    runs_label,
                    *(formatted(per_run(runs, measure)) for measure in (first, final, average)),
                    formatted(per_run(runs, average, last=LAST_EVALUATIONS)),
                    formatted(per_run(runs, min, last=LAST_EVALUATIONS)),
                    formatted(per_run(runs, final, "q_value")),
                ]
                lines.append("| " + " | ".join(row) + " |")
    lines += [
        "",
        f"{LABELS[method]} - {LABELS[reference]} inside the same runs, paired by seed (the seeds where both runs reached "
        "the step; n: how many): the mean of the per-seed differences ± their standard error.",
        "",
        "| task | " + " | ".join(f"at {step // 1000}K" for step in COMPARISON_STEPS) + " |",
        "| --- |" + " --- |" * len(COMPARISON_STEPS),
    ]
    for task in tasks:
        ours = {cell["seed"]: cell for cell in by_key.get((task, method), [])}
        theirs = {cell["seed"]: cell for cell in by_key.get((task, reference), [])}
        row = []
        for step in COMPARISON_STEPS:
            pairs = [(value_at(ours[s], step), value_at(theirs[s], step)) for s in sorted(ours.keys() & theirs.keys())]
            row.append(paired_difference([(a, b) for a, b in pairs if a is not None and b is not None]))
        lines.append(f"| {task} | " + " | ".join(row) + " |")
    return lines


def anneal_end_lines(
    tasks: Sequence[str], methods: tuple[str, str], seeds: Sequence[int], cells: Sequence[Cell], budget: int
) -> list[str]:
    """
    Where the issue asks whether the result turns on the anneal's end: ``methods[0] - methods[1]`` over the
    evaluations where the meta step is at most ``ANNEAL_END_STEP``, paired by seed, and per seed at how many
    evaluations ``methods[0]`` is ahead.

    :param tasks: the tasks
    :param methods: (method, reference)
    :param seeds: the seeds
    :param cells: finished and running cells (running ones count in the evaluations ahead, not in the anneal's end)
    :param budget: the cells' number of steps (the anneal's end)
    """
    method, reference = methods
    by_key = _by_task_and_method(tasks, methods, seeds, cells)
    start = round((1 - ANNEAL_END_STEP) * budget)
    lines = [
        "",
        f"Over the anneal's end (the evaluations from {start // 1000}K, where MOORL's meta step 1 - t / {budget // 1000}K "
        f"is at most {ANNEAL_END_STEP:g}; seeds where both runs finished): the mean score there, paired by seed. And per "
        f"seed, at how many of the evaluations both runs reached {LABELS[method]} is ahead. With n = 3 or fewer, "
        "a difference within two standard errors is no order.",
        "",
        f"| task | {LABELS[method]} - {LABELS[reference]} from {start // 1000}K | evaluations ahead (seed: ahead of both "
        "reached) |",
        "| --- | --- | --- |",
    ]
    for task in tasks:
        ours = {cell["seed"]: cell for cell in by_key.get((task, method), [])}
        theirs = {cell["seed"]: cell for cell in by_key.get((task, reference), [])}
        seeds_both = sorted(ours.keys() & theirs.keys())
        window: list[tuple[float, float]] = []
        for s in seeds_both:
            our_mean, their_mean = _mean_from(ours[s], start), _mean_from(theirs[s], start)
            if not ours[s].get("running") and not theirs[s].get("running") and our_mean is not None and their_mean is not None:
                window.append((our_mean, their_mean))
        ahead = []
        for s in seeds_both:
            our_scores, their_scores = series_at(ours[s]), series_at(theirs[s])
            steps = our_scores.keys() & their_scores.keys()
            ahead.append(f"{s}: {sum(our_scores[step] > their_scores[step] for step in steps)} of {len(steps)}")
        lines.append(f"| {task} | {paired_difference(window)} | {'; '.join(ahead) or '—'} |")
    return lines


def across_budgets_lines(
    tasks: Sequence[str],
    methods: tuple[str, str],
    seeds: Sequence[int],
    cells: Sequence[Cell],
    shorter: Mapping[str, Sequence[tuple[str, int]]],
    budget: int,
) -> list[str]:
    """
    Where the issue asks whether the ordering changes between 30K, 100K and 300K: ``methods[0] - methods[1]`` on
    the final score of separate runs at each budget (each with its meta step annealed over its own run), paired by
    seed, and the order that the difference gives.

    :param tasks: the 300K tasks
    :param methods: (method, reference)
    :param seeds: the seeds
    :param cells: every finished cell (running ones are left out: their score is not final; a seed counts where
        both methods' runs finished)
    :param shorter: per task, the (task, budget) of its shorter runs on the same dataset, shortest first
    :param budget: the 300K tasks' number of steps
    """
    method, reference = methods
    lines = [
        "",
        f"Across budgets: the final score of separate runs of each budget (the meta step annealed over each run's own "
        f"budget), over the seeds where both runs finished, and {LABELS[method]} - {LABELS[reference]} paired by seed. "
        "Order: a paired difference beyond two standard errors, else within two (no order); with n = 3, two standard "
        "errors is about an 82 % interval (Student's t, 2 degrees of freedom), not a significance test.",
        "",
        f"| task | runs | {LABELS[method]} | {LABELS[reference]} | difference, paired | order |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    runs = [(task, *run) for task in tasks for run in [*shorter.get(task, ()), (task, budget)]]
    finished, _ = split_running(cells)
    by_key = _by_task_and_method([run_task for _, run_task, _ in runs], methods, seeds, finished)
    for task, run_task, run_budget in runs:
        ours = {cell["seed"]: final(cell["normalized_score"]) for cell in by_key.get((run_task, method), [])}
        theirs = {cell["seed"]: final(cell["normalized_score"]) for cell in by_key.get((run_task, reference), [])}
        both = sorted(ours.keys() & theirs.keys())
        pairs = [(ours[s], theirs[s]) for s in both]
        row = [
            task,
            f"{run_budget // 1000}K ({run_task})",
            format_runs([ours[s] for s in both], len(seeds)),
            format_runs([theirs[s] for s in both], len(seeds)),
            paired_difference(pairs),
            _paired_order(pairs, LABELS[method], LABELS[reference]),
        ]
        lines.append("| " + " | ".join(row) + " |")
    return lines


def _paired_order(pairs: Sequence[tuple[float, float]], ours: str, theirs: str) -> str:
    """Which side a paired difference puts ahead, beyond two standard errors ("—" under two pairs)."""
    if len(pairs) < 2:
        return "—"
    mean, se = mean_se([a - b for a, b in pairs])
    if not np.isfinite(mean) or not np.isfinite(se):  # a run that diverged: no order to read
        return "—"
    if abs(mean) <= 2 * se:
        return "within two SE"
    return f"{ours if mean > 0 else theirs} ahead"


def _by_task_and_method(
    tasks: Sequence[str], methods: tuple[str, str], seeds: Sequence[int], cells: Sequence[Cell]
) -> dict[tuple[str, str], list[Cell]]:
    by_key: dict[tuple[str, str], list[Cell]] = {}
    for cell in cells:
        if cell["task"] in tasks and cell["method"] in methods and cell["seed"] in seeds:
            by_key.setdefault((cell["task"], cell["method"]), []).append(cell)
    return by_key


def split_running(cells: Sequence[Cell]) -> tuple[list[Cell], list[Cell]]:
    """The finished runs and the running ones (``running`` set: read from a checkpoint), each in the given order."""
    return [cell for cell in cells if not cell.get("running")], [cell for cell in cells if cell.get("running")]


def _mean_from(cell: Cell, start: int) -> float | None:
    """The mean score of a run over its evaluations from ``start`` on (None where it has none)."""
    scores = [score for step, score in series_at(cell).items() if step >= start]
    return float(np.mean(scores)) if scores else None


def _mean_by_step(cells: Sequence[Cell], key: str) -> tuple[list[int], list[float]]:
    """The steps any of the runs reached, and at each the mean of ``key`` over the runs that reached it."""
    steps = sorted({step for cell in cells for step in series_at(cell, key)})
    return steps, [float(np.mean(values_at(cells, step, key))) for step in steps]


def runs_label(finished: int, running: int) -> str:
    """
    What a curve's mean is over, in its legend: the finished runs where there are any (a running run beside them is
    drawn dashed and left out, as the tables leave it out), the running ones otherwise.

    :param finished: The finished runs
    :param running: The runs still running (cut at their latest checkpoint)
    :return: E.g. "3 runs", "1 run, running" or "2 runs; 1 running, dashed, not in the mean"
    """
    runs = finished or running
    text = f"{runs} run" + ("" if runs == 1 else "s")
    if running == 0:
        return text
    return f"{text}, running" if finished == 0 else f"{text}; {running} running, dashed, not in the mean"


def mean_curve(cells: Sequence[Cell], key: str) -> tuple[list[int], list[float]]:
    """
    A method's thick curve: at each step, the mean of ``key`` over the finished runs that reached it, or over the
    running ones where none has finished. A running run averaged in would move the mean where it stops.

    :param cells: one method's runs of one task, finished and running (``running`` set)
    :param key: ``"normalized_score"`` or ``"q_value"``
    :return: the steps and the means
    """
    finished, running = split_running(cells)
    return _mean_by_step(finished or running, key)


def plot(
    tasks: Sequence[str],
    methods: tuple[str, str],
    seeds: Sequence[int],
    cells: Sequence[Cell],
    budget: int,
    output: str,
    shorter: Mapping[str, tuple[str, Sequence[Cell]]] | None = None,
) -> str:
    """
    Score and Q over the run, per seed (thin; dashed while running) and their mean (thick: ``mean_curve``), with
    MOORL's meta step size (``1 - t / budget``, the default anneal) on the score panel, and the mean curves of a
    shorter run of the task (``shorter``: task -> its name and cells) dashed beside them.

    :param tasks: the tasks, a row of two panels (score, Q) each
    :param methods: (method, reference)
    :param seeds: the seeds drawn
    :param cells: finished and running cells (running ones have ``running`` set)
    :param budget: the cells' number of steps (the x axis, and the anneal's end)
    :param output: the folder of the figure
    :param shorter: for a task, a shorter run's name and cells, drawn dashed (the 100K runs beside the 300K ones)
    :return: the figure's file name
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(tasks), 2, figsize=(12, 4.0 * len(tasks)), squeeze=False)
    for (score_ax, q_ax), task in zip(axes, tasks, strict=True):
        for key, ax, ylabel in (
            ("normalized_score", score_ax, "normalised score"),
            ("q_value", q_ax, "mean Q on dataset batch"),
        ):
            for name in methods:
                group = [c for c in cells if c["task"] == task and c["method"] == name and c["seed"] in seeds and c[key]]
                for cell in group:
                    style = "--" if cell.get("running") else "-"
                    steps = cell["timesteps"][: len(cell[key])]
                    ax.plot(steps, cell[key], style, color=COLORS[name], alpha=0.3, linewidth=0.8)
                if group:
                    finished, running = split_running(group)
                    label = f"{LABELS[name]} ({runs_label(len(finished), len(running))})"
                    ax.plot(*mean_curve(group, key), "o-", color=COLORS[name], linewidth=2, markersize=3, label=label)
                if shorter and task in shorter:
                    short_name, short_cells = shorter[task]
                    short = [c for c in short_cells if c["method"] == name and c[key]]
                    if short:
                        ax.plot(  # above the longer runs' mean, which it may follow closely
                            *_mean_by_step(short, key),
                            "x--",
                            color=COLORS[name],
                            linewidth=1.2,
                            markersize=4,
                            zorder=3,
                            label=f"{LABELS[name]}, {short_name} ({len(short)} runs)",
                        )
            ax.set_title(f"{task}: {ylabel}")
            if not ax.get_legend_handles_labels()[0]:
                ax.text(0.5, 0.5, "no cells yet", ha="center", va="center", transform=ax.transAxes, color="gray")
            ax.set_xlim(0, budget)
            ax.set_xlabel("environment steps")
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3)
        step_ax = score_ax.twinx()
        step_ax.plot([0, budget], [1.0, 0.0], ":", color="gray")
        step_ax.set_ylim(0, 1.05)
        step_ax.set_ylabel("MOORL's meta step size (dotted)", color="gray")
        # The anneal's end: the stretch the section's "from 270K" column averages
        anneal_end = f"meta step <= {ANNEAL_END_STEP:g}"
        score_ax.axvspan((1 - ANNEAL_END_STEP) * budget, budget, color="gray", alpha=0.12, label=anneal_end)
        if len(score_ax.get_legend_handles_labels()[0]) > 1:
            score_ax.legend(fontsize=7, loc="lower right")  # the curves rise from the lower left
    fig.suptitle(f"The paper's budget: {LABELS[methods[0]]} and {LABELS[methods[1]]}, seeds {list(seeds)}")
    fig.tight_layout()
    fig.savefig(os.path.join(output, FIGURE), dpi=110)
    plt.close(fig)
    return FIGURE

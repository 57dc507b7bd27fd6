"""
Learning benchmark: does MOORL learn faster from offline + online data than SAC alone and than naive mixing?

A grid of (task, method, seed) cells. Each cell is one process that trains for the task's budget (the annealed meta
step size follows ``meta_horizon``, or the run's length; a resumed cell goes on with ``reset_num_timesteps=False``),
evaluated every ``eval_freq`` steps with 10 deterministic episodes, scored D4RL-normalised against the dataset's
reference scores. Each cell writes its own JSON file as soon as it ends; finished cells are skipped, so the grid can
be spread over several sessions and machines.

    python benchmarks/learning.py datasets            # build the tasks' datasets (teachers in ../shared/agents), pinned:
                                                      # the cells' reference scores, medium noise and sizes,
                                                      # dataset_pins.json; the committed builds are copied
    python benchmarks/learning.py datasets --overwrite --only local/hopper/medium-v0   # rebuild one of them
    python benchmarks/learning.py run --jobs 2        # run the missing cells, two processes
    python benchmarks/learning.py run --tasks hopper-medium --methods moorl --seeds 0
    python benchmarks/learning.py report              # table (markdown) and curves (PNG) from the finished cells
    python benchmarks/learning.py list                # which cells are done / started / missing
    python benchmarks/learning.py list --commands | parallel -j 2   # one command per missing cell, any scheduler
    python benchmarks/learning.py run --grid screening   # issue #18: meta-step variants, 2 tuning tasks x 2 seeds
    python benchmarks/learning.py run --grid validation  # issue #18: the chosen variants on the other 5 tasks, 3 seeds
    python benchmarks/learning.py run --grid long        # issue #18: 100K cells, resumable
    python benchmarks/learning.py run --grid paper-budget   # issue #35: 300K cells, 2 tasks x 3 seeds, resumable
    python benchmarks/learning.py run --grid paper-budget --stop-by 21:45   # each cell stops after its last
                                                      # checkpoint before 21:45 (exit status 75), none lost

Methods (one class, six settings, same gradient budget: 4 SAC gradient steps per environment step):
``sac`` (online only, ``meta_update=False``), ``symmetric`` (every batch half offline, half online, no
meta-update), ``moorl`` (paper defaults, K = 4, the meta step annealed over the cell's own 30K steps),
``moorl-paper-horizon`` (the same, annealed over the paper's 300K-step run: ``meta_horizon=300_000``), and
``moorl-k2`` / ``moorl-k6`` for the inner-step ablation.

This module is the command line; the grid (tasks, methods, seeds, the grids above) is ``learning_grid.py``, a cell's
run and its files ``learning_cell.py``, the report ``learning_report.py`` (with ``aggregates.py`` and
``paper_budget.py``).
"""

import argparse
import datetime
import math
import os
import shlex
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import learning_cell
from learning_cell import (
    DATASET_PINS_FILE,
    DEFAULT_RESULTS,
    HERE,
    STOPPED_EXIT_CODE,
    CellStopped,
    cell_path,
    checkpoint_folder,
    run_cell,
)
from learning_grid import (
    ABLATION_METHODS,
    ABLATION_TASK,
    GRIDS,
    LONG_METHODS,
    LONG_TASKS,
    MAIN_METHODS,
    MAIN_TASKS,
    METHODS,
    PAPER_BUDGET_TASKS,
    SCREENING_METHODS,
    SCREENING_REFERENCES,
    SCREENING_SEEDS,
    SCREENING_TASKS,
    SEEDS,
    TASKS,
    VALIDATION_METHODS,
    VALIDATION_TASKS,
    cell_name,
    paper_budget_grid,
)

DEFAULT_STORE = os.path.join(HERE, ".minari")  # git-ignored: datasets are rebuilt, not committed, but for
# the builds in COMMITTED_DATASETS, which `datasets` copies into the store


def parse_stop_by(text: str, now: datetime.datetime | None = None) -> float:
    """
    A stop time as seconds since the epoch: ``HH:MM`` (the next such time of day, local: tomorrow's if it has
    passed today), ``+MIN`` (minutes from now) or ``@SEC`` (seconds since the epoch, as ``run`` hands its cells).

    :param text: The ``--stop-by`` argument
    :param now: The current time (tests)
    :raises argparse.ArgumentTypeError: for any other text, a NaN or an infinity
    """
    now = now or datetime.datetime.now()
    try:
        if text.startswith("@"):
            stop = float(text[1:])
        elif text.startswith("+"):
            stop = now.timestamp() + 60.0 * float(text[1:])
        else:
            hours, minutes = (int(part) for part in text.split(":"))
            moment = now.replace(hour=hours, minute=minutes, second=0, microsecond=0)
            stop = (moment if moment > now else moment + datetime.timedelta(days=1)).timestamp()
    except ValueError:
        stop = math.nan
    if not math.isfinite(stop):
        raise argparse.ArgumentTypeError(f"--stop-by {text!r}: give HH:MM (a time of day), +MIN (minutes) or @SEC (epoch)")
    return stop


def _cell_arguments(task: str, method: str, seed: int) -> list[str]:
    """The ``cell`` command's arguments for one cell."""
    return ["cell", "--task", task, "--method", method, "--seed", str(seed)]


def command_run(args: argparse.Namespace) -> None:
    """Run the missing cells of a grid (or of an explicit product), each in its own process, ``args.jobs`` at a time."""
    results = learning_cell.RESULTS
    if args.methods:  # an explicit product, investigation methods included
        tasks, seeds = args.tasks or list(MAIN_TASKS), args.seeds or list(SEEDS)
        grid = [(task, method, seed) for task in tasks for method in args.methods for seed in seeds]
    else:
        grid = [
            cell
            for cell in GRIDS[args.grid]()
            if (not args.tasks or cell[0] in args.tasks) and (not args.seeds or cell[2] in args.seeds)
        ]
    todo = [cell for cell in grid if not os.path.exists(cell_path(*cell))]
    print(f"{len(grid) - len(todo)} of {len(grid)} cells done, {len(todo)} to run with {args.jobs} jobs")
    if args.max_cells:
        todo = todo[: args.max_cells]
    os.makedirs(os.path.join(results, "logs"), exist_ok=True)
    stop_by = args.stop_by
    if stop_by is not None:
        print(f"cells stop by {time.strftime('%Y-%m-%d %H:%M:%S', time.localtime(stop_by))}, each after a checkpoint")
    stopped = False  # once a cell has stopped for the stop time, no other starts

    def launch(cell: tuple[str, str, int]) -> None:
        nonlocal stopped
        if stop_by is not None and (stopped or learning_cell._now() >= stop_by):
            print(f"{cell_name(*cell)}: not started (stop time)", flush=True)
            return
        log_path = os.path.join(results, "logs", cell_name(*cell) + ".log")
        command = [sys.executable, __file__, "--results", results, *_cell_arguments(*cell)]
        command += ["--timesteps", str(args.timesteps)] if args.timesteps else []
        command += ["--stop-by", f"@{stop_by}"] if stop_by is not None else []
        start = time.perf_counter()
        with open(log_path, "w") as log:
            code = subprocess.call(command, stdout=log, stderr=subprocess.STDOUT, env={**os.environ, "OMP_NUM_THREADS": "1"})
        if code == STOPPED_EXIT_CODE:
            stopped = True
            status = "stopped for the stop time after a checkpoint (resume: run again)"
        else:
            status = "done" if code == 0 else f"FAILED (exit {code}, see {log_path})"
        print(f"{cell_name(*cell)}: {status} in {time.perf_counter() - start:.0f} s", flush=True)

    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        list(pool.map(launch, todo))


def cell_command(task: str, method: str, seed: int, store: str) -> str:
    """The shell command that runs one cell, from the repository root (for any scheduler, issue #17)."""
    root = os.path.dirname(HERE)

    def relative(path: str) -> str:
        path = os.path.abspath(path)
        return os.path.relpath(path, root) if path.startswith(root + os.sep) else path

    arguments = ["--store", relative(store), "--results", relative(learning_cell.RESULTS)]
    arguments += _cell_arguments(task, method, seed)
    return "OMP_NUM_THREADS=1 python benchmarks/learning.py " + " ".join(shlex.quote(argument) for argument in arguments)


def command_list(args: argparse.Namespace) -> None:
    """Print each cell of a grid as done, started (checkpointed) or missing, or the commands of the missing ones."""
    from sb3_moorl.checkpoints import read_checkpoint

    for cell in GRIDS[args.grid]():
        done = os.path.exists(cell_path(*cell))
        if args.commands:
            if not done:
                print(cell_command(*cell, store=args.store))
            continue
        checkpoint = None if done else read_checkpoint(checkpoint_folder(*cell))
        if checkpoint is not None:  # an interrupted cell: its command resumes it
            steps, hours = checkpoint["num_timesteps"], checkpoint.get("wall_time_s", 0.0) / 3600
            pace = f", {hours:.1f} h so far" if hours else ""
            if hours and steps:  # what is left at the pace so far (two cells side by side, as the grid runs them)
                pace += f", about {hours * (TASKS[cell[0]].timesteps - steps) / steps:.1f} h left at that pace"
            print(f"started {cell_name(*cell)} (checkpoint at {steps} steps{pace})")
        else:
            print(("done    " if done else "missing ") + cell_name(*cell))


def committed_datasets() -> list[str]:
    """The dataset ids whose builds travel with the repository (``benchmarks/datasets/<id>``, Minari's layout)."""
    found = []
    for folder, _, files in os.walk(learning_cell.COMMITTED_DATASETS):
        if os.path.basename(folder) == "data" and "metadata.json" in files:  # <id>/data/metadata.json
            found.append(os.path.relpath(os.path.dirname(folder), learning_cell.COMMITTED_DATASETS).replace(os.sep, "/"))
    return sorted(found)


def copy_committed_dataset(dataset_id: str, store: str, overwrite: bool) -> bool:
    """
    Copy the committed build of ``dataset_id`` into ``store``, the committed folder only read: the cells of the
    300K grid learn from it on any CPU (another CPU builds other episodes, issue #35).

    :return: whether it was copied (False: the store holds it and ``overwrite`` is off)
    """
    source, target = os.path.join(learning_cell.COMMITTED_DATASETS, dataset_id), os.path.join(store, dataset_id)
    if os.path.realpath(target) == os.path.realpath(source):
        raise SystemExit(f"The store {store} is the committed datasets' folder: give another store (--store)")
    if os.path.exists(target) and not overwrite:
        print(f"== {dataset_id} exists, skipped (--overwrite replaces it with the committed build)")
        return False
    staging = target + ".copying"
    shutil.rmtree(staging, ignore_errors=True)
    shutil.copytree(source, staging)
    shutil.rmtree(target, ignore_errors=True)
    os.replace(staging, target)  # the store never holds half a copy under the dataset's name
    print(f"== {dataset_id} copied from {os.path.relpath(source, os.path.dirname(HERE))}")
    return True


def command_datasets(args: argparse.Namespace) -> None:
    """
    Build the datasets of the tasks with the project's collector (scripts/build_datasets.sh); those committed with
    the repository (:func:`committed_datasets`) are copied instead.
    """
    script = os.path.join(HERE, os.pardir, "scripts", "build_datasets.sh")
    env = {**os.environ, "DATASETS": "hopper halfcheetah walker2d pointmaze mountaincar", "STEPS": str(args.steps)}
    env.update(PINS=DATASET_PINS_FILE, **({"OVERWRITE": "1"} if args.overwrite else {}))
    if args.only:
        known = sorted({task.dataset_id for task in TASKS.values()})
        unknown = [dataset_id for dataset_id in args.only if dataset_id not in known]
        if unknown:
            raise SystemExit(
                f"--only: {', '.join(unknown)} is not a dataset of the grid's tasks; they are: {', '.join(known)}"
            )
        env["ONLY"] = " ".join(args.only)
    committed = committed_datasets()
    for dataset_id in committed:
        if not args.only or dataset_id in args.only:
            copy_committed_dataset(dataset_id, os.environ["MINARI_DATASETS_PATH"], args.overwrite)
    if args.only and set(args.only) <= set(committed):
        return  # nothing to build: the script would only look up teacher policies it does not need
    env["SKIP"] = " ".join(committed)
    # The grid's qualities: medium-replay (a training run per environment, hours) is not one of its tasks
    env.setdefault("LEVELS", "random medium expert medium-expert")
    env.setdefault("AGENTS_DIR", os.path.join(HERE, os.pardir, os.pardir, "shared", "agents"))
    subprocess.run(["bash", script], env=env, check=True)


def command_report(args: argparse.Namespace) -> None:
    """Write the report (``results.md`` and the figures) of every finished cell, and of the running 300K cells."""
    import paper_budget  # type: ignore[import-not-found]
    from aggregates import Aggregate  # type: ignore[import-not-found]
    from learning_report import Study, default_aggregates, write_report  # type: ignore[import-not-found]

    results = learning_cell.RESULTS
    studies = [
        Study(
            "Screening of meta steps (issue #18)",
            SCREENING_TASKS,
            SCREENING_REFERENCES + SCREENING_METHODS,
            SCREENING_REFERENCES,
            SCREENING_SEEDS,
            "screening.png",
        ),
        Study(
            "Validation of the screening's choice (issue #18)",
            VALIDATION_TASKS,
            SCREENING_REFERENCES + VALIDATION_METHODS,
            SCREENING_REFERENCES,
            SEEDS,
            "validation.png",
            protocol={
                **{task: SCREENING_SEEDS for task in SCREENING_TASKS},
                **{task: SEEDS for task in VALIDATION_TASKS},
            },
        ),
        Study(
            "Longer budgets (issue #18)",
            tuple(LONG_TASKS),
            LONG_METHODS,
            ("symmetric",),
            SEEDS,
            "long_runs.png",
            LONG_TASKS,
        ),
    ]
    main_tasks = {name: TASKS[name] for name in MAIN_TASKS}
    cells = learning_cell.load_cells()
    # Issue #35: the 300K cells outlive sessions; the running ones are reported from their latest checkpoint
    budget_tasks, budget = tuple(PAPER_BUDGET_TASKS), TASKS["halfcheetah-medium-300k"].timesteps
    running = paper_budget.running_cells(paper_budget_grid(), cells, checkpoint_folder)
    budget_cells = [cell for cell in cells if cell["task"] in PAPER_BUDGET_TASKS] + running
    title = "The paper's budget, 300K steps (issue #35)"
    budget_lines = paper_budget.section_lines(title, budget_tasks, LONG_METHODS, SEEDS, budget_cells, budget)
    budget_lines += paper_budget.anneal_end_lines(budget_tasks, LONG_METHODS, SEEDS, budget_cells, budget)
    # the shorter runs on each 300K task's dataset: the 30K task it lengthens, then that task's 100K runs
    shorter_tasks = {
        task: [base, *(long_task for long_task, its_base in LONG_TASKS.items() if its_base == base)]
        for task, base in PAPER_BUDGET_TASKS.items()
        if base is not None
    }
    shorter_runs = {
        task: sorted(((name, TASKS[name].timesteps) for name in names), key=lambda run: run[1])
        for task, names in shorter_tasks.items()
    }
    budget_lines += paper_budget.across_budgets_lines(budget_tasks, LONG_METHODS, SEEDS, cells, shorter_runs, budget)
    comparison = [(LONG_METHODS[0], LONG_METHODS[1])]  # finished cells only: the aggregate of complete runs
    aggregates = default_aggregates(main_tasks, MAIN_METHODS, SEEDS, studies)
    aggregates.append(Aggregate(title, budget_tasks, LONG_METHODS, SEEDS, comparison, "paper_budget"))
    write_report(
        cells,
        main_tasks,
        MAIN_METHODS,
        ABLATION_TASK,
        ABLATION_METHODS,
        SEEDS,
        results,
        studies=studies,
        aggregates=aggregates,
        extra_lines=budget_lines,
        extra_figures=[paper_budget.FIGURE],
    )
    # beside each 300K task, the 100K runs of the same 30K task (their meta step annealed over 100K)
    shorter = {
        task: (hundred_k, [cell for cell in cells if cell["task"] == hundred_k])
        for task, names in shorter_tasks.items()
        for hundred_k in names[1:]
    }
    paper_budget.plot(budget_tasks, LONG_METHODS, SEEDS, budget_cells, budget, results, shorter)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--store", default=os.environ.get("MINARI_DATASETS_PATH", DEFAULT_STORE), help="Minari store")
    parser.add_argument("--results", default=DEFAULT_RESULTS, help="results folder (cells/ inside)")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run the missing cells")
    run.add_argument("--jobs", type=int, default=2)
    run.add_argument("--grid", choices=list(GRIDS), default="main", help="which grid (without --methods)")
    run.add_argument("--tasks", nargs="*", choices=list(TASKS))
    run.add_argument("--methods", nargs="*", choices=list(METHODS))
    run.add_argument("--seeds", nargs="*", type=int)
    run.add_argument("--max-cells", type=int, default=0, help="run at most this many cells")
    run.add_argument("--timesteps", type=int, default=0, help="override the tasks' budgets (use another --results)")
    stop_help = (
        "HH:MM, +MIN or @SEC: after each checkpoint a cell stops (exit status 75) if the next one, at the pace of "
        "the last interval, would come later; resumable, no step lost (issue #35); a slower cell stops at the time "
        "itself, resuming from its latest checkpoint"
    )
    run.add_argument("--stop-by", type=parse_stop_by, help=stop_help + "; no cell starts after it")
    cell = sub.add_parser("cell", help="run one cell in this process")
    cell.add_argument("--task", required=True, choices=list(TASKS))
    cell.add_argument("--method", required=True, choices=list(METHODS))
    cell.add_argument("--seed", type=int, required=True)
    cell.add_argument("--progress-bar", action="store_true")
    cell.add_argument("--timesteps", type=int, default=0, help="override the task's budget (smoke runs)")
    cell.add_argument("--eval-freq", type=int, default=0, help="override the task's evaluation frequency")
    cell.add_argument("--stop-by", type=parse_stop_by, help=stop_help)
    sub.add_parser("report", help="rebuild the table and the plots from the finished cells")
    listing = sub.add_parser("list", help="list done, started (checkpointed) and missing cells")
    listing.add_argument("--grid", choices=list(GRIDS), default="main")
    listing.add_argument(
        "--commands",
        action="store_true",
        help="print one shell command per missing cell instead (run from the repository root; for a job array, "
        "GNU parallel or several machines sharing the results folder)",
    )
    datasets = sub.add_parser("datasets", help="build the local datasets")
    datasets.add_argument("--steps", type=int, default=100_000, help="transitions per locomotion dataset")
    datasets.add_argument("--overwrite", action="store_true", help="rebuild the datasets that exist")
    datasets.add_argument("--only", nargs="+", metavar="ID", help="build these dataset IDs alone, e.g. local/hopper/medium-v0")
    args = parser.parse_args()
    os.environ["MINARI_DATASETS_PATH"] = os.path.abspath(args.store)
    learning_cell.set_results_folder(args.results)

    if args.command == "run":
        command_run(args)
    elif args.command == "cell":
        try:
            run_cell(
                args.task, args.method, args.seed, args.progress_bar, args.timesteps, args.eval_freq, stop_by=args.stop_by
            )
        except CellStopped as stop:
            print(f"{cell_name(args.task, args.method, args.seed)}: {stop}", flush=True)
            sys.exit(STOPPED_EXIT_CODE)
    elif args.command == "report":
        command_report(args)
    elif args.command == "list":
        command_list(args)
    elif args.command == "datasets":
        command_datasets(args)


if __name__ == "__main__":
    main()

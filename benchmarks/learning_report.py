"""
Table (markdown) and learning curves (PNG) of the learning benchmark, rebuilt from whatever cells are done: the main
tables, a section per study (issue #18's screening, validation and longer budgets) and the aggregates over tasks
(``aggregates.py``). The formulas of its numbers are ``learning_stats.py``'s.
"""

import os
from collections import Counter, defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from aggregates import Aggregate, compute, figures, plot, report_lines
from learning_cell import NOT_RECORDED
from learning_stats import (
    average,
    curves,
    delta_se,
    difference,
    final,
    first,
    format_runs,
    per_run,
    series_at,
    values_at,
)

LAST_EVALUATIONS = 10  # the steadiness table's window: 55K-100K of a 100K run evaluated every 5K (issue #18)
LABELS = {
    "sac": "SAC (online only)",
    "symmetric": "SAC + symmetric sampling",
    "moorl": "MOORL (K = 4)",
    "moorl-paper-horizon": "MOORL, meta step annealed over 300K (paper horizon)",
    "moorl-k2": "MOORL K = 2",
    "moorl-k6": "MOORL K = 6",
    "alternate": "SAC, one buffer per iteration (no meta-update)",
    "moorl-symmetric": "MOORL on symmetric batches",
    "moorl-adam": "MOORL, Adam meta-optimizer (lr 3e-4 -> 0)",
    "moorl-meta-target": "MOORL, target tracks the meta critic",
    "moorl-const-meta": "MOORL, constant meta step 0.5 (no anneal)",
    # Issue #14: what "symmetric" measured before it mixed every batch (2 pure offline, then 2 pure online batches)
    "offline-then-online": "SAC, 2 offline then 2 online batches per iteration",
    "moorl-offline-then-online": "MOORL, 2 offline then 2 online batches per iteration",
    # Issue #18 screening
    "moorl-lookahead": "MOORL, meta step 0.5, inner lr 6e-4 (Lookahead-style)",
    "moorl-critic-meta": "MOORL, meta-update of the critic only",
    "moorl-actor-meta": "MOORL, meta-update of the actor only",
    "moorl-adam-1.2e-3": "MOORL, Adam meta-optimizer, lr 1.2e-3",
    "moorl-adam-1.2e-3-paper-horizon": "MOORL, Adam meta-optimizer, lr 1.2e-3 -> 0 over 300K",
    "moorl-symmetric-paper-horizon": "MOORL on symmetric batches, paper horizon",
    "alternate-lr-1.5e-4": "SAC, one buffer per iteration, lr 1.5e-4",
    "moorl-inner-beta1-0": "MOORL, inner Adam beta1 = 0 (Reptile's)",
    "symmetric-lr-anneal": "SAC + symmetric sampling, lr 3e-4 -> 0",
}

# The differences of the main tables: (method, baseline, column title), shown where both methods are in the grid
COMPARISONS = (
    ("moorl", "symmetric", "MOORL - symmetric"),
    ("moorl-paper-horizon", "symmetric", "MOORL (paper horizon) - symmetric"),
    ("moorl", "sac", "MOORL - SAC"),
)


@dataclass
class Study:
    """
    A group of cells reported in its own table and figure (issue #18: the screening, the longer budgets).

    :param title: the section's heading
    :param tasks: its tasks (rows of the table, panels of the figure)
    :param methods: its methods, references first
    :param references: the methods every other one is compared with (differences in the table)
    :param seeds: the seeds it uses; cells of other seeds are left out, so that all methods share their seeds
    :param figure: file name of its figure
    :param based_on: for a longer budget, the 30K task each task lengthens: the table then sets the ordering of
        the first method against the first reference at 30K (that grid) beside the one at this budget
    :param protocol: issue #18's rule for changing MOORL's default, checked for each variant on these tasks (each
        with the seeds to pair on): the references must be symmetric sampling, then MOORL's current default
    """

    title: str
    tasks: Sequence[str]
    methods: Sequence[str]
    references: Sequence[str]
    seeds: Sequence[int]
    figure: str
    based_on: Mapping[str, str] = field(default_factory=dict)
    protocol: Mapping[str, Sequence[int]] = field(default_factory=dict)


# One colour per method in every figure, in the order of LABELS: matplotlib's ten, then named colours chosen
# to stand apart from the others of the same figure (C10 would repeat C0)
_PALETTE = [f"C{i}" for i in range(10)] + [
    "black", "gold", "teal", "navy", "turquoise", "maroon", "magenta", "sienna", "slategray", "deepskyblue", "darkviolet",
    "goldenrod",
]  # fmt: skip
# zip(strict=True): a method added without a colour fails here rather than silently reusing another method's
COLORS = dict(zip(LABELS, _PALETTE, strict=True))


def write_report(
    cells: list[dict[str, Any]],
    tasks: dict[str, Any],
    main_methods: Sequence[str],
    ablation_task: str,
    ablation_methods: Sequence[str],
    seeds: Sequence[int],
    output: str,
    studies: Sequence[Study] = (),
    aggregates: Sequence[Aggregate] | None = None,
    extra_lines: Sequence[str] = (),
    extra_figures: Sequence[str] = (),
) -> None:
    """
    Write ``results.md`` and ``curves.png``, ``ablation_k.png``, ``q_values.png``, ``investigation.png`` into ``output``,
    a section and a figure per study, and the aggregates over tasks with their figures (where rliable is installed).

    :param cells: the finished cells (one dict per results file)
    :param tasks: the task table of ``learning.py``
    :param main_methods: the methods compared on every task
    :param ablation_task: the task of the inner-step ablation
    :param ablation_methods: the methods of the ablation
    :param seeds: the seeds of a complete cell group
    :param output: folder of the report
    :param studies: groups of cells with their own section and figure (their methods leave ``investigation.png``)
    :param aggregates: the groups of tasks aggregated with rliable (default: ``default_aggregates``)
    :param extra_lines: sections written after the studies' (issue #35: the paper's budget, running cells included)
    :param extra_figures: the figures those sections' writers make, listed with the others
    """
    by_key: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for cell in cells:
        by_key[(cell["task"], cell["method"])].append(cell)
    n_seeds = len(seeds)

    def finals(task: str, method: str) -> list[float]:
        return per_run(by_key.get((task, method), []), final)

    def averages(task: str, method: str) -> list[float]:
        return per_run(by_key.get((task, method), []), average)

    comparisons = [(ours, theirs, title) for ours, theirs, title in COMPARISONS if {ours, theirs} <= set(main_methods)]
    comparison_titles = "".join(f" {title} |" for _, _, title in comparisons)
    comparison_rule = " --- |" * len(comparisons)
    lines = [
        "# Learning benchmark: MOORL against SAC and symmetric sampling",
        "",
        "D4RL-normalised score (x100, against each dataset's `ref_min_score` / `ref_max_score`), mean ± standard error "
        f"over seeds {list(seeds)}; 10 deterministic evaluation episodes per point. The 30K grid: "
        "`python benchmarks/learning.py datasets && python benchmarks/learning.py run --jobs 2 && "
        "python benchmarks/learning.py report`; the other sections' grids: docs/moorl.md, How to replicate.",
        "",
        "Differences: the first method's mean minus the second's ± their combined standard error; win / loss where it "
        "is more than two combined standard errors from 0, tie otherwise.",
        "",
        "## Final score (last evaluation)",
        "",
        "| task | steps | " + " | ".join(LABELS[m] for m in main_methods) + " |" + comparison_titles,
        "| --- | --- | " + " | ".join("---" for _ in main_methods) + " |" + comparison_rule,
    ]

    def score_row(first_cells: str, task_name: str, scores: Any) -> str:
        row = [format_runs(scores(task_name, m), n_seeds) for m in main_methods]
        differences = [difference(scores(task_name, ours), scores(task_name, theirs)) for ours, theirs, _ in comparisons]
        return f"| {first_cells} | " + " | ".join(row + differences) + " |"

    for task_name, task in tasks.items():
        lines.append(score_row(f"{task_name} | {task.timesteps}", task_name, finals))
    lines += [
        "",
        "## Average score over all evaluations (area under the learning curve)",
        "",
        "| task | " + " | ".join(LABELS[m] for m in main_methods) + " |" + comparison_titles,
        "| --- | " + " | ".join("---" for _ in main_methods) + " |" + comparison_rule,
    ]
    for task_name in tasks:
        lines.append(score_row(task_name, task_name, averages))
    lines += [
        "",
        f"## Inner-step ablation ({ablation_task})",
        "",
        "| K | final score | average score |",
        "| --- | --- | --- |",
    ]
    for method in ablation_methods:
        final_score, average_score = (
            format_runs(finals(ablation_task, method), n_seeds),
            format_runs(averages(ablation_task, method), n_seeds),
        )
        lines.append(f"| {LABELS[method]} | {final_score} | {average_score} |")
    lines += [
        "",
        "## Every (task, method) with finished cells",
        "",
        'Investigation variants included (plotted in `investigation.png`). "first evaluation" is the score at the '
        'first evaluation point (how fast learning starts), "final Q" the mean Q of the (meta) critic on a fixed '
        "batch of dataset transitions at the end.",
        "",
        "| task | method | seeds | first evaluation | final score | average score | final Q |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for (task_name, method), group in sorted(by_key.items()):
        row = [task_name, LABELS.get(method, method), str(len(group)), *_run_columns(group, n_seeds)]
        lines.append("| " + " | ".join(row) + " |")
    for study in studies:
        lines += _study_lines(study, by_key)
    lines += extra_lines
    if aggregates is None:
        aggregates = default_aggregates(tasks, main_methods, seeds, studies)
    aggregate_results, rliable_missing = compute(aggregates, by_key)
    lines += report_lines(aggregate_results, rliable_missing, LABELS)
    done = sum(len(v) for v in by_key.values())
    plots = ["curves.png", "ablation_k.png", "q_values.png", "investigation.png", *(study.figure for study in studies)]
    plots += extra_figures
    plots += figures(aggregate_results)
    lines += ["", f"Cells done: {done}. Plots: {', '.join(f'`{name}`' for name in plots)}."]
    if cells:
        commits = sorted({cell["commit"][:10] for cell in cells})
        lines.append(f"Versions: {_tally(cells)}; commits {', '.join(commits)}.")
    os.makedirs(output, exist_ok=True)
    with open(os.path.join(output, "results.md"), "w") as file:
        file.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    _plot(by_key, tasks, main_methods, ablation_task, ablation_methods, n_seeds, output, studies)
    if rliable_missing is None:
        plot(aggregate_results, COLORS, output)  # after _plot: matplotlib is there and on its Agg backend


def default_aggregates(
    tasks: Mapping[str, Any], main_methods: Sequence[str], seeds: Sequence[int], studies: Sequence[Study] = ()
) -> list[Aggregate]:
    """
    The aggregates of issue #38: the 30K grid's tasks, with the main methods and the variants a study validated (its
    ``protocol``); those variants' held-out tasks (the study's tasks, on which the screening did not choose them);
    and each longer budget (a study ``based_on`` the 30K grid). A variant with seeds missing on some 30K task leaves
    the first aggregate (the report names the cells it misses) and is compared on its held-out tasks.
    """
    validations = [study for study in studies if study.protocol]
    variants = [
        method
        for study in validations
        for method in study.methods
        if method not in study.references and method not in main_methods
    ]
    methods = (*main_methods, *dict.fromkeys(variants))
    comparisons = [(ours, theirs) for ours, theirs, _ in COMPARISONS if {ours, theirs} <= set(main_methods)]
    validated = [
        (variant, reference)
        for study in validations
        for variant in study.methods
        if variant not in study.references
        for reference in study.references
    ]
    aggregates = [
        Aggregate(f"30K grid: {len(tasks)} tasks", tuple(tasks), methods, tuple(seeds), comparisons + validated, "30k")
    ]
    for study in validations:
        aggregates.append(
            Aggregate(
                f"{study.title}: its {len(study.tasks)} held-out tasks",
                tuple(study.tasks),
                methods,
                tuple(study.seeds),
                # the protocol's comparisons only: the probability of improvement is the report's slow part, and the
                # other pairs are the first aggregate's, on all its tasks
                [pair for pair in validated if pair[0] in study.methods],
                os.path.splitext(study.figure)[0],
                "The tasks on which the validated variants were not chosen (the screening's were its tuning tasks), "
                "with every method of the 30K grid.",
            )
        )
    for study in studies:
        if study.based_on:
            variant = next(method for method in study.methods if method not in study.references)
            aggregates.append(
                Aggregate(
                    study.title,
                    tuple(study.tasks),
                    tuple(study.methods),
                    tuple(study.seeds),
                    [(variant, reference) for reference in study.references],
                    os.path.splitext(study.figure)[0],
                )
            )
    return aggregates


def _run_columns(cells: Sequence[dict[str, Any]], n_seeds: int) -> list[str]:
    """The columns of the per-(task, method) tables: first evaluation, final score, average score, final Q."""
    final_q = per_run(cells, final, "q_value")
    scores = [format_runs(per_run(cells, measure), n_seeds) for measure in (first, final, average)]
    return [*scores, format_runs(final_q, n_seeds) if final_q else "n/a"]


def _study_cells(
    study: Study,
    by_key: dict[tuple[str, str], list[dict[str, Any]]],
    task: str,
    method: str,
    seeds: Sequence[int] | None = None,
) -> list[dict[str, Any]]:
    """The finished cells of ``(task, method)`` on ``seeds`` (default: the study's)."""
    seeds = study.seeds if seeds is None else seeds
    return [cell for cell in by_key.get((task, method), []) if cell["seed"] in seeds and cell["normalized_score"]]


def _common_seeds(study: Study, by_key: dict[tuple[str, str], list[dict[str, Any]]], task: str, *methods: str) -> list[int]:
    """The study's seeds on which every one of ``methods`` has a finished cell: a difference is paired on these."""
    have = [{cell["seed"] for cell in _study_cells(study, by_key, task, method)} for method in methods]
    return [seed for seed in study.seeds if all(seed in seeds for seeds in have)]


def _tally(cells: Sequence[dict[str, Any]]) -> str:
    """
    Each package's version over the cells, and the CPUs they ran on, with the number of cells where they differ:
    cells of several sessions may have run on other installs and machines (issue #18). "not recorded" for cells
    older than a record.
    """
    records = [{**cell["versions"], "cpu": _cpu(cell)} for cell in cells]
    keys = [*dict.fromkeys(key for cell in cells for key in cell["versions"]), "cpu"]
    parts = []
    for key in keys:
        counts = Counter(str(record.get(key, NOT_RECORDED)) for record in records)
        values = [value if len(counts) == 1 else f"{value} ({n} of {len(records)})" for value, n in sorted(counts.items())]
        parts.append(f"{key} {' / '.join(values)}")
    return ", ".join(parts)


def _cpu(cell: dict[str, Any]) -> str:
    """The CPU model a cell ran on; "not recorded" for cells older than the record (issue #18)."""
    return cell.get("machine", {}).get("cpu") or NOT_RECORDED


def _cpus(cells: Sequence[dict[str, Any]]) -> str:
    return ", ".join(sorted({_cpu(cell) for cell in cells})) or "none"


def _study_lines(study: Study, by_key: dict[tuple[str, str], list[dict[str, Any]]]) -> list[str]:
    n_seeds = len(study.seeds)

    def finals(task: str, method: str, seeds: Sequence[int] | None = None) -> list[float]:
        return per_run(_study_cells(study, by_key, task, method, seeds), final)

    def averages(task: str, method: str, seeds: Sequence[int] | None = None) -> list[float]:
        return per_run(_study_cells(study, by_key, task, method, seeds), average)

    titles = "".join(f" Δ final vs {LABELS[r]} | Δ average vs {LABELS[r]} |" for r in study.references)
    lines = [
        "",
        f"## {study.title}",
        "",
        f"Seeds {list(study.seeds)} for every method (cells of other seeds are left out); Δ: difference of the "
        "means ± their combined standard error, on the seeds both methods have (paired by seed).",
        "",
        "| task | method | seeds | first evaluation | final score | average score | final Q |" + titles,
        "| --- | --- | --- | --- | --- | --- | --- |" + " --- | --- |" * len(study.references),
    ]
    for task in study.tasks:
        for method in study.methods:
            group = _study_cells(study, by_key, task, method)
            row = [task, LABELS.get(method, method), f"{len(group)}/{n_seeds}", *_run_columns(group, n_seeds)]
            for reference in study.references:
                if method == reference:
                    row += ["—", "—"]
                else:
                    paired = _common_seeds(study, by_key, task, method, reference)
                    row += [
                        difference(finals(task, method, paired), finals(task, reference, paired)),
                        difference(averages(task, method, paired), averages(task, reference, paired)),
                    ]
            lines.append("| " + " | ".join(row) + " |")
    if study.based_on:
        method = next(m for m in study.methods if m not in study.references)
        reference = study.references[0]
        lines += [
            "",
            f"{LABELS[method]} - {LABELS[reference]}: the ordering at 30K steps (the 30K grid's cells, and this run's "
            "evaluation at 30K) and at the longer budget.",
            "",
            "| task | final of the 30K grid | this run at 30K | this run's final | this run's average |",
            "| --- | --- | --- | --- | --- |",
        ]
        for task in study.tasks:
            base = study.based_on[task]
            paired = _common_seeds(study, by_key, task, method, reference)
            base_paired = _common_seeds(study, by_key, base, method, reference)

            def at_30k(name: str, task: str = task, paired: Sequence[int] = paired) -> list[float]:
                return values_at(_study_cells(study, by_key, task, name, paired), 30_000)

            row = [
                difference(finals(base, method, base_paired), finals(base, reference, base_paired)),
                difference(at_30k(method), at_30k(reference)),
                difference(finals(task, method, paired), finals(task, reference, paired)),
                difference(averages(task, method, paired), averages(task, reference, paired)),
            ]
            lines.append(f"| {task} | " + " | ".join(row) + " |")
        lines += _steadiness_lines(study, by_key, method, reference)
    if study.protocol:
        lines += _protocol_lines(study, by_key)
    return lines


def _steadiness_lines(
    study: Study, by_key: dict[tuple[str, str], list[dict[str, Any]]], method: str, reference: str
) -> list[str]:
    """
    What the paper claims for the meta step, at a longer budget (issue #18): steadier learning and stable Q values.
    Per run: the score at 30K, the lowest and the mean score over its last ``LAST_EVALUATIONS`` evaluations, Q on
    dataset transitions at 30K and at the end, and (paired by seed) at how many evaluations ``method`` scores above
    ``reference``.
    """
    n_seeds = len(study.seeds)
    lines = [
        "",
        f"Steadiness: each run's score at 30K, and its lowest and mean score over its last {LAST_EVALUATIONS} "
        f"evaluations (mean ± SE over seeds); Q on dataset transitions at 30K and at the end; and, seed by seed, at "
        f"how many evaluations {LABELS[method]} scores above {LABELS[reference]}.",
        "",
        f"| task | method | score at 30K | lowest of the last {LAST_EVALUATIONS} | mean of the last {LAST_EVALUATIONS} "
        f"| Q at 30K | final Q | evaluations ahead (seed: count) | Δ lowest | Δ mean of the last {LAST_EVALUATIONS} |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]

    def of_last(cells: Sequence[dict[str, Any]], measure: Any) -> list[float]:
        return per_run(cells, measure, last=LAST_EVALUATIONS)

    for task in study.tasks:
        for name in (method, reference):
            group = _study_cells(study, by_key, task, name)
            ahead, delta_lowest, delta_mean = "—", "—", "—"
            if name == method:
                paired = _common_seeds(study, by_key, task, method, reference)
                ours, theirs = (_study_cells(study, by_key, task, side, paired) for side in (method, reference))
                delta_lowest = difference(of_last(ours, min), of_last(theirs, min))
                delta_mean = difference(of_last(ours, average), of_last(theirs, average))
                counts = []
                for seed in paired:
                    (our_run,), (their_run,) = (
                        _study_cells(study, by_key, task, side, [seed]) for side in (method, reference)
                    )
                    ours_at, theirs_at = series_at(our_run), series_at(their_run)
                    steps = [step for step in ours_at if step in theirs_at]
                    counts.append(f"{seed}: {sum(ours_at[step] > theirs_at[step] for step in steps)}/{len(steps)}")
                ahead = ", ".join(counts) or "missing"
            row = [
                task,
                LABELS.get(name, name),
                format_runs(values_at(group, 30_000), n_seeds),
                format_runs(of_last(group, min), n_seeds),
                format_runs(of_last(group, average), n_seeds),
                format_runs(values_at(group, 30_000, "q_value"), n_seeds),
                format_runs(per_run(group, final, "q_value"), n_seeds),
                ahead,
                delta_lowest,
                delta_mean,
            ]
            lines.append("| " + " | ".join(row) + " |")
    return lines


def _protocol_lines(study: Study, by_key: dict[tuple[str, str], list[dict[str, Any]]]) -> list[str]:
    """
    Issue #18's rule: a variant may become MOORL's default only if, on every task, it is not below symmetric sampling
    by more than one combined standard error, and if it is above the current default on average over the tasks.
    Checked on the final score and on the average score separately, since a verdict must say which it rests on.
    """
    baseline, default = study.references
    measures = {"final": final, "average": average}

    def scores(task: str, method: str, seeds: Sequence[int], measure: str) -> list[float]:
        return per_run(_study_cells(study, by_key, task, method, seeds), measures[measure])

    lines = []
    for method in (method for method in study.methods if method not in study.references):
        lines += [
            "",
            f"Protocol check for {LABELS.get(method, method)}: on every task not below {LABELS[baseline]} by more "
            f"than one standard error, and above {LABELS[default]} on average over the tasks. Δ as above, paired "
            "on the seeds listed (the screening's 2 on its tasks). The last column says where the cells ran: a seed "
            "is common randomness only on one kind of CPU, so a pairing across CPUs is noisier (docs/moorl.md).",
            "",
            f"| task | seeds | Δ final vs {LABELS[baseline]} | Δ average vs {LABELS[baseline]} "
            f"| Δ final vs {LABELS[default]} | Δ average vs {LABELS[default]} | CPU: variant / references |",
            "| --- | --- | --- | --- | --- | --- | --- |",
        ]
        below: dict[str, list[str]] = {measure: [] for measure in measures}
        gains: dict[str, list[float]] = {measure: [] for measure in measures}
        incomplete: list[str] = []  # the tasks with cells missing
        for task, seeds in study.protocol.items():
            row = [task, ", ".join(map(str, seeds))]
            for reference in (baseline, default):
                paired = [seed for seed in _common_seeds(study, by_key, task, method, reference) if seed in seeds]
                for measure in measures:
                    ours, theirs = scores(task, method, paired, measure), scores(task, reference, paired, measure)
                    row.append(difference(ours, theirs))
                    if len(paired) < len(seeds):
                        if task not in incomplete:
                            incomplete.append(task)
                        continue
                    delta, se = delta_se(ours, theirs)
                    if reference == baseline and delta < -se:
                        below[measure].append(task)
                    if reference == default:
                        gains[measure].append(delta)
            references = [cell for name in (baseline, default) for cell in _study_cells(study, by_key, task, name, seeds)]
            row.append(f"{_cpus(_study_cells(study, by_key, task, method, seeds))} / {_cpus(references)}")
            lines.append("| " + " | ".join(row) + " |")
        lines.append("")
        for measure in measures:
            where = f"on {', '.join(below[measure])}" if below[measure] else "on no task"
            if incomplete and below[measure]:  # "on every task" already fails: no missing cell can change that
                lines.append(
                    f"- On the {measure} score: below {LABELS[baseline]} by more than one SE {where}: does not meet "
                    f"the rule, whatever the missing cells ({', '.join(incomplete)}) show."
                )
            elif incomplete:
                lines.append(f"- On the {measure} score: not yet, cells are missing on {', '.join(incomplete)}.")
            else:
                mean_gain = float(np.mean(gains[measure]))
                meets = not below[measure] and mean_gain > 0
                lines.append(
                    f"- On the {measure} score: below {LABELS[baseline]} by more than one SE {where}; "
                    f"{mean_gain:+.1f} against {LABELS[default]} on average over the {len(gains[measure])} tasks: "
                    f"{'meets' if meets else 'does not meet'} the rule."
                )
    return lines


def _panel(
    ax: Any,
    by_key: dict[tuple[str, str], list[dict[str, Any]]],
    task: str,
    methods: Sequence[str],
    key: str,
    ylabel: str,
    n_seeds: int,
    dashed: Sequence[str] = (),
    legend: bool = True,
) -> None:
    """Mean ± standard error curves of ``key`` of each method on ``task`` (``dashed``: methods drawn dashed)."""
    if not any(by_key.get((task, method)) for method in methods):
        ax.text(0.5, 0.5, "no cells done yet", ha="center", va="center", transform=ax.transAxes, color="gray")
    for method in methods:
        cells = [c for c in by_key.get((task, method), []) if c[key]]
        style = "--" if method in dashed else "-"
        if not cells:
            ax.plot([], [], style, color=COLORS[method], label=f"{LABELS[method]} (missing)")
            continue
        steps, mean, se, n = curves(cells, key)
        ax.plot(steps, mean, style, color=COLORS[method], label=f"{LABELS[method]} ({n}/{n_seeds} seeds)")
        ax.fill_between(steps, mean - se, mean + se, color=COLORS[method], alpha=0.2)
    ax.set_title(task)
    ax.set_xlabel("environment steps")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    if legend:
        ax.legend(fontsize=7 if len(methods) <= 5 else 6)


def _plot(
    by_key: dict[tuple[str, str], list[dict[str, Any]]],
    tasks: dict[str, Any],
    main_methods: Sequence[str],
    ablation_task: str,
    ablation_methods: Sequence[str],
    n_seeds: int,
    output: str,
    studies: Sequence[Study] = (),
) -> None:
    try:
        import matplotlib
    except ImportError as error:  # results.md is written; only the figures need it
        raise ImportError(
            f"The report's figures need matplotlib ({os.path.join(output, 'results.md')} is written): "
            "pip install -e '.[plots]'"
        ) from error

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def panel(ax: Any, task: str, methods: Sequence[str], key: str, ylabel: str) -> None:
        _panel(ax, by_key, task, methods, key, ylabel, n_seeds)

    def task_grid(methods: Sequence[str], key: str, ylabel: str, title: str, filename: str) -> None:
        """One panel per task, four to a row."""
        columns = 4
        rows = (len(tasks) + columns - 1) // columns
        fig, axes = plt.subplots(rows, columns, figsize=(4.2 * columns, 3.4 * rows), squeeze=False)
        for ax, task in zip(axes.flat, tasks, strict=False):
            panel(ax, task, methods, key, ylabel)
        for ax in list(axes.flat)[len(tasks) :]:
            ax.axis("off")
        fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(os.path.join(output, filename), dpi=110)
        plt.close(fig)

    task_grid(
        main_methods,
        "normalized_score",
        "normalised score",
        "Normalised score, mean ± standard error over seeds",
        "curves.png",
    )

    fig, ax = plt.subplots(figsize=(5, 3.6))
    panel(ax, ablation_task, ablation_methods, "normalized_score", "normalised score")
    fig.tight_layout()
    fig.savefig(os.path.join(output, "ablation_k.png"), dpi=110)
    plt.close(fig)

    task_grid(
        [m for m in main_methods if m != "sac"] + ["sac"],
        "q_value",
        "mean Q on dataset batch",
        "Mean Q of the (meta) critic on a fixed batch of dataset transitions",
        "q_values.png",
    )

    # Investigation variants (issue #6: why MOORL lags where it does), beside the main methods of their task
    def is_variant(task: str, method: str) -> bool:
        in_ablation = task == ablation_task and method in ablation_methods
        in_study = any(task in study.tasks and method in study.methods for study in studies)
        return method not in main_methods and not in_ablation and not in_study and bool(by_key.get((task, method)))

    variants = {task: [m for m in LABELS if is_variant(task, m)] for task in tasks}
    investigated = [task for task in tasks if variants[task]]
    if investigated:
        fig, axes = plt.subplots(len(investigated), 2, figsize=(10, 3.6 * len(investigated)), squeeze=False)
        for (score_ax, q_ax), task in zip(axes, investigated, strict=True):
            methods = [m for m in main_methods if m != "sac"] + variants[task]
            panel(score_ax, task, methods, "normalized_score", "normalised score")
            panel(q_ax, task, methods, "q_value", "mean Q on dataset batch")
        fig.suptitle("Investigation variants, mean ± standard error over seeds")
        fig.tight_layout()
        fig.savefig(os.path.join(output, "investigation.png"), dpi=110)
        plt.close(fig)

    for study in studies:
        _plot_study(plt, study, by_key, output)


def _plot_study(plt: Any, study: Study, by_key: dict[tuple[str, str], list[dict[str, Any]]], output: str) -> None:
    """One row per task: score and Q curves of the study's seeds, references solid, variants dashed."""
    fig, axes = plt.subplots(len(study.tasks), 2, figsize=(11, 3.8 * len(study.tasks)), squeeze=False)
    variants = [method for method in study.methods if method not in study.references]
    for (score_ax, q_ax), task in zip(axes, study.tasks, strict=True):
        study_by_key = {(task, method): _study_cells(study, by_key, task, method) for method in study.methods}
        n_seeds = len(study.seeds)
        _panel(score_ax, study_by_key, task, study.methods, "normalized_score", "normalised score", n_seeds, variants)
        _panel(q_ax, study_by_key, task, study.methods, "q_value", "mean Q on dataset batch", n_seeds, variants, False)
    fig.suptitle(f"{study.title}: mean ± standard error over seeds {list(study.seeds)}")
    fig.tight_layout()
    fig.savefig(os.path.join(output, study.figure), dpi=110)
    plt.close(fig)

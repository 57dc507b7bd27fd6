"""
The learning benchmark's grid (``benchmarks/learning.py``): its tasks, its methods (settings of the one MOORL class),
its seeds, and the groups of (task, method, seed) cells each study runs, with their names.

    main          issue #6: the main methods on every 30K task, 3 seeds, and the inner-step ablation
    screening     issue #18: meta-step variants on the 2 tuning tasks, 2 seeds (the references are the main grid's)
    validation    issue #18: the screening's choice on the other 5 tasks, 3 seeds
    long          issue #18: MOORL and symmetric sampling over 100K steps, 3 seeds, a pair at a time
    paper-budget  issue #35: the same pair over the paper's 300K steps, on 2 tasks, 3 seeds

Definitions only: running a cell is ``learning_cell.py``'s job, reporting them ``learning_report.py``'s.
"""

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class Task:
    """
    A task of the grid: an environment, the dataset MOORL learns from offline, and the cell's budget.

    :param env_id: the Gymnasium environment trained and evaluated on
    :param dataset_id: the Minari dataset (its reference scores normalise the cell's scores)
    :param timesteps: environment steps of a cell
    :param eval_freq: environment steps between evaluations
    :param policy: MOORL's policy
    :param n_eval_episodes: deterministic episodes per evaluation
    :param kwargs: MOORL arguments of the task, before the method's
    """

    env_id: str
    dataset_id: str
    timesteps: int
    eval_freq: int = 5_000
    policy: str = "MlpPolicy"
    n_eval_episodes: int = 10
    kwargs: dict[str, Any] = field(default_factory=dict)


# Budgets: 30K steps for locomotion and PointMaze (21-23 min per cell with two cells on a 2-core machine), 15K for
# MountainCar (about 10 min): the first 69 cells were about 24 core-hours, what a few sessions of this project's machines allow
TASKS: dict[str, Task] = {
    "hopper-random": Task("Hopper-v5", "local/hopper/random-v0", 30_000),
    "hopper-medium": Task("Hopper-v5", "local/hopper/medium-v0", 30_000),
    "hopper-expert": Task("Hopper-v5", "local/hopper/expert-v0", 30_000),
    "halfcheetah-medium": Task("HalfCheetah-v5", "local/halfcheetah/medium-v0", 30_000),
    "walker2d-medium": Task("Walker2d-v5", "local/walker2d/medium-v0", 30_000),
    "mountaincar-expert": Task("MountainCarContinuous-v0", "local/mountaincar/expert-v0", 15_000, eval_freq=2_500),
    # The AntMaze analogue: sparse reward, no clipped double Q, no entropy backup, reward shift as IQL / RLPD
    "pointmaze-umaze": Task(
        "PointMaze_UMaze-v3",
        "local/pointmaze/umaze-v0",
        30_000,
        policy="MultiInputPolicy",
        kwargs=dict(clipped_double_q=False, entropy_backup=False, reward_shift=-1.0),
    ),
}
# The 30K grid's tasks; the longer budgets below reuse their datasets (issue #18)
MAIN_TASKS = tuple(TASKS)
# Longer budgets (issue #18): 100 min to 2 h 25 min per 100K cell with two side by side (measured; 300K: 5 to 7 h), so
# these cells checkpoint every 10K steps and resume (``run_cell``); each names the 30K task it lengthens
LONG_TASKS = {"halfcheetah-medium-100k": "halfcheetah-medium", "walker2d-medium-100k": "walker2d-medium"}
# The paper's own budget (issue #35): 300K steps, the meta step annealed over the whole run, on the two tasks where
# the paper claims its largest margins over RLPD (halfcheetah-medium 99.2 vs 85.4, halfcheetah-random 99.0 vs 85.1).
# 5 to 7 h per cell with two side by side: checkpointed every 10K steps and resumed, across sessions. Each names the
# 30K task it lengthens (halfcheetah-random has no 30K cells: None)
PAPER_BUDGET_TASKS: dict[str, str | None] = {
    "halfcheetah-medium-300k": "halfcheetah-medium",
    "halfcheetah-random-300k": None,
}
TASKS.update(
    {
        "halfcheetah-medium-100k": Task("HalfCheetah-v5", "local/halfcheetah/medium-v0", 100_000),
        "walker2d-medium-100k": Task("Walker2d-v5", "local/walker2d/medium-v0", 100_000),
        "halfcheetah-medium-300k": Task("HalfCheetah-v5", "local/halfcheetah/medium-v0", 300_000, eval_freq=10_000),
        # 1M transitions of the uniform random policy, D4RL's size (dataset_pins.json)
        "halfcheetah-random-300k": Task("HalfCheetah-v5", "local/halfcheetah/random-v0", 300_000, eval_freq=10_000),
    }
)

METHODS: dict[str, dict[str, Any]] = {
    "sac": dict(meta_update=False, offline=False),
    "symmetric": dict(meta_update=False, sampling_mode="symmetric"),
    "moorl": dict(),
    # The paper anneals the meta step over its 300K-step run: in a 30K cell the step stays in [0.9, 1] (issue #14)
    "moorl-paper-horizon": dict(meta_horizon=300_000),
    "moorl-k2": dict(inner_steps=2),
    "moorl-k6": dict(inner_steps=6),
    # Investigation of where MOORL loses to symmetric sampling (not in the default grid)
    "alternate": dict(meta_update=False),  # one buffer per iteration, no meta-update: isolates the buffer choice
    "moorl-symmetric": dict(sampling_mode="symmetric"),  # meta-update on mixed batches: isolates the meta-update
    # the paper's literal form: Adam on the pseudo-gradient, lr 3e-4 -> 0
    "moorl-adam": dict(meta_optimizer_class="torch.optim.Adam", meta_learning_rate="lin_3e-4"),
    "moorl-meta-target": dict(target_update_source="meta"),
    # constant Reptile step at the mean of the default 1 -> 0 anneal: the same total meta step, none of it withheld
    # until the end (isolates the anneal from the meta-update itself)
    "moorl-const-meta": dict(meta_learning_rate=0.5),
    # Issue #14: before the fix, "symmetric" drew each iteration's offline half, then its online half, so with K = 4
    # the inner steps saw 2 pure offline batches, then 2 pure online ones. Those cells were renamed to these methods,
    # whose code path is bit-identical to the old one (checked on the same seed).
    "offline-then-online": dict(meta_update=False, sampling_mode="offline_then_online"),
    "moorl-offline-then-online": dict(sampling_mode="offline_then_online"),
    # Issue #18 screening (hopper-medium and halfcheetah-medium, 2 seeds): a meta step that earns its keep?
    # 2. Lookahead-style compensation: half the meta step, twice the inner learning rate, the temperature's unchanged
    "moorl-lookahead": dict(meta_learning_rate=0.5, learning_rate=6e-4, ent_coef_learning_rate=3e-4),
    # 3. Meta-update of the critic only (the actor takes the adapted weights), and of the actor only as the control
    "moorl-critic-meta": dict(meta_update_networks="critic"),
    "moorl-actor-meta": dict(meta_update_networks="actor"),
    # 4. The paper's literal Adam form at K x 3e-4, constant and on the paper horizon
    "moorl-adam-1.2e-3": dict(meta_optimizer_class="torch.optim.Adam", meta_learning_rate=1.2e-3),
    "moorl-adam-1.2e-3-paper-horizon": dict(
        meta_optimizer_class="torch.optim.Adam", meta_learning_rate="lin_1.2e-3", meta_horizon=300_000
    ),
    # 5. A cross-buffer inner loop: the meta-update on per-batch mixed batches, on the paper horizon
    "moorl-symmetric-paper-horizon": dict(sampling_mode="symmetric", meta_horizon=300_000),
    # 6. Control: no meta-update, one buffer per iteration, half the learning rate (is the meta step a lr cut?)
    "alternate-lr-1.5e-4": dict(meta_update=False, learning_rate=1.5e-4),
    # 7. (added) Reptile's inner Adam, beta1 = 0: with SB3's 0.9, about 3/4 of an inner loop's K = 4 steps is momentum
    # carried over from earlier iterations (often the other buffer's), not this iteration's batches
    "moorl-inner-beta1-0": dict(policy_kwargs=dict(optimizer_kwargs=dict(betas=[0.0, 0.999]))),
    # 8. (added) Control for the end of the default anneal: on hopper-medium and hopper-random MOORL's final-score win
    # over symmetric sampling was made in the run's last third, where its meta step falls to 0 (issue #14). Symmetric
    # sampling with the actor's and critic's learning rate annealed to 0 over the run (the temperature's constant):
    # if it gains the same, the win is a step-size anneal, which SAC gets without a meta-update
    "symmetric-lr-anneal": dict(
        meta_update=False, sampling_mode="symmetric", learning_rate="lin_3e-4", ent_coef_learning_rate=3e-4
    ),
}
MAIN_METHODS = ("sac", "symmetric", "moorl", "moorl-paper-horizon")
ABLATION_TASK = "hopper-medium"
ABLATION_METHODS = ("moorl-k2", "moorl", "moorl-k6")
SEEDS = (0, 1, 2)
# Issue #18 protocol: screen on the two tuning tasks with 2 seeds, against the references of the main grid (the
# same seeds), then validate the chosen variant on the other tasks with 3 seeds
SCREENING_TASKS = ("hopper-medium", "halfcheetah-medium")
SCREENING_REFERENCES = ("symmetric", "moorl")
SCREENING_METHODS = (
    "moorl-paper-horizon",
    "moorl-lookahead",
    "moorl-critic-meta",
    "moorl-actor-meta",
    "moorl-adam-1.2e-3",
    "moorl-adam-1.2e-3-paper-horizon",
    "moorl-symmetric-paper-horizon",
    "alternate-lr-1.5e-4",
    "moorl-inner-beta1-0",
    "symmetric-lr-anneal",
)
SCREENING_SEEDS = (0, 1)
# The protocol's validation: the variants the screening chose, on the grid's other tasks (not used to choose them),
# 3 seeds, against the same references. moorl-symmetric-paper-horizon is the one screening variant that tied
# symmetric sampling on both tuning tasks (docs/moorl.md)
VALIDATION_TASKS = tuple(task for task in MAIN_TASKS if task not in SCREENING_TASKS)
VALIDATION_METHODS = ("moorl-symmetric-paper-horizon",)
# Method names as in the 30K grid, so the report pairs them
LONG_METHODS = ("moorl", "symmetric")


def cell_name(task: str, method: str, seed: int) -> str:
    """The name of a cell: its results file's, its checkpoint folder's and its log's (``task__method__s0``)."""
    return f"{task}__{method}__s{seed}"


def default_grid() -> list[tuple[str, str, int]]:
    """Issue #6's cells: the main methods on every 30K task, then the inner-step ablation's other two K."""
    grid = [(task, method, seed) for task in MAIN_TASKS for method in MAIN_METHODS for seed in SEEDS]
    grid += [(ABLATION_TASK, method, seed) for method in ABLATION_METHODS if method != "moorl" for seed in SEEDS]
    return grid


def screening_grid() -> list[tuple[str, str, int]]:
    """Issue #18's screening cells (the references' cells are the main grid's)."""
    return [
        (task, method, seed)
        for seed in SCREENING_SEEDS
        for task in SCREENING_TASKS
        for method in SCREENING_METHODS
        if method not in MAIN_METHODS  # e.g. the paper horizon: already in the main grid, with 3 seeds
    ]


def validation_grid() -> list[tuple[str, str, int]]:
    """Issue #18's validation cells (the references' cells are the main grid's)."""
    return [(task, method, seed) for seed in SEEDS for task in VALIDATION_TASKS for method in VALIDATION_METHODS]


def long_grid() -> list[tuple[str, str, int]]:
    """
    Issue #18's longer budgets: 100K steps with 3 seeds. Ordered by (task, seed), then method, so that
    ``run --jobs 2`` runs a pair side by side: one machine and one install for both sides of a paired difference,
    since the same seed gives other episodes on another CPU (docs/datasets.md).
    """
    return [(task, method, seed) for task in LONG_TASKS for seed in SEEDS for method in LONG_METHODS]


def paper_budget_grid() -> list[tuple[str, str, int]]:
    """
    Issue #35: the paper's 300K steps, MOORL against symmetric sampling, 3 seeds: the halfcheetah-medium pairs
    first, seed by seed, then halfcheetah-random; each pair side by side under ``run --jobs 2``, as ``long_grid``.
    """
    return [(task, method, seed) for task in PAPER_BUDGET_TASKS for seed in SEEDS for method in LONG_METHODS]


GRIDS = {
    "main": default_grid,
    "screening": screening_grid,
    "validation": validation_grid,
    "long": long_grid,
    "paper-budget": paper_budget_grid,
}

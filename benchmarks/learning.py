"""
Learning benchmark: does MOORL learn faster from offline + online data than SAC alone and than naive mixing?

A grid of (task, method, seed) cells. Each cell is one process and one ``learn()`` call (SB3's schedules, the
annealed meta step size among them, follow the progress of the current call), evaluated every ``eval_freq``
steps with 10 deterministic episodes, scored D4RL-normalised against the dataset's reference scores. Each cell
writes its own JSON file as soon as it ends; finished cells are skipped, so the grid can be spread over several
sessions and machines.

    python benchmarks/learning.py datasets            # build the tasks' datasets (teachers in ../shared/agents), pinned:
                                                      # the cells' reference scores and medium noise, dataset_pins.json
    python benchmarks/learning.py datasets --overwrite --only local/hopper/medium-v0   # rebuild one of them
    python benchmarks/learning.py run --jobs 2        # run the missing cells, two processes
    python benchmarks/learning.py run --tasks hopper-medium --methods moorl --seeds 0
    python benchmarks/learning.py report              # table (markdown) and curves (PNG) from the finished cells
    python benchmarks/learning.py list                # which cells are done / missing
    python benchmarks/learning.py list --commands | parallel -j 2   # one command per missing cell, any scheduler
    python benchmarks/learning.py run --grid screening   # issue #18: meta-step variants, 2 tuning tasks x 2 seeds
    python benchmarks/learning.py run --grid validation  # issue #18: the chosen variants on the other 5 tasks, 3 seeds
    python benchmarks/learning.py run --grid long        # issue #18: 100K cells, resumable
    python benchmarks/learning.py run --grid paper-budget   # issue #35: 300K cells, 2 tasks x 3 seeds, resumable

Methods (one class, four settings, same gradient budget: 4 SAC gradient steps per environment step):
``sac`` (online only, ``meta_update=False``), ``symmetric`` (every batch half offline, half online, no
meta-update), ``moorl`` (paper defaults, K = 4, the meta step annealed over the cell's own 30K steps),
``moorl-paper-horizon`` (the same, annealed over the paper's 300K-step run: ``meta_horizon=300_000``), and
``moorl-k2`` / ``moorl-k6`` for the inner-step ablation.
"""

import argparse
import json
import math
import os
import platform
import shlex
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

from machine import cpu_model

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_RESULTS = os.path.join(HERE, "results", "learning")
RESULTS, CELLS = DEFAULT_RESULTS, os.path.join(DEFAULT_RESULTS, "cells")
DEFAULT_STORE = os.path.join(HERE, ".minari")  # git-ignored: datasets are rebuilt, not committed
# The teachers' rollouts, and so the reference scores and the calibrated medium noise, come out differently on
# another CPU (most likely torch's kernels, amplified by MuJoCo's chaos; docs/datasets.md). The
# grid's cells were scored with these reference scores: `datasets` builds with them, and a cell refuses a dataset
# whose reference scores differ (its scores would not be comparable with the other cells')
DATASET_PINS_FILE = os.path.join(HERE, "dataset_pins.json")
with open(DATASET_PINS_FILE) as pins_file:
    DATASET_PINS: dict[str, dict[str, float]] = json.load(pins_file)


@dataclass(frozen=True)
class Task:
    env_id: str
    dataset_id: str
    timesteps: int
    eval_freq: int = 5_000
    policy: str = "MlpPolicy"
    n_eval_episodes: int = 10
    kwargs: dict[str, Any] = field(default_factory=dict)


# Budgets: 30K steps for locomotion and PointMaze (21-23 min per cell with two cells on a 2-core machine), 15K for
# MountainCar (about 10 min): 69 cells are about 24 core-hours, what a few sessions of this project's machines allow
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
# Longer budgets (issue #18): 2 h to 2 h 20 min per 100K cell with two side by side (measured; 300K: about 7 h), so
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


def set_results_folder(folder: str) -> None:
    global RESULTS, CELLS
    RESULTS, CELLS = folder, os.path.join(folder, "cells")


def cell_name(task: str, method: str, seed: int) -> str:
    return f"{task}__{method}__s{seed}"


def cell_path(task: str, method: str, seed: int) -> str:
    return os.path.join(CELLS, cell_name(task, method, seed) + ".json")


def default_grid() -> list[tuple[str, str, int]]:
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


def _git_commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=HERE, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def checkpoint_folder(task: str, method: str, seed: int) -> str:
    return os.path.join(RESULTS, "checkpoints", cell_name(task, method, seed))


def run_cell(
    task_name: str,
    method: str,
    seed: int,
    progress_bar: bool = False,
    timesteps: int = 0,
    eval_freq: int = 0,
    checkpoint_freq: int = 10_000,
    callback: Any = None,
) -> dict[str, Any]:
    """
    Train one cell in this process and write its results file.

    Every ``checkpoint_freq`` steps the cell saves the model, its replay buffer, the evaluation history and the
    Q probe (issue #18); started again after an interruption, it resumes from its latest checkpoint, with the
    same ``num_timesteps`` and meta-step schedule, and no evaluation lost or repeated.

    :param timesteps: override of the task's budget (smoke runs)
    :param eval_freq: override of the task's evaluation frequency
    :param checkpoint_freq: environment steps between checkpoints, a multiple of the evaluation frequency; 0: none
    :param callback: an extra SB3 callback (tests interrupt a cell with one)
    """
    import gymnasium as gym
    import gymnasium_robotics
    import minari
    import mujoco
    import numpy as np
    import stable_baselines3
    import torch as th
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList
    from stable_baselines3.common.monitor import Monitor

    import sb3_moorl
    from sb3_moorl import MOORL
    from sb3_moorl.callbacks import NormalizedScoreEvalCallback, get_reference_scores
    from sb3_moorl.checkpoints import read_checkpoint, write_checkpoint
    from sb3_moorl.datasets import summarize_dataset
    from sb3_moorl.offline import OfflineBuffer

    gym.register_envs(gymnasium_robotics)
    th.set_num_threads(1)
    task, options = TASKS[task_name], dict(METHODS[method])
    if timesteps or eval_freq:
        task = Task(**{**task.__dict__, "timesteps": timesteps or task.timesteps, "eval_freq": eval_freq or task.eval_freq})
    if checkpoint_freq and checkpoint_freq % task.eval_freq:
        raise ValueError(f"checkpoint_freq ({checkpoint_freq}) must be a multiple of eval_freq ({task.eval_freq})")
    use_offline = options.pop("offline", True)
    # Strings as in the YAML files (`meta_learning_rate: lin_1.2e-3`, `meta_optimizer_class: torch.optim.Adam`),
    # so that a cell's file records its options as written
    from sb3_moorl.zoo.hyperparams import constructor_hyperparams

    model_options = constructor_hyperparams(dict(options))
    ref_min, ref_max = get_reference_scores(task.dataset_id)
    check_reference_scores(task.dataset_id, ref_min, ref_max)
    commit = _git_commit()  # the code this process runs: read at the start, not when the cell ends
    folder = checkpoint_folder(task_name, method, seed)
    checkpoint = read_checkpoint(folder)
    if checkpoint is None:
        model = MOORL(
            task.policy,
            task.env_id,
            offline_dataset=task.dataset_id if use_offline else None,
            seed=seed,
            verbose=0,
            **task.kwargs,
            **model_options,
        )
    else:
        # The saved model holds num_timesteps and the meta step's horizon; the replay buffer is saved beside it
        model = MOORL.load(
            os.path.join(checkpoint["path"], "model.zip"),
            env=gym.make(task.env_id),
            offline_dataset=task.dataset_id if use_offline else None,
        )
        model.load_replay_buffer(os.path.join(checkpoint["path"], "replay_buffer.pkl"))
        assert model.num_timesteps == checkpoint["num_timesteps"]
        print(f"{cell_name(task_name, method, seed)}: resumed at {model.num_timesteps} steps", flush=True)
    eval_env = Monitor(gym.make(task.env_id))
    eval_env.reset(seed=10_000 + seed + (0 if checkpoint is None else checkpoint["num_timesteps"]))
    evaluation = NormalizedScoreEvalCallback(
        eval_env,
        ref_min_score=ref_min,
        ref_max_score=ref_max,
        n_eval_episodes=task.n_eval_episodes,
        eval_freq=task.eval_freq,
        verbose=0,
    )

    # Mean Q of the meta critic on a fixed batch of dataset transitions, at every evaluation (the paper's Figure on
    # Q-value stability); the same batch for every method of a task and seed
    dataset = minari.load_dataset(task.dataset_id)
    probe_buffer = OfflineBuffer.from_minari(dataset, model.observation_space, model.action_space, device=model.device)  # type: ignore[arg-type]
    generator_state = th.random.get_rng_state()
    th.manual_seed(1234 + seed)
    probe = probe_buffer.sample(1024)
    th.random.set_rng_state(generator_state)
    # What the cell learned from: datasets rebuilt on another machine hold other episodes (DATASET_PINS)
    summary = summarize_dataset(dataset)  # the collector's own figures (docs/datasets.md), cut episodes left out
    dataset_summary = {"episodes": summary.n_episodes, "steps": summary.n_steps, "mean_episode_return": summary.mean_return}
    q_values: list[float] = []
    elapsed, resumed_at = 0.0, []
    if checkpoint is not None:
        evaluation.history = checkpoint["history"]
        q_values, elapsed, resumed_at = checkpoint["q_value"], checkpoint["wall_time_s"], checkpoint["resumed_at"]
        resumed_at.append(model.num_timesteps)

    class QProbe(BaseCallback):
        def _on_step(self) -> bool:
            # n_calls counts from 0 again after a resume: checkpoints fall on evaluation steps, so it stays aligned
            if self.n_calls % task.eval_freq == 0:
                with th.no_grad():
                    q = th.cat(model.critic(probe.observations, probe.actions), dim=1)
                q_values.append(float(q.mean()))
            return True

    segment_start = time.perf_counter()

    class Checkpoint(BaseCallback):
        """Saves the cell at the start of a rollout: the previous step's transition is stored and trained on."""

        def _on_step(self) -> bool:
            return True

        def _on_rollout_start(self) -> None:
            steps = self.model.num_timesteps
            if not checkpoint_freq or steps == 0 or steps % checkpoint_freq or steps == task.timesteps:
                return
            if resumed_at and steps == resumed_at[-1]:
                return  # the checkpoint this segment started from

            def save(path: str) -> None:
                model.save(os.path.join(path, "model.zip"))
                model.save_replay_buffer(os.path.join(path, "replay_buffer.pkl"))

            state = {
                "history": evaluation.history,
                "q_value": q_values,
                "wall_time_s": elapsed + time.perf_counter() - segment_start,
                "resumed_at": resumed_at,
            }
            write_checkpoint(folder, steps, save, state)

    callbacks = [evaluation, QProbe(), Checkpoint(), *([callback] if callback is not None else [])]
    model.learn(
        task.timesteps - model.num_timesteps,
        callback=CallbackList(callbacks),
        progress_bar=progress_bar,
        reset_num_timesteps=checkpoint is None,
    )
    elapsed += time.perf_counter() - segment_start
    history = evaluation.history
    result = {
        "task": task_name,
        "method": method,
        "seed": seed,
        "env_id": task.env_id,
        "dataset_id": task.dataset_id,
        "uses_offline_data": use_offline,
        "options": {**task.kwargs, **options},
        "timesteps": [int(t) for t in history["timesteps"]],
        "mean_reward": [float(r) for r in history["mean_reward"]],
        "normalized_score": [float(s) for s in history["normalized_score"]],
        "success_rate": [None if s is None else float(s) for s in history.get("success_rate", [])],
        "q_value": q_values,
        "ref_min_score": ref_min,
        "ref_max_score": ref_max,
        "dataset": dataset_summary,
        "wall_time_s": round(elapsed, 1),
        "resumed_at": resumed_at,
        "commit": commit,
        "versions": {
            "sb3_moorl": sb3_moorl.__version__,
            "stable_baselines3": stable_baselines3.__version__,
            "torch": th.__version__,
            "minari": minari.__version__,
            "numpy": np.__version__,
            "gymnasium": gym.__version__,
            "gymnasium_robotics": gymnasium_robotics.__version__,
            "mujoco": mujoco.__version__,
            "python": platform.python_version(),
        },
        # the same seed gives other episodes on another CPU (docs/datasets.md): the machine is part of the result
        "machine": {"cpu": cpu_model(), "torch_cpu_capability": th.backends.cpu.get_cpu_capability()},
    }
    os.makedirs(CELLS, exist_ok=True)
    path = cell_path(task_name, method, seed)
    with open(path + ".tmp", "w") as file:
        json.dump(result, file, indent=1)
    os.replace(path + ".tmp", path)  # a cell file exists only when the cell is complete
    shutil.rmtree(folder, ignore_errors=True)
    return result


def check_reference_scores(dataset_id: str, ref_min: float | None, ref_max: float | None) -> None:
    """Raise if a pinned dataset was built with other reference scores than the grid's cells were scored with."""
    pins = DATASET_PINS.get(dataset_id)
    if pins is None:
        return

    def close(found: float | None, pinned: float) -> bool:
        # float noise allowed: MountainCar's teacher scores 95.10187389... on one CPU, 95.10187362... on another
        return found is not None and math.isclose(found, pinned, rel_tol=1e-6)

    if not (close(ref_min, pins["ref_min_score"]) and close(ref_max, pins["ref_max_score"])):
        raise ValueError(
            f"{dataset_id} has reference scores {ref_min} / {ref_max}, but the grid's cells were scored with "
            f"{pins['ref_min_score']} / {pins['ref_max_score']} ({os.path.basename(DATASET_PINS_FILE)}): its "
            "normalised scores would not be comparable. It was built without the pins (e.g. by build_datasets.sh alone): "
            f"rebuild it with `python benchmarks/learning.py datasets --overwrite --only {dataset_id}`"
        )


def command_run(args: argparse.Namespace) -> None:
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
    os.makedirs(os.path.join(RESULTS, "logs"), exist_ok=True)

    def launch(cell: tuple[str, str, int]) -> None:
        task, method, seed = cell
        log_path = os.path.join(RESULTS, "logs", cell_name(*cell) + ".log")
        command = [sys.executable, __file__, "--results", RESULTS, "cell", "--task", task, "--method", method]
        command += ["--seed", str(seed)] + (["--timesteps", str(args.timesteps)] if args.timesteps else [])
        start = time.perf_counter()
        with open(log_path, "w") as log:
            code = subprocess.call(command, stdout=log, stderr=subprocess.STDOUT, env={**os.environ, "OMP_NUM_THREADS": "1"})
        status = "done" if code == 0 else f"FAILED (exit {code}, see {log_path})"
        print(f"{cell_name(*cell)}: {status} in {time.perf_counter() - start:.0f} s", flush=True)

    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        list(pool.map(launch, todo))


def load_cells() -> list[dict[str, Any]]:
    if not os.path.isdir(CELLS):
        return []
    cells = []
    for name in sorted(os.listdir(CELLS)):
        if name.endswith(".json"):
            with open(os.path.join(CELLS, name)) as file:
                cells.append(json.load(file))
    return cells


def cell_command(task: str, method: str, seed: int, store: str) -> str:
    """The shell command that runs one cell, from the repository root (for any scheduler, issue #17)."""
    root = os.path.dirname(HERE)

    def relative(path: str) -> str:
        path = os.path.abspath(path)
        return os.path.relpath(path, root) if path.startswith(root + os.sep) else path

    arguments = ["--store", relative(store), "--results", relative(RESULTS), "cell", "--task", task, "--method", method]
    arguments += ["--seed", str(seed)]
    return "OMP_NUM_THREADS=1 python benchmarks/learning.py " + " ".join(shlex.quote(argument) for argument in arguments)


def command_list(args: argparse.Namespace) -> None:
    from sb3_moorl.checkpoints import read_checkpoint

    for cell in GRIDS[args.grid]():
        done = os.path.exists(cell_path(*cell))
        if args.commands:
            if not done:
                print(cell_command(*cell, store=args.store))
            continue
        checkpoint = None if done else read_checkpoint(checkpoint_folder(*cell))
        if checkpoint is not None:  # an interrupted cell: its command resumes it
            print(f"started {cell_name(*cell)} (checkpoint at {checkpoint['num_timesteps']} steps)")
        else:
            print(("done    " if done else "missing ") + cell_name(*cell))


def command_datasets(args: argparse.Namespace) -> None:
    """Build the datasets of the tasks with the project's collector (scripts/build_datasets.sh)."""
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
    # The grid's qualities: medium-replay (a training run per environment, hours) is not one of its tasks
    env.setdefault("LEVELS", "random medium expert medium-expert")
    env.setdefault("AGENTS_DIR", os.path.join(HERE, os.pardir, os.pardir, "shared", "agents"))
    subprocess.run(["bash", script], env=env, check=True)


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
    cell = sub.add_parser("cell", help="run one cell in this process")
    cell.add_argument("--task", required=True, choices=list(TASKS))
    cell.add_argument("--method", required=True, choices=list(METHODS))
    cell.add_argument("--seed", type=int, required=True)
    cell.add_argument("--progress-bar", action="store_true")
    cell.add_argument("--timesteps", type=int, default=0, help="override the task's budget (smoke runs)")
    cell.add_argument("--eval-freq", type=int, default=0, help="override the task's evaluation frequency")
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
    set_results_folder(args.results)

    if args.command == "run":
        command_run(args)
    elif args.command == "cell":
        run_cell(args.task, args.method, args.seed, args.progress_bar, args.timesteps, args.eval_freq)
    elif args.command == "report":
        import paper_budget  # type: ignore[import-not-found]
        from aggregates import Aggregate  # type: ignore[import-not-found]
        from learning_report import Study, default_aggregates, write_report  # type: ignore[import-not-found]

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
        cells = load_cells()
        # Issue #35: the 300K cells outlive sessions; the running ones are reported from their latest checkpoint
        budget_tasks, budget = tuple(PAPER_BUDGET_TASKS), TASKS["halfcheetah-medium-300k"].timesteps
        running = paper_budget.running_cells(paper_budget_grid(), cells, checkpoint_folder)
        budget_cells = [cell for cell in cells if cell["task"] in PAPER_BUDGET_TASKS] + running
        title = "The paper's budget, 300K steps (issue #35)"
        budget_lines = paper_budget.section_lines(title, budget_tasks, LONG_METHODS, SEEDS, budget_cells, budget)
        comparison = [(LONG_METHODS[0], LONG_METHODS[1])]  # finished cells only: the aggregate of complete runs
        aggregates = default_aggregates(main_tasks, MAIN_METHODS, SEEDS, studies)
        aggregates.append(Aggregate(title, budget_tasks, LONG_METHODS, SEEDS, comparison, "paper_budget"))
        write_report(
            cells, main_tasks, MAIN_METHODS, ABLATION_TASK, ABLATION_METHODS, SEEDS, RESULTS, studies, aggregates,
            budget_lines, [paper_budget.FIGURE],
        )  # fmt: skip
        # beside each 300K task, the 100K runs of the same 30K task (their meta step annealed over 100K)
        shorter = {
            task: (hundred_k, [cell for cell in cells if cell["task"] == hundred_k])
            for task, base in PAPER_BUDGET_TASKS.items()
            for hundred_k, its_base in LONG_TASKS.items()
            if base is not None and its_base == base
        }
        paper_budget.plot(budget_tasks, LONG_METHODS, SEEDS, budget_cells, budget, RESULTS, shorter)
    elif args.command == "list":
        command_list(args)
    elif args.command == "datasets":
        command_datasets(args)


if __name__ == "__main__":
    main()

"""
One cell of the learning benchmark (``benchmarks/learning.py cell``): where its files are in the results folder (its
results file in ``cells/``, its checkpoints in ``checkpoints/``), the reference scores its dataset must have been
built with (``dataset_pins.json``), and ``run_cell``, which trains it in this process, checkpointing as it goes and
resuming from its latest checkpoint when started again.
"""

import json
import math
import os
import platform
import shutil
import subprocess
import time
from typing import Any

from learning_grid import METHODS, TASKS, Task, cell_name
from machine import cpu_model

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_RESULTS = os.path.join(HERE, "results", "learning")
RESULTS, CELLS = DEFAULT_RESULTS, os.path.join(DEFAULT_RESULTS, "cells")
# The teachers' rollouts, and so the reference scores and the calibrated medium noise, come out differently on
# another CPU (most likely torch's kernels, amplified by MuJoCo's chaos; docs/datasets.md). The
# grid's cells were scored with these reference scores: `datasets` builds with them, and a cell refuses a dataset
# whose reference scores differ (its scores would not be comparable with the other cells'), whose size differs from a
# pinned `steps`, or whose transitions differ from a pinned `sha256` (issue #35; a checkpoint records its dataset too)
DATASET_PINS_FILE = os.path.join(HERE, "dataset_pins.json")
# Builds that travel with the repository (<id>/data/, Minari's layout): the 300K cells' halfcheetah-medium (issue #35)
COMMITTED_DATASETS = os.path.join(HERE, "datasets")
with open(DATASET_PINS_FILE) as pins_file:
    DATASET_PINS: dict[str, dict[str, Any]] = json.load(pins_file)


def set_results_folder(folder: str) -> None:
    """Read and write the cells in ``folder`` (``cells/`` and ``checkpoints/`` inside) from now on."""
    global RESULTS, CELLS
    RESULTS, CELLS = folder, os.path.join(folder, "cells")


def cell_path(task: str, method: str, seed: int) -> str:
    """The results file of a cell: it exists only once the cell is complete."""
    return os.path.join(CELLS, cell_name(task, method, seed) + ".json")


def checkpoint_folder(task: str, method: str, seed: int) -> str:
    """The folder of a cell's checkpoints, removed when the cell completes."""
    return os.path.join(RESULTS, "checkpoints", cell_name(task, method, seed))


def load_cells() -> list[dict[str, Any]]:
    """The finished cells of the results folder, one dict per results file, in the order of their names."""
    if not os.path.isdir(CELLS):
        return []
    cells = []
    for name in sorted(os.listdir(CELLS)):
        if name.endswith(".json"):
            with open(os.path.join(CELLS, name)) as file:
                cells.append(json.load(file))
    return cells


NOT_RECORDED = "not recorded"  # a cell or checkpoint older than a record (versions, machine, segments)
# The exit status of a cell that stopped for its stop time, after a checkpoint (sysexits' EX_TEMPFAIL: run it again)
STOPPED_EXIT_CODE = 75
_now = time.time  # the wall clock of stop times (tests replace it)
# Environment steps between two readings of the clock for the stop time itself (about a minute of a 300K cell)
STOP_CHECK_STEPS = 1_000


class CellStopped(Exception):
    """
    A cell stopped for its stop time (``--stop-by``): after a checkpoint, since the next one would come after it, or,
    slower than its last interval, at the stop time itself, its steps since its latest checkpoint lost.

    :param num_timesteps: the steps of its latest checkpoint, where it resumes (0: none)
    :param stop_by: the stop time, seconds since the epoch
    :param reached: stopped at the stop time itself, not after a checkpoint
    """

    def __init__(self, num_timesteps: int, stop_by: float, reached: bool = False) -> None:
        stop = time.strftime("%H:%M:%S", time.localtime(stop_by))
        if reached:
            message = f"reached the stop time {stop}: it resumes from its latest checkpoint, at {num_timesteps} steps"
        else:
            message = f"stopped at {num_timesteps} steps (its latest checkpoint): the next would come after {stop}"
        super().__init__(message)
        self.num_timesteps = num_timesteps


def next_checkpoint_is_late(now: float, last_interval_s: float, stop_by: float) -> bool:
    """
    Whether a checkpoint one more interval away, at the pace of the last one, would come after ``stop_by``.

    :param now: Seconds since the epoch, at the checkpoint just written
    :param last_interval_s: Seconds the last interval took (since the previous checkpoint, or the cell's start)
    :param stop_by: Seconds since the epoch by which the cell must have stopped
    """
    return now + last_interval_s > stop_by


def stop_time_reached(num_timesteps: int, stop_by: float) -> bool:
    """
    Whether the stop time has come, read every ``STOP_CHECK_STEPS`` environment steps (False in between).

    :param num_timesteps: the cell's environment steps so far
    :param stop_by: Seconds since the epoch by which the cell must have stopped
    """
    return num_timesteps % STOP_CHECK_STEPS == 0 and _now() >= stop_by


def _machine() -> dict[str, str]:
    """The CPU a cell runs on: the same seed gives other episodes on another CPU (docs/datasets.md)."""
    import torch as th

    return {"cpu": cpu_model(), "torch_cpu_capability": th.backends.cpu.get_cpu_capability()}


def _git_commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=HERE, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def run_cell(
    task_name: str,
    method: str,
    seed: int,
    progress_bar: bool = False,
    timesteps: int = 0,
    eval_freq: int = 0,
    checkpoint_freq: int = 10_000,
    callback: Any = None,
    stop_by: float | None = None,
) -> dict[str, Any]:
    """
    Train one cell in this process and write its results file.

    Every ``checkpoint_freq`` steps the cell saves the model, its replay buffer, the evaluation history and the
    Q probe (issue #18); started again after an interruption, it resumes from its latest checkpoint, with the
    same ``num_timesteps`` and meta-step schedule, and no evaluation lost or repeated.

    :param task_name: a task of ``learning_grid.TASKS``
    :param method: a method of ``learning_grid.METHODS``
    :param seed: the cell's seed (training, evaluation episodes, the Q probe's batch)
    :param progress_bar: show SB3's progress bar
    :param timesteps: override of the task's budget (smoke runs)
    :param eval_freq: override of the task's evaluation frequency
    :param checkpoint_freq: environment steps between checkpoints, a multiple of the evaluation frequency; 0: none
    :param callback: an extra SB3 callback (tests interrupt a cell with one)
    :param stop_by: seconds since the epoch: after each checkpoint, stop (:class:`CellStopped`) if the next one, at
        the last interval's pace, would come after it, so that a session can end with no step lost (issue #35); a
        cell slower than that (or before its first checkpoint) stops at ``stop_by`` itself, never running past it
    :return: what the results file holds
    :raises CellStopped: stopped for ``stop_by``, its latest checkpoint written (or, past it already, not started)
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
    if stop_by is not None and _now() >= stop_by:
        raise CellStopped(0 if checkpoint is None else checkpoint["num_timesteps"], stop_by)
    # What the cell learns from: datasets rebuilt on another machine hold other episodes (DATASET_PINS), and a cell
    # resumed on those would learn from two datasets in one run (issue #35)
    dataset = minari.load_dataset(task.dataset_id)
    check_pinned_steps(task.dataset_id, dataset.total_steps)
    summary = summarize_dataset(dataset)  # the collector's own figures (docs/datasets.md), cut episodes left out
    dataset_summary = {
        "episodes": summary.n_episodes,
        "steps": summary.n_steps,
        "mean_episode_return": summary.mean_return,
        "sha256": summary.fingerprint,
    }
    check_pinned_fingerprint(task.dataset_id, summary.fingerprint)
    if checkpoint is not None:
        check_same_dataset(task.dataset_id, checkpoint.get("dataset"), dataset_summary)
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
    probe_buffer = OfflineBuffer.from_minari(dataset, model.observation_space, model.action_space, device=model.device)  # type: ignore[arg-type]
    generator_state = th.random.get_rng_state()
    th.manual_seed(1234 + seed)
    probe = probe_buffer.sample(1024)
    th.random.set_rng_state(generator_state)
    q_values: list[float] = []
    elapsed, resumed_at = 0.0, []
    # Each part of the run, with the code and the machine it ran on: a 300K cell is resumed across sessions, maybe on
    # another CPU (issue #35); a checkpoint written before the record has one part "not recorded"
    segment = {"from_step": 0, "commit": commit, "machine": _machine()}
    segments = [segment]
    if checkpoint is not None:
        evaluation.history = checkpoint["history"]
        q_values, elapsed, resumed_at = checkpoint["q_value"], checkpoint["wall_time_s"], checkpoint["resumed_at"]
        resumed_at.append(model.num_timesteps)
        earlier = checkpoint.get("segments", [{"from_step": 0, "commit": NOT_RECORDED, "machine": NOT_RECORDED}])
        segments = [*earlier, {**segment, "from_step": model.num_timesteps}]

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

        interval_start = _now()  # of the interval that the next checkpoint ends, for the pace of --stop-by
        latest = 0 if checkpoint is None else checkpoint["num_timesteps"]  # where a stopped cell resumes

        def _on_step(self) -> bool:
            # Never past the stop time (a session ends there, issue #35): only the clock is read, training unchanged
            if stop_by is not None and stop_time_reached(self.model.num_timesteps, stop_by):
                raise CellStopped(self.latest, stop_by, reached=True)
            return True

        def _on_rollout_start(self) -> None:
            steps = self.model.num_timesteps
            off_interval = not checkpoint_freq or steps == 0 or steps % checkpoint_freq or steps == task.timesteps
            if off_interval or (resumed_at and steps == resumed_at[-1]):
                return  # no checkpoint due, or the one this segment started from

            def save(path: str) -> None:
                model.save(os.path.join(path, "model.zip"))
                model.save_replay_buffer(os.path.join(path, "replay_buffer.pkl"))

            state = {
                "history": evaluation.history,
                "q_value": q_values,
                "wall_time_s": elapsed + time.perf_counter() - segment_start,
                "resumed_at": resumed_at,
                "segments": segments,
                "dataset": dataset_summary,
            }
            write_checkpoint(folder, steps, save, state)
            self.latest = steps
            now = _now()
            if stop_by is not None and next_checkpoint_is_late(now, now - self.interval_start, stop_by):
                raise CellStopped(steps, stop_by)
            self.interval_start = now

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
        "machine": _machine(),
        "segments": segments,
    }
    os.makedirs(CELLS, exist_ok=True)
    path = cell_path(task_name, method, seed)
    with open(path + ".tmp", "w") as file:
        json.dump(result, file, indent=1)
    os.replace(path + ".tmp", path)  # a cell file exists only when the cell is complete
    shutil.rmtree(folder, ignore_errors=True)
    return result


def check_pinned_steps(dataset_id: str, total_steps: int) -> None:
    """
    Raise if a dataset whose size the grid pins (``steps``: 1M for halfcheetah-random, issue #35) holds another
    number of steps: a build at the script's default size has the same reference scores, so that check passes it.
    """
    pinned = DATASET_PINS.get(dataset_id, {}).get("steps")
    if pinned is not None and total_steps != pinned:
        raise ValueError(
            f"{dataset_id} holds {total_steps} steps, but the grid's cells learn from {int(pinned)} "
            f"({os.path.basename(DATASET_PINS_FILE)}): rebuild it with "
            f"`python benchmarks/learning.py datasets --overwrite --only {dataset_id}`"
        )


def check_pinned_fingerprint(dataset_id: str, fingerprint: str | None) -> None:
    """
    Raise if a dataset whose transitions the grid pins (``sha256``, ``sb3_moorl.datasets.dataset_fingerprint``)
    holds other ones: the same collector, seed and pins give other episodes on another CPU (docs/datasets.md), so
    the cells would learn from another dataset than the grid's others (issue #35).
    """
    pins = DATASET_PINS.get(dataset_id, {})
    pinned = pins.get("sha256")
    if pinned is None or fingerprint == pinned:
        return
    command = f"`python benchmarks/learning.py datasets --overwrite --only {dataset_id}`"
    if os.path.isdir(os.path.join(COMMITTED_DATASETS, dataset_id)):
        fix = f"{command} replaces it with the build committed in benchmarks/datasets"
    else:
        built_on = pins.get("built_on", "not recorded")
        fix = f"run {command} on a machine like the pin's ({built_on}), or copy that build into this store"
    raise ValueError(
        f"{dataset_id} holds other transitions (sha256 {fingerprint}) than the grid's cells learn from "
        f"(sha256 {pinned}, {os.path.basename(DATASET_PINS_FILE)}; the same build on another CPU gives other "
        f"episodes): {fix}"
    )


def check_same_dataset(dataset_id: str, recorded: dict[str, Any] | None, found: dict[str, Any]) -> None:
    """
    Raise if a checkpoint was written while learning from other transitions than ``dataset_id`` holds now (a
    rebuild): resumed, the cell would learn from two datasets in one run. A checkpoint written before the record
    (no ``dataset``) is checked by the pin alone (:func:`check_pinned_fingerprint`).
    """
    if recorded is None or recorded.get("sha256") is None:
        return
    if recorded["sha256"] != found["sha256"]:
        raise ValueError(
            f"The checkpoint learned from {dataset_id} with sha256 {recorded['sha256']} ({recorded['episodes']} "
            f"episodes, mean return {recorded['mean_episode_return']:.2f}), but the store's {dataset_id} has sha256 "
            f"{found['sha256']} ({found['episodes']} episodes, mean return {found['mean_episode_return']:.2f}): "
            "resuming would mix two datasets in one run. Put the checkpoint's build back in the store "
            "(MINARI_DATASETS_PATH), or remove the checkpoint folder to start the cell again"
        )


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

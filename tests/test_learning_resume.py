"""A learning-benchmark cell stopped at any moment resumes from its last checkpoint (issue #18)."""

import json
import os
import sys
import warnings

import gymnasium as gym
import minari
import pytest
from conftest import rollout_episodes
from minari.data_collector import EpisodeBuffer
from stable_baselines3.common.callbacks import BaseCallback

from sb3_moorl.checkpoints import read_checkpoint

sys.path.insert(0, os.path.join(os.path.dirname(__file__), os.pardir, "benchmarks"))
import learning  # type: ignore[import-not-found]
import learning_cell  # type: ignore[import-not-found]
import learning_grid  # type: ignore[import-not-found]

TASK = "pendulum-tiny"
SMALL = dict(batch_size=16, learning_starts=50, buffer_size=2000, policy_kwargs=dict(net_arch=[16]))


class Interrupted(Exception):
    pass


class Recorder(BaseCallback):
    """Records ``(num_timesteps, meta step size)`` at every step, and stops the run at ``stop_at`` (a crash)."""

    def __init__(self, stop_at: int = 0) -> None:
        super().__init__()
        self.stop_at = stop_at
        self.meta_steps: list[tuple[int, float]] = []
        self.horizons: set[int | None] = set()

    def _on_step(self) -> bool:
        self.meta_steps.append((self.model.num_timesteps, self.model.meta_optimizer.param_groups[0]["lr"]))
        self.horizons.add(self.model.meta_step_horizon)
        if self.model.num_timesteps == self.stop_at:
            raise Interrupted
        return True


@pytest.fixture
def tiny_task(monkeypatch, tmp_path):
    env = gym.make("Pendulum-v1")
    buffers = [EpisodeBuffer(id=i, **episode) for i, episode in enumerate(rollout_episodes(env, n_episodes=3))]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        minari.create_dataset_from_buffers(
            "test/pendulum/ref-v0", buffers, env="Pendulum-v1", ref_min_score=-1400.0, ref_max_score=-150.0, data_format="hdf5"
        )
    task = learning_grid.Task("Pendulum-v1", "test/pendulum/ref-v0", 300, eval_freq=50, n_eval_episodes=1, kwargs=SMALL)
    monkeypatch.setitem(learning_grid.TASKS, TASK, task)
    monkeypatch.setattr(learning_cell, "RESULTS", str(tmp_path / "results"))
    monkeypatch.setattr(learning_cell, "CELLS", str(tmp_path / "results" / "cells"))
    return task


def test_cell_resumes_where_it_stopped(tiny_task):
    folder = learning_cell.checkpoint_folder(TASK, "moorl", 0)
    crash = Recorder(stop_at=230)
    with pytest.raises(Interrupted):
        learning_cell.run_cell(TASK, "moorl", 0, checkpoint_freq=100, callback=crash)
    assert not os.path.exists(learning_cell.cell_path(TASK, "moorl", 0))
    checkpoint = read_checkpoint(folder)
    assert checkpoint is not None and checkpoint["num_timesteps"] == 200
    assert checkpoint["history"]["timesteps"] == [50, 100, 150, 200]
    assert sorted(os.listdir(folder)) == ["latest", "step_200"]  # older checkpoints are removed

    resumed = Recorder()
    result = learning_cell.run_cell(TASK, "moorl", 0, checkpoint_freq=100, callback=resumed)
    # no step lost or repeated: the resumed segment starts at 201, the evaluations are those of one run
    assert resumed.meta_steps[0][0] == 201 and resumed.meta_steps[-1][0] == 300
    assert result["timesteps"] == [50, 100, 150, 200, 250, 300]
    assert len(result["normalized_score"]) == len(result["q_value"]) == 6
    assert result["resumed_at"] == [200]
    assert result["dataset"]["episodes"] == 3 and result["dataset"]["steps"] == 600
    assert {"mujoco", "gymnasium"} <= set(result["versions"]) and result["machine"]["torch_cpu_capability"]
    # each part of the run with its code and machine (issue #35: a 300K cell is resumed across sessions)
    assert [part["from_step"] for part in result["segments"]] == [0, 200]
    assert all(part["commit"] == result["commit"] and part["machine"] == result["machine"] for part in result["segments"])
    assert checkpoint["segments"] == result["segments"][:1]
    assert not os.path.exists(folder)
    with open(learning_cell.cell_path(TASK, "moorl", 0)) as file:
        assert json.load(file)["timesteps"] == result["timesteps"]

    # the same meta-step schedule as an uninterrupted run of the same cell, over the same horizon
    learning_cell.set_results_folder(os.path.join(learning_cell.RESULTS, "uninterrupted"))
    whole = Recorder()
    learning_cell.run_cell(TASK, "moorl", 0, checkpoint_freq=100, callback=whole)
    assert crash.horizons == resumed.horizons == whole.horizons == {300}
    # steps 1-200 from the first segment (201-230 were lost with the crash and run again), 201-300 from the second
    assert crash.meta_steps[:200] + resumed.meta_steps == whole.meta_steps


class SettingsRecorder(BaseCallback):
    """Records what the model trains on at every step (its data and its update), and stops at ``stop_at``."""

    def __init__(self, stop_at: int = 0) -> None:
        super().__init__()
        self.stop_at = stop_at
        self.settings: set[tuple[bool, bool, str]] = set()
        self.offline_shares: set[float] = set()

    def _on_step(self) -> bool:
        model = self.model
        self.settings.add((model.offline_buffer is not None, model.meta_update, model.sampling_mode))
        if "train/offline_share" in model.logger.name_to_value:
            self.offline_shares.add(model.logger.name_to_value["train/offline_share"])
        if model.num_timesteps == self.stop_at:
            raise Interrupted
        return True


@pytest.mark.parametrize(
    ("method", "settings"), [("sac", (False, False, "pick_buffer")), ("symmetric", (True, False, "symmetric"))]
)
def test_baseline_cells_train_as_their_method_says_and_resume(tiny_task, method, settings):
    """
    The baselines' cells as closely as MOORL's: `sac` learns online only, `symmetric` from batches half offline
    (the long grid's pair of `moorl`), no meta-update for either, before and after a resume.
    """
    crash = SettingsRecorder(stop_at=230)
    with pytest.raises(Interrupted):
        learning_cell.run_cell(TASK, method, 0, checkpoint_freq=100, callback=crash)
    resumed = SettingsRecorder()
    result = learning_cell.run_cell(TASK, method, 0, checkpoint_freq=100, callback=resumed)
    assert crash.settings == resumed.settings == {settings}
    # the share of offline samples in each train() call: every batch half offline (8 of 16), or no dataset at all
    assert crash.offline_shares == resumed.offline_shares == ({0.5} if method == "symmetric" else set())
    assert result["timesteps"] == [50, 100, 150, 200, 250, 300] and result["resumed_at"] == [200]
    options = {key: value for key, value in learning_grid.METHODS[method].items() if key != "offline"}
    assert result["uses_offline_data"] == settings[0] and result["options"] == {**SMALL, **options}


def test_a_checkpoint_written_before_segments_were_recorded_resumes(tiny_task):
    """The 300K cells of issue #35 started at a commit that recorded no segments: the first part is "not recorded"."""
    with pytest.raises(Interrupted):
        learning_cell.run_cell(TASK, "moorl", 0, checkpoint_freq=100, callback=Recorder(stop_at=130))
    folder = learning_cell.checkpoint_folder(TASK, "moorl", 0)
    checkpoint = read_checkpoint(folder)
    assert checkpoint is not None
    state_file = os.path.join(checkpoint["path"], "state.json")
    with open(state_file) as file:
        state = json.load(file)
    del state["segments"]
    with open(state_file, "w") as file:
        json.dump(state, file)
    result = learning_cell.run_cell(TASK, "moorl", 0, checkpoint_freq=100)
    assert result["segments"][0] == {"from_step": 0, "commit": "not recorded", "machine": "not recorded"}
    assert result["segments"][1]["from_step"] == 100 and result["segments"][1]["commit"] == result["commit"]


def test_checkpoints_fall_on_evaluations(tiny_task):
    with pytest.raises(ValueError, match="multiple of eval_freq"):
        learning_cell.run_cell(TASK, "moorl", 0, checkpoint_freq=75)


def test_cell_refuses_a_dataset_scored_otherwise(tiny_task, monkeypatch):
    """A dataset rebuilt with other reference scores than the grid's pins would give incomparable scores."""
    monkeypatch.setitem(learning_cell.DATASET_PINS, tiny_task.dataset_id, dict(ref_min_score=-1400.0, ref_max_score=-100.0))
    with pytest.raises(ValueError, match=r"reference scores -1400.0 / -150.0, but .* -1400.0 / -100.0.*--overwrite"):
        learning_cell.run_cell(TASK, "moorl", 0)
    assert not os.path.exists(learning_cell.cell_path(TASK, "moorl", 0))
    # within float noise of the pins (the same teacher's return, measured on another CPU): accepted
    learning_cell.check_reference_scores(tiny_task.dataset_id, -1400.0, -100.0 * (1 + 1e-9))


def test_cell_refuses_a_dataset_of_another_size(tiny_task, monkeypatch):
    """Issue #35: halfcheetah-random is pinned at 1M steps; a build at the default size has the same references."""
    pins = dict(ref_min_score=-1400.0, ref_max_score=-150.0, steps=10**6)
    monkeypatch.setitem(learning_cell.DATASET_PINS, tiny_task.dataset_id, pins)
    with pytest.raises(ValueError, match=r"holds \d+ steps, but the grid's cells learn from 1000000 .*--overwrite --only"):
        learning_cell.run_cell(TASK, "moorl", 0)
    assert not os.path.exists(learning_cell.cell_path(TASK, "moorl", 0))
    learning_cell.check_pinned_steps(tiny_task.dataset_id, 10**6)  # the pinned size: accepted


def test_pins_cover_the_grid_datasets():
    assert {task.dataset_id for task in learning_grid.TASKS.values()} == set(learning_cell.DATASET_PINS)


def test_datasets_command_rebuilds_the_named_datasets_alone(monkeypatch):
    """`datasets --only ID` hands the build script those IDs (ONLY), and refuses an ID that no task learns from."""
    calls = []
    monkeypatch.setattr(learning.subprocess, "run", lambda command, env, check: calls.append(env))
    monkeypatch.delenv("ONLY", raising=False)
    args = dict(steps=1000, overwrite=True)
    learning.command_datasets(learning.argparse.Namespace(**args, only=["local/hopper/medium-v0"]))
    assert calls[-1]["ONLY"] == "local/hopper/medium-v0" and calls[-1]["OVERWRITE"] == "1"
    learning.command_datasets(learning.argparse.Namespace(**args, only=None))
    assert "ONLY" not in calls[-1]  # every dataset of the grid
    with pytest.raises(SystemExit, match=r"local/hopper/medium-v1 is not a dataset of the grid's tasks.*medium-v0"):
        learning.command_datasets(learning.argparse.Namespace(**args, only=["local/hopper/medium-v1"]))
    assert len(calls) == 2

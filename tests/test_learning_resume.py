"""A learning-benchmark cell stopped at any moment resumes from its last checkpoint (issue #18)."""

import datetime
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
from sb3_moorl.datasets import dataset_fingerprint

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


def _checkpoint_of_an_interrupted_cell() -> dict:
    """Run the tiny task's MOORL cell until a crash at step 130: its checkpoint, at step 100."""
    with pytest.raises(Interrupted):
        learning_cell.run_cell(TASK, "moorl", 0, checkpoint_freq=100, callback=Recorder(stop_at=130))
    checkpoint = read_checkpoint(learning_cell.checkpoint_folder(TASK, "moorl", 0))
    assert checkpoint is not None and checkpoint["num_timesteps"] == 100
    return checkpoint


def test_a_checkpoint_written_before_segments_were_recorded_resumes(tiny_task):
    """
    The 300K cells of issue #35 started at a commit that recorded no segments (the first part is "not recorded")
    and no dataset (the pin alone checks it).
    """
    checkpoint = _checkpoint_of_an_interrupted_cell()
    state_file = os.path.join(checkpoint["path"], "state.json")
    with open(state_file) as file:
        state = json.load(file)
    del state["segments"], state["dataset"]
    with open(state_file, "w") as file:
        json.dump(state, file)
    result = learning_cell.run_cell(TASK, "moorl", 0, checkpoint_freq=100)
    assert result["segments"][0] == {"from_step": 0, "commit": "not recorded", "machine": "not recorded"}
    assert result["segments"][1]["from_step"] == 100 and result["segments"][1]["commit"] == result["commit"]
    assert result["dataset"]["sha256"] == checkpoint["dataset"]["sha256"]  # recorded from the resumption on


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


def test_cell_refuses_a_dataset_other_than_the_pinned_one(tiny_task, monkeypatch):
    """Issue #35: the same build gives other episodes on another CPU; a pinned sha256 refuses those, naming the fix."""
    pins = dict(ref_min_score=-1400.0, ref_max_score=-150.0, sha256="0" * 64)
    monkeypatch.setitem(learning_cell.DATASET_PINS, tiny_task.dataset_id, pins)
    with pytest.raises(ValueError, match=r"holds other transitions \(sha256 [0-9a-f]{64}\) .* 0{64}.*--only .* a machine"):
        learning_cell.run_cell(TASK, "moorl", 0)
    assert not os.path.exists(learning_cell.cell_path(TASK, "moorl", 0))
    pins["sha256"] = dataset_fingerprint(minari.load_dataset(tiny_task.dataset_id))
    learning_cell.run_cell(TASK, "moorl", 0, checkpoint_freq=0)  # the pinned transitions: accepted


def test_cell_refuses_to_resume_on_another_dataset(tiny_task):
    """A checkpoint records its dataset's sha256: a rebuild with other episodes is refused, the checkpoint kept."""
    checkpoint = _checkpoint_of_an_interrupted_cell()
    folder = learning_cell.checkpoint_folder(TASK, "moorl", 0)
    dataset = minari.load_dataset(tiny_task.dataset_id)
    assert checkpoint["dataset"]["sha256"] == dataset_fingerprint(dataset)
    assert checkpoint["dataset"]["episodes"] == 3 and checkpoint["dataset"]["steps"] == 600
    # the same id rebuilt with other episodes (another seed)
    env = gym.make("Pendulum-v1")
    buffers = [EpisodeBuffer(id=i, **episode) for i, episode in enumerate(rollout_episodes(env, n_episodes=3, seed=5))]
    minari.delete_dataset(tiny_task.dataset_id)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        minari.create_dataset_from_buffers(
            tiny_task.dataset_id, buffers, env="Pendulum-v1", ref_min_score=-1400.0, ref_max_score=-150.0, data_format="hdf5"
        )
    with pytest.raises(ValueError, match=r"with sha256 [0-9a-f]{64} \(3 episodes.*mix two datasets.*remove the checkpoint"):
        learning_cell.run_cell(TASK, "moorl", 0, checkpoint_freq=100)
    assert read_checkpoint(folder)["path"] == checkpoint["path"]  # kept: removing it is the user's choice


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


class FakeClock:
    """A wall clock that moves 10 s at each reading: stop times without sleeping or measuring (issue #35)."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        self.now += 10.0
        return self.now


def test_a_cell_stops_after_the_checkpoint_before_its_stop_time_and_resumes(tiny_task, monkeypatch):
    """`--stop-by`: the first checkpoint is at 100 steps; the next, at the same pace, would be late: stop there."""
    monkeypatch.setattr(learning_cell, "_now", FakeClock())
    with pytest.raises(learning_cell.CellStopped, match="stopped at 100 steps") as stopped:
        learning_cell.run_cell(TASK, "moorl", 0, checkpoint_freq=100, stop_by=35.0)
    assert stopped.value.num_timesteps == 100
    checkpoint = read_checkpoint(learning_cell.checkpoint_folder(TASK, "moorl", 0))
    assert checkpoint is not None and checkpoint["num_timesteps"] == 100
    assert not os.path.exists(learning_cell.cell_path(TASK, "moorl", 0))
    # past the stop time already: not even loaded
    with pytest.raises(learning_cell.CellStopped, match="stopped at 100 steps"):
        learning_cell.run_cell(TASK, "moorl", 0, checkpoint_freq=100, stop_by=1.0)
    result = learning_cell.run_cell(TASK, "moorl", 0, checkpoint_freq=100)  # no stop time: to the end
    assert result["timesteps"] == [50, 100, 150, 200, 250, 300] and result["resumed_at"] == [100]


class ClockAt(BaseCallback):
    """Sets a fake wall clock to ``then`` once the run reaches ``step``: a cell slower than its last interval."""

    def __init__(self, clock: list[float], step: int, then: float) -> None:
        super().__init__()
        self.clock, self.step, self.then = clock, step, then

    def _on_step(self) -> bool:
        if self.model.num_timesteps == self.step:
            self.clock[0] = self.then
        return True


def test_a_cell_slower_than_its_last_interval_stops_at_its_stop_time(tiny_task, monkeypatch):
    """
    `--stop-by` never lets a cell run past the stop time: at 100 steps the next checkpoint looks on time, the clock
    then jumps past it at 150, and the cell stops at its next reading (every STOP_CHECK_STEPS), resuming from 100.
    """
    clock = [0.0]
    monkeypatch.setattr(learning_cell, "_now", lambda: clock[0])
    monkeypatch.setattr(learning_cell, "STOP_CHECK_STEPS", 10)
    late = ClockAt(clock, step=150, then=1000.0)
    with pytest.raises(learning_cell.CellStopped, match=r"reached the stop time .* at 100 steps") as stopped:
        learning_cell.run_cell(TASK, "moorl", 0, checkpoint_freq=100, callback=late, stop_by=500.0)
    assert stopped.value.num_timesteps == 100
    assert late.model.num_timesteps == 160  # the first reading at or after 150
    assert read_checkpoint(learning_cell.checkpoint_folder(TASK, "moorl", 0))["num_timesteps"] == 100
    assert not os.path.exists(learning_cell.cell_path(TASK, "moorl", 0))
    clock[0] = 0.0
    result = learning_cell.run_cell(TASK, "moorl", 0, checkpoint_freq=100, stop_by=500.0)  # in time: to the end
    assert result["timesteps"] == [50, 100, 150, 200, 250, 300] and result["resumed_at"] == [100]


def test_a_stop_time_never_reached_leaves_training_unchanged(tiny_task, monkeypatch, tmp_path):
    """Reading the clock for the stop time touches no generator: the same scores and Q values as with none."""
    monkeypatch.setattr(learning_cell, "STOP_CHECK_STEPS", 10)
    without = learning_cell.run_cell(TASK, "moorl", 0, checkpoint_freq=0)
    monkeypatch.setattr(learning_cell, "RESULTS", str(tmp_path / "again"))
    monkeypatch.setattr(learning_cell, "CELLS", str(tmp_path / "again" / "cells"))
    with_stop_time = learning_cell.run_cell(TASK, "moorl", 0, checkpoint_freq=0, stop_by=learning_cell._now() + 1e6)
    assert with_stop_time["normalized_score"] == without["normalized_score"]
    assert with_stop_time["q_value"] == without["q_value"]


def test_next_checkpoint_is_late():
    assert learning_cell.next_checkpoint_is_late(now=100.0, last_interval_s=30.0, stop_by=129.0)
    assert not learning_cell.next_checkpoint_is_late(now=100.0, last_interval_s=30.0, stop_by=130.0)


def test_stop_by_is_a_time_of_day_minutes_or_an_epoch():
    now = datetime.datetime(2026, 12, 23, 20, 30)
    assert learning.parse_stop_by("21:45", now) == datetime.datetime(2026, 12, 23, 21, 45).timestamp()
    assert learning.parse_stop_by("08:00", now) == datetime.datetime(2026, 12, 24, 8, 0).timestamp()  # tomorrow
    assert learning.parse_stop_by("+90", now) == now.timestamp() + 5400.0
    assert learning.parse_stop_by("@1766000000.5", now) == 1766000000.5
    for text in ("21h45", "+nan", "@inf", "soon", "25:00", ""):
        with pytest.raises(learning.argparse.ArgumentTypeError, match="HH:MM"):
            learning.parse_stop_by(text, now)


def test_the_runner_starts_no_cell_after_one_stopped(monkeypatch, tmp_path, capsys):
    """`run --stop-by`: each cell gets the resolved time; once one exits 75, the runner starts no other."""
    commands = []

    def call(command, stdout, stderr, env):
        commands.append(command)
        return learning_cell.STOPPED_EXIT_CODE

    monkeypatch.setattr(learning.subprocess, "call", call)
    monkeypatch.setattr(learning_cell, "RESULTS", str(tmp_path / "results"))
    monkeypatch.setattr(learning_cell, "CELLS", str(tmp_path / "results" / "cells"))
    monkeypatch.setattr(learning_cell, "_now", lambda: 1000.0)
    args = dict(methods=["moorl", "symmetric"], tasks=["hopper-medium"], seeds=[0, 1], max_cells=0, timesteps=0)
    learning.command_run(learning.argparse.Namespace(**args, jobs=1, grid="main", stop_by=2000.0))
    assert len(commands) == 1 and commands[0][-2:] == ["--stop-by", "@2000.0"]
    output = capsys.readouterr().out
    assert "stopped for the stop time" in output and output.count("not started (stop time)") == 3
    commands.clear()
    learning.command_run(learning.argparse.Namespace(**args, jobs=1, grid="main", stop_by=500.0))  # past already
    assert commands == []


def test_datasets_command_copies_the_committed_builds(monkeypatch, tmp_path, minari_store):
    """
    Issue #35: builds committed with the repository are copied into the store, never rebuilt (SKIP) nor written; a
    copy in the store is kept unless --overwrite.
    """
    env = gym.make("Pendulum-v1")
    buffers = [EpisodeBuffer(id=i, **episode) for i, episode in enumerate(rollout_episodes(env, n_episodes=2))]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        dataset = minari.create_dataset_from_buffers("local/pendulum/committed-v0", buffers, env="Pendulum-v1")
    fingerprint = dataset_fingerprint(dataset)
    committed = tmp_path / "committed"
    os.makedirs(committed / "local" / "pendulum")
    os.replace(
        os.path.join(minari_store, "local", "pendulum", "committed-v0"), committed / "local" / "pendulum" / "committed-v0"
    )
    monkeypatch.setattr(learning_cell, "COMMITTED_DATASETS", str(committed))
    committed_files = {path: path.read_bytes() for path in committed.rglob("*") if path.is_file()}
    calls = []
    monkeypatch.setattr(learning.subprocess, "run", lambda command, env, check: calls.append(env))
    assert learning.committed_datasets() == ["local/pendulum/committed-v0"]

    args = dict(steps=1000, only=None)
    learning.command_datasets(learning.argparse.Namespace(**args, overwrite=False))
    assert calls[-1]["SKIP"] == "local/pendulum/committed-v0"  # the build script leaves it alone
    copy = minari.load_dataset("local/pendulum/committed-v0")
    assert dataset_fingerprint(copy) == fingerprint
    # a store copy that differs is kept without --overwrite, replaced with it
    with open(os.path.join(minari_store, "local", "pendulum", "committed-v0", "marker"), "w") as file:
        file.write("the store's")
    learning.command_datasets(learning.argparse.Namespace(**args, overwrite=False))
    assert os.path.exists(os.path.join(minari_store, "local", "pendulum", "committed-v0", "marker"))
    learning.command_datasets(learning.argparse.Namespace(**args, overwrite=True))
    assert not os.path.exists(os.path.join(minari_store, "local", "pendulum", "committed-v0", "marker"))
    assert dataset_fingerprint(minari.load_dataset("local/pendulum/committed-v0")) == fingerprint
    # --only another dataset: nothing copied, the committed one still skipped by the script
    learning.command_datasets(learning.argparse.Namespace(steps=1000, only=["local/hopper/medium-v0"], overwrite=True))
    assert calls[-1]["SKIP"] == "local/pendulum/committed-v0" and calls[-1]["ONLY"] == "local/hopper/medium-v0"
    # the committed folder is only read, and never a store
    assert {path: path.read_bytes() for path in committed.rglob("*") if path.is_file()} == committed_files
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(committed))
    with pytest.raises(SystemExit, match="is the committed datasets' folder"):
        learning.copy_committed_dataset("local/pendulum/committed-v0", str(committed), overwrite=True)


def test_datasets_command_with_committed_datasets_alone_runs_no_build(monkeypatch):
    """`datasets --only` of committed builds copies them and never starts the build script (which needs teachers)."""
    copied, calls = [], []
    monkeypatch.setattr(learning, "copy_committed_dataset", lambda dataset_id, store, overwrite: copied.append(dataset_id))
    monkeypatch.setattr(learning.subprocess, "run", lambda command, env, check: calls.append(env))
    args = dict(steps=1000, overwrite=False)
    learning.command_datasets(learning.argparse.Namespace(**args, only=["local/halfcheetah/medium-v0"]))
    assert copied == ["local/halfcheetah/medium-v0"] and calls == []
    learning.command_datasets(
        learning.argparse.Namespace(**args, only=["local/halfcheetah/medium-v0", "local/hopper/medium-v0"])
    )
    assert calls[-1]["ONLY"] == "local/halfcheetah/medium-v0 local/hopper/medium-v0"
    assert calls[-1]["SKIP"] == "local/halfcheetah/medium-v0"


def test_the_committed_halfcheetah_medium_is_the_pinned_one(monkeypatch):
    """The build the 300K cells learn from travels with the repository, with the transitions its pin names."""
    dataset_id = "local/halfcheetah/medium-v0"
    assert learning.committed_datasets() == [dataset_id]
    with open(os.path.join(learning_cell.COMMITTED_DATASETS, dataset_id, "data", "metadata.json")) as file:
        metadata = json.load(file)
    assert metadata["total_steps"] == 100_000 and metadata["total_episodes"] == 100
    monkeypatch.setenv("MINARI_DATASETS_PATH", learning_cell.COMMITTED_DATASETS)  # read only
    dataset = minari.load_dataset(dataset_id)
    assert dataset_fingerprint(dataset) == learning_cell.DATASET_PINS[dataset_id]["sha256"]
    # another build of it on this store is refused with the committed copy as the fix
    with pytest.raises(
        ValueError, match=r"--overwrite --only local/halfcheetah/medium-v0` replaces it with the build committed"
    ):
        learning_cell.check_pinned_fingerprint(dataset_id, "f" * 64)

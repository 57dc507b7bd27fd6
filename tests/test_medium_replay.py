"""
medium-replay datasets (issue #16; issue #37: as D4RL made them): every transition of SB3's SAC, at its defaults (one
gradient step per environment step), trained online until it reaches the target score. A tiny agent on
``conftest.ActionRewardEnv("distance")`` (reward -(a - 0.6)^2, 10-step episodes) reaches 90% of the teacher's score in a
few hundred steps.
"""

import json
import os
import pickle

import gymnasium as gym
import minari
import numpy as np
import pytest
from conftest import push_right
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback

from sb3_moorl.checkpoints import read_checkpoint, write_checkpoint
from sb3_moorl.datasets import (
    COLLECTION_METADATA_KEY,
    TargetNotReachedError,
    collect_dataset,
    dataset_exists,
    summarize_dataset,
    train_to_score,
)
from sb3_moorl.datasets.__main__ import main
from sb3_moorl.datasets.replay import DEFAULT_TRAIN_KWARGS, sac_hyperparameters

ENV_ID = "sb3_moorl_tests/ActionDistance-v0"
LENGTH = 10
# A small, quick agent: random actions for 100 steps (SAC's default learning_starts), then SAC's default one gradient
# step per environment step
TRAIN_KWARGS = dict(batch_size=32, learning_rate=3e-3, policy_kwargs=dict(net_arch=[16, 16]), device="cpu")
LEARNING_STARTS = 100
# Random actions: E[(a - 0.6)^2] = 1/3 + 0.36 per step; the teacher (a = 1): 0.16 per step
REF_MIN, REF_MAX = -LENGTH * (1 / 3 + 0.36), -LENGTH * 0.16
FAST = dict(ref_random_episodes=20, ref_episodes=1, progress=False, verbose=0)


def _env():
    return gym.make(ENV_ID, length=LENGTH)


def test_the_dataset_is_the_whole_training_in_order():
    run = train_to_score(
        _env(),
        _env(),
        ref_min_score=REF_MIN,
        ref_max_score=REF_MAX,
        target_fraction=0.9,
        max_steps=3000,
        seed=1,
        eval_freq=50,
        eval_episodes=2,
        train_kwargs=TRAIN_KWARGS,
    )
    model = run.model
    # SB3's own SAC (not this project's MOORL), one gradient step per environment step after the warm-up: every step
    # from learning_starts + 1 on but the last, made just before the callback stopped training
    assert type(model) is SAC and run.reached
    assert (model.train_freq.frequency, model.train_freq.unit.value, model.gradient_steps) == (1, "step", 1)
    assert model.learning_starts == LEARNING_STARTS
    assert model._n_updates == model.num_timesteps - LEARNING_STARTS - 1
    # Stopped at the first evaluation that reached the target
    scores = [evaluation["normalized_score"] for evaluation in run.evaluations]
    assert scores[-1] >= 90.0 and all(score < 90.0 for score in scores[:-1])
    assert [evaluation["timesteps"] for evaluation in run.evaluations] == [50.0 * (i + 1) for i in range(len(scores))]
    assert len(scores) >= 3  # the untrained agent (random warm-up until step 100) did not reach it
    assert run.evaluations[-1]["timesteps"] == model.num_timesteps

    # Every transition the agent made, in order: the replay buffer's (which lacks the very last step, made just
    # before the callback stopped training)
    episodes = run.episodes
    n_steps = sum(len(episode["rewards"]) for episode in episodes)
    assert n_steps == model.num_timesteps
    buffer = model.replay_buffer
    assert buffer.pos == n_steps - 1
    observations = np.concatenate([episode["observations"][:-1] for episode in episodes])
    next_observations = np.concatenate([episode["observations"][1:] for episode in episodes])
    actions = np.concatenate([episode["actions"] for episode in episodes])
    rewards = np.concatenate([episode["rewards"] for episode in episodes])
    n = buffer.pos
    np.testing.assert_array_equal(observations[:n], buffer.observations[:n, 0])
    np.testing.assert_array_equal(next_observations[:n], buffer.next_observations[:n, 0])
    np.testing.assert_allclose(actions[:n], buffer.actions[:n, 0], rtol=1e-6)  # actions in [-1, 1]: not rescaled
    np.testing.assert_allclose(rewards[:n], buffer.rewards[:n, 0], rtol=1e-6)
    # Episodes: the time limit's, whole, except the last one, cut by the stop (marked truncated)
    assert all(len(episode["rewards"]) == LENGTH and episode["truncations"][-1] for episode in episodes[:-1])
    assert not any(episode["cut"] for episode in episodes[:-1])
    last = episodes[-1]
    assert last["truncations"][-1] and last["cut"] == (len(last["rewards"]) < LENGTH)
    assert episodes[0]["seed"] == 1  # the first reset is the agent's seed
    assert run.train_kwargs == {"policy": "MlpPolicy", **TRAIN_KWARGS}
    assert run.hyperparameters["batch_size"] == 32 and run.hyperparameters["gradient_steps"] == 1


def test_sac_at_its_defaults():
    """Without train_kwargs, medium-replay's SAC is SB3's at its defaults, those of D4RL's SAC (docs/datasets.md)."""
    assert DEFAULT_TRAIN_KWARGS == {}
    run = train_to_score(
        _env(), _env(), ref_min_score=REF_MIN, ref_max_score=REF_MAX, target_fraction=0.9, max_steps=1, eval_freq=1,
        eval_episodes=1, train_kwargs={"device": "cpu"},
    )  # fmt: skip
    assert type(run.model) is SAC and run.hyperparameters == sac_hyperparameters(run.model)
    hyperparameters = dict(run.hyperparameters)
    assert hyperparameters.pop("stable_baselines3")
    assert hyperparameters == {
        "learning_rate": 3e-4, "buffer_size": 1_000_000, "learning_starts": 100, "batch_size": 256, "tau": 0.005,
        "gamma": 0.99, "train_freq": [1, "step"], "gradient_steps": 1, "ent_coef": "auto", "target_update_interval": 1,
        "target_entropy": -1.0, "net_arch": [256, 256],
    }  # fmt: skip


def test_collect_medium_replay():
    dataset = collect_dataset(
        ENV_ID,
        push_right,
        n_steps=3000,
        dataset_id="test/distance/medium-replay-v0",
        quality="medium-replay",
        env_kwargs={"length": LENGTH},
        target_fraction=0.9,
        train_kwargs=TRAIN_KWARGS,
        eval_freq=50,
        eval_episodes=2,
        **FAST,
    )
    metadata = dataset.storage.metadata
    info = metadata[COLLECTION_METADATA_KEY]
    training = info["training"]
    assert info["quality"] == "medium-replay" and info["max_steps"] == 3000
    assert info["n_steps"] == dataset.total_steps == training["evaluations"][-1]["timesteps"] < 3000
    assert training["algorithm"] == "SAC" and "meta_update" not in training
    assert training["train_kwargs"] == {"policy": "MlpPolicy", **TRAIN_KWARGS}
    hyperparameters = training["hyperparameters"]
    assert hyperparameters["gradient_steps"] == 1 and hyperparameters["train_freq"] == [1, "step"]
    assert hyperparameters["learning_starts"] == LEARNING_STARTS and hyperparameters["batch_size"] == 32
    assert (
        hyperparameters["tau"] == 0.005 and hyperparameters["ent_coef"] == "auto" and hyperparameters["net_arch"] == [16, 16]
    )
    assert (training["eval_freq"], training["eval_episodes"]) == (50, 2)
    # Reference scores measured as for the other qualities: random policy, and the teacher (a = 1, -0.16 a step)
    assert metadata["ref_max_score"] == pytest.approx(REF_MAX)
    assert metadata["ref_min_score"] < metadata["ref_max_score"]
    assert metadata["algorithm_name"] == "SAC (stable-baselines3), replay buffer"
    assert "every transition, in order" in metadata["description"].lower() and "SAC" in metadata["description"]
    summary = summarize_dataset(dataset)
    assert summary.target_normalized_score == pytest.approx(90.0)
    assert summary.reached_normalized_score == training["evaluations"][-1]["normalized_score"] >= 90.0
    assert f"the training (evaluation at step {dataset.total_steps}) reached" in str(summary)
    assert dataset.env_spec.id == ENV_ID and dataset.env_spec.kwargs["length"] == LENGTH


def test_target_not_reached_writes_nothing(capsys):
    kwargs = dict(quality="medium-replay", env_kwargs={"length": LENGTH}, train_kwargs=TRAIN_KWARGS, eval_freq=50)
    with pytest.raises(
        TargetNotReachedError, match=r"did not reach the target normalised score 99\.0.*--steps.*--target-fraction"
    ):
        collect_dataset(
            ENV_ID,
            push_right,
            n_steps=120,
            dataset_id="test/distance/mr-v0",
            target_fraction=0.99,
            eval_episodes=1,
            **kwargs,
            **FAST,
        )
    assert not dataset_exists("test/distance/mr-v0")
    # MOORL's arguments are not SAC's (issue #37); the seed and environment are the run's
    for train_kwargs, message in (
        ({"meta_update": True}, r"\['meta_update'\] are not arguments of SB3's SAC"),
        ({"seed": 3}, "must not set"),
    ):
        with pytest.raises(ValueError, match=message):
            collect_dataset(
                ENV_ID,
                push_right,
                n_steps=120,
                dataset_id="test/distance/mr-v0",
                **{**kwargs, "train_kwargs": train_kwargs},
                **FAST,
            )
    # No teacher and no reference score: refused before training
    with pytest.raises(SystemExit) as error:
        main(["collect", "--env", ENV_ID, "--quality", "medium-replay", "--id", "test/distance/mr-v0", "--quiet"])
    assert error.value.code == 2 and "--ref-max-score" in capsys.readouterr().err


class Interrupted(Exception):
    pass


class InterruptAt(BaseCallback):
    def __init__(self, step: int):
        super().__init__()
        self.step = step

    def _on_step(self) -> bool:
        if self.num_timesteps == self.step:
            raise Interrupted
        return True


def test_interrupted_run_resumes_from_its_checkpoint(tmp_path):
    """A run stopped at any moment goes on from its last checkpoint: no transition or evaluation lost or repeated."""
    folder = str(tmp_path / "checkpoints")
    settings = dict(
        ref_min_score=REF_MIN, ref_max_score=REF_MAX, target_fraction=0.9, max_steps=3000, seed=1, eval_freq=50,
        eval_episodes=2, train_kwargs=TRAIN_KWARGS, checkpoint_dir=folder, checkpoint_freq=50,
    )  # fmt: skip
    with pytest.raises(Interrupted):
        train_to_score(_env(), _env(), **settings, callback=InterruptAt(135))
    checkpoint = read_checkpoint(folder)
    # checkpoints fall on the first episode end from every 50 steps on (10-step episodes: at 50, then 100)
    assert checkpoint is not None and checkpoint["num_timesteps"] == 100
    assert [evaluation["timesteps"] for evaluation in checkpoint["evaluations"]] == [50.0, 100.0]
    with open(f"{checkpoint['path']}/episodes.pkl", "rb") as file:
        saved = pickle.load(file)
    assert sum(len(episode["rewards"]) for episode in saved) == 100
    assert checkpoint["settings"]["algorithm"] == "SAC"
    # the replay buffer of the checkpoint holds its filled rows only (CompactReplayBuffer), not SAC's 1M
    assert os.path.getsize(f"{checkpoint['path']}/replay_buffer.pkl") < 100_000

    # another seed is another run: refused, the checkpoint kept
    with pytest.raises(ValueError, match=r"other settings \(seed differ\).*remove the folder"):
        train_to_score(_env(), _env(), **{**settings, "seed": 2})

    run = train_to_score(_env(), _env(), **settings)
    assert run.reached and run.resumed_at == [100] and type(run.model) is SAC
    # one gradient step per environment step across the two parts: none lost or repeated at the resumption
    assert run.model._n_updates == run.model.num_timesteps - LEARNING_STARTS - 1
    # the time of the part before the interruption is carried over as the checkpoint recorded it, and the run's time
    # counts it too (times are bookkeeping here, never measured against a speed: issue #36)
    assert run.earlier_parts_s == checkpoint["wall_time_s"] and run.wall_time_s >= run.earlier_parts_s
    timesteps = [evaluation["timesteps"] for evaluation in run.evaluations]
    assert timesteps == [50.0 * (i + 1) for i in range(len(timesteps))]  # each evaluation once, none lost
    assert timesteps[-1] == run.model.num_timesteps > 135
    # the whole training in order: the checkpoint's episodes, then whole episodes from the resumption on
    assert sum(len(episode["rewards"]) for episode in run.episodes) == run.model.num_timesteps
    for before, after in zip(saved, run.episodes[: len(saved)], strict=True):
        np.testing.assert_array_equal(before["observations"], after["observations"])
        np.testing.assert_array_equal(before["actions"], after["actions"])
    assert all(len(episode["rewards"]) == LENGTH for episode in run.episodes[:-1])
    # training went on from the checkpoint's replay buffer: the resumed agent's buffer holds the first 100 steps too
    observations = np.concatenate([episode["observations"][:-1] for episode in saved])
    np.testing.assert_array_equal(run.model.replay_buffer.observations[:100, 0], observations)


def test_a_checkpoint_of_the_old_moorl_recipe_is_refused(tmp_path):
    """A checkpoint made before issue #37 (MOORL(meta_update=False)) cannot be resumed by SAC: the error names the fix."""
    folder = str(tmp_path / "checkpoints")
    old_settings = {
        "env_id": ENV_ID, "seed": 1, "target_score": 90.0, "ref_min_score": REF_MIN, "ref_max_score": REF_MAX,
        "eval_freq": 50, "eval_episodes": 2, "train_kwargs": {"policy": "MlpPolicy", "learning_starts": 10_000},
    }  # fmt: skip
    state = {"settings": old_settings, "wall_time_s": 12.5, "resumed_at": [], "evaluations": []}
    path = write_checkpoint(folder, 50, lambda path: None, state)
    settings = dict(
        ref_min_score=REF_MIN, ref_max_score=REF_MAX, target_fraction=0.9, max_steps=3000, seed=1, eval_freq=50,
        eval_episodes=2, train_kwargs={"learning_starts": 10_000}, checkpoint_dir=folder,
    )  # fmt: skip
    with pytest.raises(ValueError, match=r"old recipe, MOORL\(meta_update=False\).*Remove the folder .*checkpoints"):
        train_to_score(_env(), _env(), **settings)
    assert read_checkpoint(folder)["path"] == path  # kept: removing it is the user's choice


def test_collect_with_checkpoints_records_the_time_and_removes_them(tmp_path):
    folder = tmp_path / "checkpoints"
    arguments = ["collect", "--env", ENV_ID, "--policy", "random", "--ref-max-score", str(REF_MAX), "--quality"]
    arguments += ["medium-replay", "--id", "test/distance/mr-ckpt-v0", "--steps", "3000", "--target-fraction", "0.9"]
    arguments += ["--env-kwargs", json.dumps({"length": LENGTH}), "--train-kwargs", json.dumps(TRAIN_KWARGS)]
    arguments += ["--eval-freq", "50", "--eval-episodes", "2", "--ref-random-episodes", "20", "--quiet"]
    folder.mkdir()
    (folder / "notes.txt").write_text("the user's")  # a folder the user named may hold other files
    main([*arguments, "--checkpoint-dir", str(folder), "--checkpoint-freq", "50"])
    assert os.listdir(folder) == ["notes.txt"]  # the run is in the dataset now: its checkpoints are removed
    info = minari.load_dataset("test/distance/mr-ckpt-v0").storage.metadata[COLLECTION_METADATA_KEY]
    assert info["training"]["resumed_at"] == [] and info["training"]["earlier_parts_s"] == 0.0
    assert info["training"]["eval_seed"] == 0  # the seed StopAtScore evaluates with: the run's (--seed, default 0)
    # times are recorded, not asserted against a speed (issue #36): the training's is a part of the collection's
    assert isinstance(info["training"]["wall_time_s"], float) and 0 <= info["training"]["wall_time_s"]
    assert info["training"]["wall_time_s"] <= info["collection_time_s"]

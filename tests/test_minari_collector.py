"""
Datasets made by Minari's own ``DataCollector``, as the hosted ones are (issue #16, part 4): Dict observations with
infos, episodes cut at the goal without a reset, ``add_to_dataset`` checkpoints, ``minari.combine_datasets`` and an
evaluation environment spec. They load, align on every episode and train.

``DataCollector`` needs jax (``pip install "minari[create]"``): without it these tests are skipped.
"""

from typing import Any

import gymnasium as gym
import minari
import numpy as np
import pytest
from gymnasium import spaces

pytest.importorskip("jax", reason='minari.DataCollector needs jax: pip install "minari[create]"')

from minari import DataCollector, StepDataCallback

from sb3_moorl import MOORL
from sb3_moorl.datasets import get_reference_scores, summarize_dataset
from sb3_moorl.offline import OfflineBuffer

ENV_ID = "sb3_moorl_tests/MovingGoal-v0"


class MovingGoalEnv(gym.Env):
    """A point that moves toward a goal; at the goal (``info["success"]``) a new goal is drawn and the episode goes on."""

    observation_space = spaces.Dict(
        {
            "observation": spaces.Box(-2.0, 2.0, shape=(2,), dtype=np.float64),
            "desired_goal": spaces.Box(-2.0, 2.0, shape=(2,), dtype=np.float64),
        }
    )
    action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def __init__(self, radius: float = 0.25) -> None:
        self.radius = radius

    def _obs(self) -> dict[str, np.ndarray]:
        return {"observation": self.position.copy(), "desired_goal": self.goal.copy()}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        self.position = self.np_random.uniform(-1, 1, size=2)
        self.goal = self.np_random.uniform(-1, 1, size=2)
        return self._obs(), {"success": False}

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        self.position = np.clip(self.position + 0.3 * np.asarray(action, dtype=np.float64), -2, 2)
        distance = float(np.linalg.norm(self.position - self.goal))
        success = distance < self.radius
        observation = self._obs()
        if success:  # continuing task, as PointMaze's: the next goal, no reset
            self.goal = self.np_random.uniform(-1, 1, size=2)
        return observation, -distance, False, False, {"success": success}


gym.register(ENV_ID, entry_point=f"{__name__}:MovingGoalEnv", max_episode_steps=40)


class TruncateAtGoal(StepDataCallback):
    """Cut the episode at the goal, without resetting the environment (as Minari's pointmaze datasets)."""

    def __call__(self, env: gym.Env, **kwargs: Any) -> dict[str, Any]:
        step_data = super().__call__(env, **kwargs)
        # Importing rl_zoo3 (sb3_moorl.zoo does, and other tests of this process may have) patches gymnasium's
        # TimeLimit to add "TimeLimit.truncated" to the info of a truncated step: DataCollector then refuses the
        # episode's infos, whose keys differ from step to step. The data collected here must not depend on that.
        step_data["info"].pop("TimeLimit.truncated", None)
        if step_data["info"].get("success"):
            step_data["truncated"] = True
        return step_data


def _drive(collector: DataCollector, n_steps: int, seed: int) -> None:
    """A noisy proportional controller toward the goal; the collector's own episodes are cut at the goal."""
    rng = np.random.default_rng(seed)
    resets = 0
    observation, _ = collector.reset(seed=seed)
    for _ in range(n_steps):
        action = np.clip(2 * (observation["desired_goal"] - observation["observation"]) + 0.3 * rng.normal(size=2), -1, 1)
        observation, _, terminated, truncated, _ = collector.step(action.astype(np.float32))
        if terminated or truncated:  # the time limit: a real reset (seeded: Minari would draw a random seed)
            resets += 1
            observation, _ = collector.reset(seed=seed + 1000 * resets)


def _collect(dataset_id: str, seed: int, checkpoints: int = 2) -> minari.MinariDataset:
    collector = DataCollector(gym.make(ENV_ID), step_data_callback=TruncateAtGoal, record_infos=True)
    _drive(collector, 150, seed)
    dataset = collector.create_dataset(
        dataset_id,
        eval_env=gym.make(ENV_ID, radius=0.1).spec,  # an evaluation spec that differs from the collection's
        algorithm_name="noisy proportional controller",
        author="sb3_moorl tests",
        author_email="tests@example.org",
        code_permalink="tests/test_minari_collector.py",
        description="A DataCollector dataset: Dict observations, infos, episodes cut at the goal.",
        ref_min_score=-60.0,
        ref_max_score=-5.0,
    )
    for checkpoint in range(1, checkpoints):  # checkpoints, as long collections do
        _drive(collector, 100, seed + checkpoint)
        collector.add_to_dataset(dataset)
    collector.close()
    return minari.load_dataset(dataset_id)


def _assert_aligned(dataset: minari.MinariDataset, buffer: OfflineBuffer) -> None:
    """Every transition of every episode: observation t, next observation t + 1, action, reward."""
    start = 0
    for episode in dataset.iterate_episodes():
        length = len(episode.rewards)
        index = buffer.obs_index[start : start + length]
        for key in ("observation", "desired_goal"):
            np.testing.assert_allclose(buffer.observations[key][index].numpy(), episode.observations[key][:-1], rtol=1e-6)
            np.testing.assert_allclose(buffer.observations[key][index + 1].numpy(), episode.observations[key][1:], rtol=1e-6)
        np.testing.assert_allclose(buffer.actions[start : start + length].numpy(), episode.actions, rtol=1e-6)
        np.testing.assert_allclose(buffer.rewards[start : start + length, 0].numpy(), episode.rewards, rtol=1e-6)
        assert not buffer.dones[start : start + length].any()  # cut at the goal or at the time limit: truncations
        start += length
    assert start == buffer.size == dataset.total_steps


def test_collector_dataset_loads_aligns_and_trains():
    dataset = _collect("test/movinggoal/collector-v0", seed=0)
    assert dataset.total_steps == 250  # 150 + one checkpoint of 100
    episodes = list(dataset.iterate_episodes())
    # Cut at the goal without a reset: the next episode starts where the last one ended
    at_goal = [i for i, episode in enumerate(episodes[:-1]) if episode.infos["success"][-1]]
    assert at_goal, "the controller reached no goal: the test data does not exercise cut episodes"
    for i in at_goal:
        assert episodes[i].truncations[-1] and not episodes[i].terminations.any()
        for key in ("observation", "desired_goal"):
            np.testing.assert_array_equal(episodes[i + 1].observations[key][0], episodes[i].observations[key][-1])
    # Infos: one entry per observation
    assert all(len(episode.infos["success"]) == len(episode.rewards) + 1 for episode in episodes)

    env = dataset.recover_environment()
    buffer = OfflineBuffer.from_minari(dataset, env.observation_space, env.action_space)
    _assert_aligned(dataset, buffer)
    assert get_reference_scores(dataset) == (-60.0, -5.0)
    summary = summarize_dataset(dataset)
    assert summary.n_steps == 250 and summary.normalized_score is not None and summary.success_rate is not None
    assert dataset.recover_environment(eval_env=True).unwrapped.radius == 0.1

    model = MOORL("MultiInputPolicy", None, offline_dataset=dataset.id, learning_starts=20, batch_size=16, seed=0)
    # the task the reference scores are for, as RL Zoo's command line picks it: the evaluation spec
    assert model.env is not None and model.env.envs[0].unwrapped.radius == 0.1  # type: ignore[attr-defined]
    model.learn(40)
    assert model.offline_buffer is not None and model.offline_buffer.size == 250
    assert model.num_timesteps == 40


def test_combined_collector_datasets():
    first = _collect("test/movinggoal/a-v0", seed=0, checkpoints=1)
    second = _collect("test/movinggoal/b-v0", seed=10, checkpoints=1)
    combined = minari.combine_datasets([first, second], "test/movinggoal/combined-v0")
    assert combined.total_steps == first.total_steps + second.total_steps == 300
    assert combined.total_episodes == first.total_episodes + second.total_episodes
    env = combined.recover_environment()
    buffer = OfflineBuffer.from_minari(combined, env.observation_space, env.action_space)
    _assert_aligned(combined, buffer)
    model = MOORL("MultiInputPolicy", env, offline_dataset=combined.id, learning_starts=20, batch_size=16, seed=0)
    model.learn(30)
    assert model.offline_buffer is not None and model.offline_buffer.size == 300

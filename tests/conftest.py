"""Shared test fixtures: tiny environments and tiny Minari datasets written with Minari's own writer."""

import os

# The suite runs on the CPU, as CI does: its bit-identical checks (resumed runs, seeds) assume one deterministic device.
# CUDA starts lazily, so this holds for the tests and the processes they start; set CUDA_VISIBLE_DEVICES to use a GPU.
os.environ.setdefault("CUDA_VISIBLE_DEVICES", "")

from collections.abc import Callable, Iterator
from typing import Any

import gymnasium as gym
import minari
import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_moorl.datasets import write_dataset

th.set_num_threads(1)


class CounterEnv(gym.Env):
    """Observations encode (episode, t); actions are 1-d in [-2, 2] (not [-1, 1], to test rescaling)."""

    observation_space = spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float32)
    action_space = spaces.Box(-2.0, 2.0, shape=(1,), dtype=np.float32)

    def __init__(self, max_steps: int = 20) -> None:
        self.max_steps = max_steps
        self.episode = -1
        self.t = 0

    def _obs(self) -> np.ndarray:
        return np.array([self.episode, self.t], dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.episode += 1
        self.t = 0
        return self._obs(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.t += 1
        reward = -float(np.square(action - 1.0).sum())  # best action: 1.0
        return self._obs(), reward, False, self.t >= self.max_steps, {}


class GoalEnv(gym.Env):
    """Dict observations, as the maze datasets: move a point towards a goal."""

    observation_space = spaces.Dict(
        {
            "observation": spaces.Box(-5.0, 5.0, shape=(2,), dtype=np.float64),
            "desired_goal": spaces.Box(-5.0, 5.0, shape=(2,), dtype=np.float64),
        }
    )
    action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        self.pos = self.np_random.uniform(-1, 1, size=2)
        self.goal = self.np_random.uniform(-1, 1, size=2)
        self.t = 0
        return self._obs(), {}

    def _obs(self) -> dict[str, np.ndarray]:
        return {"observation": self.pos.copy(), "desired_goal": self.goal.copy()}

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        self.pos = np.clip(self.pos + 0.1 * action, -5, 5)
        self.t += 1
        distance = float(np.linalg.norm(self.pos - self.goal))
        return self._obs(), -distance, distance < 0.1, self.t >= 30, {"is_success": distance < 0.1}


class ImageEnv(gym.Env):
    """Channel-last uint8 images (36 x 36, NatureCNN's smallest input); SB3 transposes them to channel-first."""

    observation_space = spaces.Box(0, 255, shape=(36, 36, 3), dtype=np.uint8)
    action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def _obs(self) -> np.ndarray:
        image = np.zeros((36, 36, 3), dtype=np.uint8)
        image[..., 0] = self.t  # red channel holds t
        image[..., 2] = 7  # blue channel is constant
        return image

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.t += 1
        return self._obs(), float(action[0]), False, self.t >= 10, {}


class ActionRewardEnv(gym.Env):
    """
    Cheap episodes of ``length`` steps whose reward depends on the action alone (the observation is the time, t / length).
    The teacher's action is 1 (``push_right``). ``reward`` names the reward of an action a in [-1, 1]:

    - ``"sign"``: 1 if a > 0. Gaussian noise reaches 1/3 of the teacher's score only beyond sigma 2 (widened range);
    - ``"edge"``: 1 if abs(a) > 0.9. Gaussian noise, whatever its sigma, keeps more than half of the steps rewarded
      (normalised score above 50); uniform random actions bring the score down to 0;
    - ``"distance"``: -(a - 0.6)^2, for training: the best action is 0.6.
    """

    observation_space = spaces.Box(0.0, 1.0, shape=(1,), dtype=np.float32)
    action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def __init__(self, reward: str = "sign", length: int = 50) -> None:
        if reward not in ("sign", "edge", "distance"):
            raise ValueError(f"Unknown reward {reward!r}")
        self.reward = reward
        self.length = length
        self.t = 0

    def _obs(self) -> np.ndarray:
        return np.array([self.t / self.length], dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.t += 1
        a = float(np.asarray(action).reshape(-1)[0])
        if self.reward == "sign":
            reward = float(a > 0)
        elif self.reward == "edge":
            reward = float(abs(a) > 0.9)
        else:
            reward = -((a - 0.6) ** 2)
        return self._obs(), reward, False, self.t >= self.length, {}


def push_right(observation: np.ndarray) -> np.ndarray:
    """The teacher of ``ActionRewardEnv``: action 1."""
    return np.ones(1, dtype=np.float32)


# Registered ids, for the collector (it makes its environments with gym.make)
for _reward in ("sign", "edge", "distance"):
    gym.register(
        f"sb3_moorl_tests/Action{_reward.capitalize()}-v0", entry_point="conftest:ActionRewardEnv", kwargs={"reward": _reward}
    )


def rollout_episodes(env: gym.Env, n_episodes: int, seed: int = 0) -> list[dict[str, Any]]:
    """Episodes of a uniform random policy as dicts of numpy arrays (observations: T + 1 of them)."""
    env.action_space.seed(seed)
    episodes = []
    for episode in range(n_episodes):
        obs, _ = env.reset(seed=seed + episode)
        observations, actions, rewards, terminations, truncations = [obs], [], [], [], []
        while True:
            action = env.action_space.sample()
            obs, reward, terminated, truncated, _ = env.step(action)
            observations.append(obs)
            actions.append(action)
            rewards.append(reward)
            terminations.append(terminated)
            truncations.append(truncated)
            if terminated or truncated:
                break
        if isinstance(observations[0], dict):
            stacked: Any = {key: np.stack([o[key] for o in observations]) for key in observations[0]}
        else:
            stacked = np.stack(observations)
        episodes.append(
            {
                "observations": stacked,
                "actions": np.stack(actions),
                "rewards": np.array(rewards),
                "terminations": np.array(terminations),
                "truncations": np.array(truncations),
            }
        )
    return episodes


def write_episodes(
    dataset_id: str,
    episodes: list[dict[str, Any]],
    observation_space: spaces.Space,
    action_space: spaces.Space,
    env: gym.Env | str | None = None,
) -> minari.MinariDataset:
    """Write episodes with the project's writer, i.e. Minari's (no JPEG for images: tests compare exact values)."""
    return write_dataset(
        dataset_id,
        episodes,
        env,
        observation_space=observation_space,
        action_space=action_space,
        jpeg_encoding=False,
    )


@pytest.fixture(autouse=True)
def minari_store(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    """Every test gets its own Minari store: tests never touch ~/.minari."""
    path = str(tmp_path_factory.mktemp("minari"))
    monkeypatch.setenv("MINARI_DATASETS_PATH", path)
    yield path


@pytest.fixture
def make_dataset() -> Callable[..., minari.MinariDataset]:
    return write_episodes


@pytest.fixture
def pendulum_dataset() -> minari.MinariDataset:
    """A small random-policy Pendulum-v1 dataset that can recover its environment."""
    env = gym.make("Pendulum-v1")
    episodes = rollout_episodes(env, n_episodes=3)
    return write_episodes("test/pendulum/random-v0", episodes, env.observation_space, env.action_space, env="Pendulum-v1")


@pytest.fixture
def counter_episodes() -> list[dict[str, Any]]:
    """Episodes whose observations encode (episode, t): lengths differ, some end terminated, some truncated."""
    episodes = []
    for episode, (length, terminated) in enumerate([(5, True), (3, False), (1, True), (7, False), (4, True)]):
        t = np.arange(length + 1, dtype=np.float32)
        terminations = np.zeros(length, dtype=bool)
        truncations = np.zeros(length, dtype=bool)
        (terminations if terminated else truncations)[-1] = True
        episodes.append(
            {
                "observations": np.stack([np.full_like(t, episode), t], axis=1),
                # actions in the env's bounds [-2, 2], encoding t
                "actions": (t[:-1, None] / 10.0 - 2.0).astype(np.float32),
                "rewards": episode * 1000.0 + t[:-1],
                "terminations": terminations,
                "truncations": truncations,
            }
        )
    return episodes


def dataset_path(dataset_id: str) -> str:
    return os.path.join(os.environ["MINARI_DATASETS_PATH"], dataset_id)

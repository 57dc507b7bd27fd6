"""Data-collecting policies ("teachers"): uniform random, SB3 models, functions, and noisy versions of them."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm


class Teacher:
    """
    A data-collecting policy: one observation in, one action out.

    Subclasses implement ``__call__``; ``reset`` is called at the start of every episode and ``seed`` once
    before collecting.
    """

    name = "teacher"

    def seed(self, seed: int | None) -> None:
        """
        :param seed: Seed of the policy's own randomness
        """

    def reset(self, env: gym.Env) -> None:
        """
        :param env: The environment, just reset
        """

    def __call__(self, observation: Any) -> np.ndarray:
        raise NotImplementedError

    def describe(self) -> dict[str, Any]:
        """:return: JSON-serialisable description, stored in the dataset metadata"""
        return {"name": self.name}


class RandomTeacher(Teacher):
    """
    Uniform random actions (``action_space.sample()``).

    :param action_space: Action space to sample from
    """

    name = "random"

    def __init__(self, action_space: gym.Space):
        self.action_space = action_space

    def seed(self, seed: int | None) -> None:
        self.action_space.seed(seed)

    def __call__(self, observation: Any) -> np.ndarray:
        return np.asarray(self.action_space.sample())


class SB3Teacher(Teacher):
    """
    An SB3 model's ``predict``.

    :param model: The SB3 model
    :param deterministic: Deterministic actions (mode of the policy)
    :param path: Where the model was loaded from (metadata only)
    """

    def __init__(self, model: BaseAlgorithm, deterministic: bool = True, path: str | None = None):
        self.model = model
        self.deterministic = deterministic
        self.path = path
        self.name = type(model).__name__

    def seed(self, seed: int | None) -> None:
        if seed is not None:
            self.model.set_random_seed(seed)

    def __call__(self, observation: Any) -> np.ndarray:
        action, _ = self.model.predict(observation, deterministic=self.deterministic)
        return action

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "path": self.path, "deterministic": self.deterministic}


class CallableTeacher(Teacher):
    """
    Wrap a plain function ``observation -> action``.

    :param function: The policy function
    :param name: Name in the metadata
    """

    def __init__(self, function: Callable[[Any], Any], name: str = "callable"):
        self.function = function
        self.name = name

    def __call__(self, observation: Any) -> np.ndarray:
        return np.asarray(self.function(observation))


class NoisyTeacher(Teacher):
    """
    A teacher with exploration noise, for "medium" data: clipped Gaussian action noise and/or random actions.

    :param base: The teacher to perturb
    :param action_space: Box action space
    :param noise_sigma: Standard deviation of the Gaussian noise, in units of half the action range
        (so absolute for actions in [-1, 1]); the noisy action is clipped to the bounds
    :param random_prob: Probability of replacing the action by a uniform random one (epsilon)
    """

    def __init__(self, base: Teacher, action_space: gym.Space, noise_sigma: float = 0.0, random_prob: float = 0.0):
        if not isinstance(action_space, gym.spaces.Box):
            raise ValueError(f"Action noise needs a Box action space, got {action_space}")
        if noise_sigma < 0 or not 0 <= random_prob <= 1:
            raise ValueError(f"Invalid noise: sigma={noise_sigma} (>= 0), random_prob={random_prob} (in [0, 1])")
        self.base = base
        self.low = action_space.low.astype(np.float64)
        self.high = action_space.high.astype(np.float64)
        self.dtype = action_space.dtype
        self.scale = (self.high - self.low) / 2.0
        self.noise_sigma = float(noise_sigma)
        self.random_prob = float(random_prob)
        self.rng = np.random.default_rng()
        self.name = f"noisy {base.name}"

    def seed(self, seed: int | None) -> None:
        base_seed, noise_seed = np.random.SeedSequence(seed).spawn(2)
        self.base.seed(int(base_seed.generate_state(1)[0]))
        self.rng = np.random.default_rng(noise_seed)

    def reset(self, env: gym.Env) -> None:
        self.base.reset(env)

    def __call__(self, observation: Any) -> np.ndarray:
        # The base policy runs at every step (it may hold state, e.g. the maze controller's waypoints)
        action = np.asarray(self.base(observation), dtype=np.float64)
        if self.random_prob > 0 and self.rng.random() < self.random_prob:
            action = self.rng.uniform(self.low, self.high)
        elif self.noise_sigma > 0:
            noise = self.noise_sigma * self.scale * self.rng.standard_normal(action.shape)
            action = np.clip(action + noise, self.low, self.high)
        return action.astype(self.dtype)

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "base": self.base.describe(),
            "noise_sigma": self.noise_sigma,
            "random_prob": self.random_prob,
        }

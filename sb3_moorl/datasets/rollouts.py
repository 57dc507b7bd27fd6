"""Running a teacher in an environment and recording its episodes as dicts of numpy arrays."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from sb3_moorl.datasets.teachers import Teacher
from sb3_moorl.offline.buffer import actions_outside_bounds


def _stack(observations: list[Any]) -> Any:
    """Per-step observations as ``write_dataset`` takes them: Dict and Tuple observations (nested too) per part."""
    if isinstance(observations[0], dict):
        return {key: _stack([obs[key] for obs in observations]) for key in observations[0]}
    if isinstance(observations[0], tuple):
        return tuple(_stack([obs[index] for obs in observations]) for index in range(len(observations[0])))
    return np.stack(observations)


class EpisodeBuilder:
    """
    One episode being recorded, step by step; ``finish`` gives it in the input format of ``write_dataset``.

    ``infos["success"]`` (one entry per observation) is recorded when the reset's info has ``success``
    (PointMaze, AntMaze).

    :param observation: The observation of the reset
    :param info: The info of the reset
    :param seed: The seed of the reset (None: not seeded)
    """

    def __init__(self, observation: Any, info: dict[str, Any], seed: int | None = None):
        self.observations = [observation]
        self.actions: list[Any] = []
        self.rewards: list[float] = []
        self.terminations: list[bool] = []
        self.truncations: list[bool] = []
        self.successes = [bool(info["success"])] if "success" in info else None
        self.seed = seed

    def __len__(self) -> int:
        return len(self.actions)

    def add(
        self, action: Any, observation: Any, reward: float, terminated: bool, truncated: bool, info: dict[str, Any]
    ) -> None:
        """
        Record one transition.

        :param action: The action taken
        :param observation: The observation it led to
        :param reward: Its reward
        :param terminated: Whether the episode terminated
        :param truncated: Whether the episode was truncated
        :param info: The step's info
        """
        self.observations.append(observation)
        self.actions.append(action)
        self.rewards.append(float(reward))
        self.terminations.append(bool(terminated))
        self.truncations.append(bool(truncated))
        if self.successes is not None:
            self.successes.append(bool(info.get("success", False)))

    def finish(self, cut: bool = False) -> dict[str, Any]:
        """
        :param cut: The episode was cut short by a step budget: its last transition is marked as truncated,
            and the episode gets ``"cut": True``
        :return: The episode: ``observations`` (T + 1), ``actions``, ``rewards``, ``terminations``, ``truncations``
            (T each), ``seed``, ``cut`` and, when recorded, ``infos``
        """
        truncations = np.asarray(self.truncations)
        if cut:
            truncations[-1] = True
        episode: dict[str, Any] = {
            "observations": _stack(self.observations),
            "actions": np.stack(self.actions),
            "rewards": np.asarray(self.rewards),
            "terminations": np.asarray(self.terminations),
            "truncations": truncations,
            "seed": self.seed,
            "cut": cut,
        }
        if self.successes is not None:
            episode["infos"] = {"success": np.asarray(self.successes)}
        return episode


def _new_seed(rng: np.random.Generator) -> int:
    return int(rng.integers(2**31 - 1))


def _check_action(teacher: Teacher, action: Any, low: np.ndarray, high: np.ndarray) -> None:
    """Fail at the first action the dataset writer (and training) would refuse, not after the whole collection."""
    values = np.asarray(action, dtype=np.float64)
    if not np.all(np.isfinite(values)) or actions_outside_bounds(values, low, high).any():
        raise ValueError(
            f"Teacher {teacher.name!r} gave the action {values} outside the action space's bounds [{low}, {high}], "
            "which datasets and training refuse: clip its actions (np.clip(action, low, high)) in the policy."
        )


def rollout(
    env: gym.Env,
    teacher: Teacher,
    *,
    n_steps: int | None = None,
    n_episodes: int | None = None,
    seed: int | None = None,
    progress: bool = False,
    desc: str | None = None,
) -> list[dict[str, Any]]:
    """
    Run a teacher and record its episodes as dicts of numpy arrays (the input format of ``write_dataset``).

    Each episode's reset uses a seed drawn from a generator seeded with ``seed``; the teacher is seeded too.
    When the step budget ends an episode early, its last transition is marked as truncated
    and the episode gets ``"cut": True``.

    :param env: The environment
    :param teacher: The data-collecting policy
    :param n_steps: Number of transitions to collect (exactly)
    :param n_episodes: Number of whole episodes to collect (when ``n_steps`` is None)
    :param seed: Seed of the resets and of the teacher
    :param progress: Show a tqdm progress bar
    :param desc: Progress bar label
    :return: The episodes
    """
    if (n_steps is None) == (n_episodes is None):
        raise ValueError("Give exactly one of n_steps and n_episodes")
    reset_seq, teacher_seq = np.random.SeedSequence(seed).spawn(2)
    reset_rng = np.random.default_rng(reset_seq)
    teacher.seed(int(teacher_seq.generate_state(1)[0]))
    episodes: list[dict[str, Any]] = []
    total = 0
    unit = "step" if n_steps is not None else "episode"
    bar = tqdm(total=n_steps if n_steps is not None else n_episodes, desc=desc, disable=not progress, unit=unit)
    returns: list[float] = []
    space = env.action_space
    bounds = (space.low, space.high) if isinstance(space, gym.spaces.Box) else None
    while (n_steps is not None and total < n_steps) or (n_episodes is not None and len(episodes) < n_episodes):
        episode_seed = _new_seed(reset_rng)
        obs, info = env.reset(seed=episode_seed)
        teacher.reset(env)
        episode = EpisodeBuilder(obs, info, episode_seed)
        cut = False
        while True:
            action = teacher(obs)
            if bounds is not None:
                _check_action(teacher, action, *bounds)
            obs, reward, terminated, truncated, info = env.step(action)
            episode.add(action, obs, float(reward), terminated, truncated, info)
            total += 1
            if n_steps is not None:
                bar.update(1)
                if total >= n_steps and not (terminated or truncated):
                    cut = True
                    break
            if terminated or truncated:
                break
        episodes.append(episode.finish(cut=cut))
        returns.append(float(np.sum(episode.rewards)))
        if n_episodes is not None:
            bar.update(1)
        bar.set_postfix(episodes=len(episodes), mean_return=f"{np.mean(returns):.1f}", refresh=False)
    bar.close()
    return episodes


def episode_returns(episodes: Sequence[dict[str, Any]], include_cut: bool = False) -> np.ndarray:
    """
    :param episodes: Episodes from ``rollout``
    :param include_cut: Also count the episodes cut short by the step budget
    :return: The undiscounted return of each episode
    """
    kept = [episode for episode in episodes if include_cut or not episode.get("cut", False)] or list(episodes)
    return np.array([float(np.sum(episode["rewards"])) for episode in kept])


def evaluate_teacher(env: gym.Env, teacher: Teacher, n_episodes: int, seed: int | None = None) -> np.ndarray:
    """
    :param env: The environment
    :param teacher: The policy
    :param n_episodes: Number of episodes
    :param seed: Seed of the resets and of the teacher
    :return: The return of each episode
    """
    return episode_returns(rollout(env, teacher, n_episodes=n_episodes, seed=seed))

"""
medium-replay data (D4RL's fifth quality): the replay buffer of an agent trained until it reaches the medium level.

The agent is the project's own class in its SAC setting: ``MOORL(..., offline_dataset=None, meta_update=False)``,
the benchmarks' ``sac`` method. Every ``eval_freq`` steps its deterministic policy is evaluated; training stops at
the first evaluation whose normalised score reaches the target (D4RL medium: 1/3 of the expert's). A wrapper
around the training environment records every transition the agent made, in order, random warm-up steps included.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_moorl.datasets.rollouts import EpisodeBuilder, evaluate_teacher
from sb3_moorl.datasets.scoring import normalized_score
from sb3_moorl.datasets.teachers import CallableTeacher

if TYPE_CHECKING:
    from sb3_moorl import MOORL

# MOORL's arguments for medium-replay, on top of its defaults (K = 4 SAC steps per environment step, batch 256,
# lr 3e-4, 2 x 256 networks, as the benchmarks' `sac` method): zoo_hyperparams/moorl.yml's uniform random actions
# for the first 10K steps (RL Zoo's SAC MuJoCo value; the benchmarks' cells start learning after 100)
DEFAULT_TRAIN_KWARGS: dict[str, Any] = {"learning_starts": 10_000}


class TargetNotReachedError(ValueError):
    """Raised when the agent of a medium-replay dataset does not reach the target score within its step budget."""


class TransitionRecorder(gym.Wrapper):
    """
    Record every transition of the wrapped environment, in order, as episodes (the input format of ``write_dataset``).

    :param env: The environment
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.finished: list[dict[str, Any]] = []
        self._episode: EpisodeBuilder | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        if self._episode is not None and len(self._episode) > 0:
            self.finished.append(self._episode.finish(cut=True))  # reset before the episode's end
        observation, info = self.env.reset(seed=seed, options=options)
        self._episode = EpisodeBuilder(_copy(observation), info, seed)
        return observation, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        if self._episode is None:
            raise gym.error.ResetNeeded("Call reset() before step()")
        observation, reward, terminated, truncated, info = self.env.step(action)
        self._episode.add(np.array(action), _copy(observation), float(reward), terminated, truncated, info)
        if terminated or truncated:
            self.finished.append(self._episode.finish())
            self._episode = None
        return observation, reward, terminated, truncated, info

    @property
    def n_steps(self) -> int:
        """:return: The number of transitions recorded"""
        return sum(len(episode["rewards"]) for episode in self.finished) + (len(self._episode or ()))

    def episodes(self) -> list[dict[str, Any]]:
        """:return: The recorded episodes, in order; an unfinished last one is cut (its last step marked truncated)"""
        if self._episode is not None and len(self._episode) > 0:
            return [*self.finished, self._episode.finish(cut=True)]
        return list(self.finished)


def _copy(observation: Any) -> Any:
    if isinstance(observation, dict):
        return {key: np.array(value) for key, value in observation.items()}
    return np.array(observation)


class StopAtScore(BaseCallback):
    """
    Evaluate the deterministic policy every ``eval_freq`` steps and stop training once its normalised score
    reaches ``target_score``.

    :param eval_env: The evaluation environment (not the training one: its transitions are not recorded)
    :param ref_min_score: Mean return of a random policy
    :param ref_max_score: Mean return of the expert
    :param target_score: Normalised score (x100) to reach
    :param eval_freq: Evaluate every this many environment steps
    :param n_eval_episodes: Episodes per evaluation
    :param seed: Seed of the evaluations (the same at every evaluation)
    :param verbose: 1: print each evaluation
    """

    def __init__(
        self,
        eval_env: gym.Env,
        ref_min_score: float,
        ref_max_score: float,
        target_score: float,
        eval_freq: int,
        n_eval_episodes: int,
        seed: int | None = None,
        verbose: int = 0,
    ):
        super().__init__(verbose)
        self.eval_env = eval_env
        self.ref_min_score = ref_min_score
        self.ref_max_score = ref_max_score
        self.target_score = target_score
        self.eval_freq = eval_freq
        self.n_eval_episodes = n_eval_episodes
        self.eval_seed = seed
        self.evaluations: list[dict[str, float]] = []

    @property
    def reached(self) -> bool:
        """:return: Whether the last evaluation reached the target"""
        return bool(self.evaluations) and self.evaluations[-1]["normalized_score"] >= self.target_score

    def evaluate(self) -> None:
        """Evaluate the policy now and record it."""
        model = self.model

        def policy(observation: Any) -> np.ndarray:
            return model.predict(observation, deterministic=True)[0]

        # A plain function: seeding an SB3Teacher would reseed the model and its training environment
        returns = evaluate_teacher(self.eval_env, CallableTeacher(policy, "agent"), self.n_eval_episodes, self.eval_seed)
        mean_return = float(np.mean(returns))
        score = float(normalized_score(mean_return, self.ref_min_score, self.ref_max_score))
        self.evaluations.append(
            {"timesteps": float(self.num_timesteps), "mean_return": mean_return, "normalized_score": score}
        )
        if self.verbose >= 1:
            print(
                f"  step {self.num_timesteps}: mean return {mean_return:.1f}, normalised score {score:.1f} "
                f"(target {self.target_score:.1f})"
            )

    def _on_step(self) -> bool:
        if self.num_timesteps % self.eval_freq != 0:
            return True
        self.evaluate()
        return not self.reached


@dataclass
class ReplayRun:
    """
    A training run recorded for a medium-replay dataset.

    :param model: The trained agent
    :param episodes: Every transition of its training, in order, as episodes
    :param evaluations: Its evaluations: ``timesteps``, ``mean_return``, ``normalized_score``
    :param target_score: The normalised score (x100) it trained to
    :param reached: Whether an evaluation reached it (training stopped there)
    :param train_kwargs: The arguments of ``MOORL`` (on top of its defaults), as stored in the metadata
    """

    model: MOORL
    episodes: list[dict[str, Any]]
    evaluations: list[dict[str, float]]
    target_score: float
    reached: bool
    train_kwargs: dict[str, Any] = field(default_factory=dict)

    def best(self) -> dict[str, float]:
        """:return: The best evaluation"""
        return max(self.evaluations, key=lambda evaluation: evaluation["normalized_score"])


def train_to_score(
    env: gym.Env,
    eval_env: gym.Env,
    *,
    ref_min_score: float,
    ref_max_score: float,
    target_fraction: float,
    max_steps: int,
    seed: int = 0,
    eval_freq: int = 5000,
    eval_episodes: int = 5,
    train_kwargs: dict[str, Any] | None = None,
    progress: bool = False,
    verbose: int = 0,
) -> ReplayRun:
    """
    Train ``MOORL(meta_update=False)`` online, without a dataset, until an evaluation reaches the target score or
    ``max_steps`` are spent, and record every transition of the training.

    :param env: The training environment (wrapped here in a ``TransitionRecorder``)
    :param eval_env: The evaluation environment
    :param ref_min_score: Mean return of a random policy
    :param ref_max_score: Mean return of the expert
    :param target_fraction: Normalised score to reach, as a fraction of the expert's (D4RL medium: about 1/3)
    :param max_steps: Most environment steps of training
    :param seed: Seed of the agent and its environment
    :param eval_freq: Evaluate every this many steps
    :param eval_episodes: Episodes per evaluation
    :param train_kwargs: Arguments of ``MOORL``, on top of ``DEFAULT_TRAIN_KWARGS`` (``policy`` picks the policy,
        default ``MlpPolicy``, ``MultiInputPolicy`` for Dict observations). ``offline_dataset`` and
        ``meta_update`` are fixed
    :param progress: Show SB3's progress bar
    :param verbose: 1: print each evaluation
    :return: The run: model, episodes, evaluations, whether the target was reached
    """
    from sb3_moorl import MOORL

    kwargs = {**DEFAULT_TRAIN_KWARGS, **(train_kwargs or {})}
    fixed = {"offline_dataset", "meta_update", "env", "seed"} & set(kwargs)
    if fixed:
        raise ValueError(f"train_kwargs must not set {sorted(fixed)}: medium-replay trains MOORL(meta_update=False) online")
    if max_steps < 1 or eval_freq < 1 or eval_episodes < 1:
        raise ValueError(
            f"max_steps, eval_freq and eval_episodes must be positive, got {max_steps}, {eval_freq}, {eval_episodes}"
        )
    default_policy = "MultiInputPolicy" if isinstance(env.observation_space, gym.spaces.Dict) else "MlpPolicy"
    policy = kwargs.pop("policy", default_policy)
    recorder = TransitionRecorder(env)
    model = MOORL(policy, recorder, offline_dataset=None, meta_update=False, seed=seed, **kwargs)
    callback = StopAtScore(
        eval_env, ref_min_score, ref_max_score, 100.0 * target_fraction, eval_freq, eval_episodes, seed=seed, verbose=verbose
    )
    model.learn(max_steps, callback=callback, progress_bar=progress)
    if not callback.reached and (not callback.evaluations or callback.evaluations[-1]["timesteps"] < model.num_timesteps):
        callback.evaluate()  # the policy at the end of the budget
    stored = json.loads(json.dumps({"policy": policy, **kwargs}, default=str))
    return ReplayRun(model, recorder.episodes(), callback.evaluations, callback.target_score, callback.reached, stored)

"""
medium-replay data (D4RL's fifth quality): the replay buffer of an agent trained until it reaches the medium level.

The agent is the project's own class in its SAC setting: ``MOORL(..., offline_dataset=None, meta_update=False)``,
the benchmarks' ``sac`` method. Every ``eval_freq`` steps its deterministic policy is evaluated; training stops at
the first evaluation whose normalised score reaches the target (D4RL medium: 1/3 of the expert's). A wrapper
around the training environment records every transition the agent made, in order, random warm-up steps included.

Such a run takes hours on a CPU (D4RL's agents took 202K to 402K steps), so with a checkpoint folder it saves itself
at the first episode boundary after every ``checkpoint_freq`` steps (the model, its replay buffer, the recorded
episodes and the evaluations) and resumes from there when started again with the same settings.
"""

from __future__ import annotations

import json
import os
import pickle
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_moorl.checkpoints import read_checkpoint, write_checkpoint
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
    def episode_length(self) -> int:
        """:return: The transitions of the episode in progress (0 between an episode's end and the next step)"""
        return len(self._episode or ())

    def restore(self, finished: list[dict[str, Any]]) -> None:
        """
        Go on with a recording from a checkpoint: its finished episodes come first.

        :param finished: The episodes recorded before the checkpoint (which falls between two episodes)
        """
        self.finished = [*finished, *self.finished]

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
        return {key: _copy(value) for key, value in observation.items()}
    if isinstance(observation, tuple):
        return tuple(_copy(value) for value in observation)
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
    :param wall_time_s: Seconds of training, every part of a resumed run included (unrounded: the metadata rounds)
    :param resumed_at: The steps at which the run resumed from a checkpoint
    :param earlier_parts_s: Seconds of training before the last resumption (in other processes)
    """

    model: MOORL
    episodes: list[dict[str, Any]]
    evaluations: list[dict[str, float]]
    target_score: float
    reached: bool
    train_kwargs: dict[str, Any] = field(default_factory=dict)
    wall_time_s: float = 0.0
    resumed_at: list[int] = field(default_factory=list)
    earlier_parts_s: float = 0.0

    def best(self) -> dict[str, float]:
        """:return: The best evaluation"""
        return max(self.evaluations, key=lambda evaluation: evaluation["normalized_score"])


class SaveAtEpisodeEnd(BaseCallback):
    """
    Checkpoint a medium-replay run at the first episode boundary after every ``checkpoint_freq`` steps, so that
    nothing of an episode is lost or cut when it resumes. It saves at the start of a rollout, when the previous
    step's transition is in the replay buffer and trained on.

    :param folder: The checkpoint folder
    :param checkpoint_freq: Environment steps between checkpoints
    :param recorder: The training environment's recorder
    :param stop: The evaluation callback (its evaluations are saved)
    :param state: What else the checkpoint records (settings, time, resumptions); ``wall_time_s`` is updated
    """

    def __init__(
        self, folder: str, checkpoint_freq: int, recorder: TransitionRecorder, stop: StopAtScore, state: dict[str, Any]
    ):
        super().__init__()
        self.folder = folder
        self.checkpoint_freq = checkpoint_freq
        self.recorder = recorder
        self.stop = stop
        self.state = state
        self.next_at = 0
        self.segment_start = time.perf_counter()

    def _on_training_start(self) -> None:
        self.next_at = (self.num_timesteps // self.checkpoint_freq + 1) * self.checkpoint_freq
        self.segment_start = time.perf_counter()

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        if self.num_timesteps < self.next_at or self.recorder.episode_length > 0:
            return
        model = self.model
        assert isinstance(model, OffPolicyAlgorithm)

        def save(path: str) -> None:
            model.save(os.path.join(path, "model.zip"))
            model.save_replay_buffer(os.path.join(path, "replay_buffer.pkl"))
            with open(os.path.join(path, "episodes.pkl"), "wb") as file:
                pickle.dump(self.recorder.finished, file)

        wall_time_s = self.state["wall_time_s"] + time.perf_counter() - self.segment_start
        write_checkpoint(
            self.folder,
            self.num_timesteps,
            save,
            {**self.state, "wall_time_s": wall_time_s, "evaluations": self.stop.evaluations},
        )
        self.next_at = (self.num_timesteps // self.checkpoint_freq + 1) * self.checkpoint_freq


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
    checkpoint_dir: str | None = None,
    checkpoint_freq: int = 50_000,
    callback: BaseCallback | None = None,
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
    :param checkpoint_dir: Folder of the run's checkpoints: saved at the first episode end after every
        ``checkpoint_freq`` steps, and resumed from when it holds one of a run with the same settings (a larger
        ``max_steps`` may continue a run that missed its target). None: no checkpoints
    :param checkpoint_freq: Environment steps between checkpoints
    :param callback: An extra SB3 callback (tests interrupt a run with one)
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
    stop = StopAtScore(
        eval_env, ref_min_score, ref_max_score, 100.0 * target_fraction, eval_freq, eval_episodes, seed=seed, verbose=verbose
    )
    stored = json.loads(json.dumps({"policy": policy, **kwargs}, default=str))
    env_id = env.spec.id if env.spec is not None else None
    settings = {
        "env_id": env_id, "seed": seed, "target_score": stop.target_score, "ref_min_score": ref_min_score,
        "ref_max_score": ref_max_score, "eval_freq": eval_freq, "eval_episodes": eval_episodes, "train_kwargs": stored,
    }  # fmt: skip
    checkpoint = read_checkpoint(checkpoint_dir) if checkpoint_dir else None
    earlier_parts_s, resumed_at = 0.0, []
    if checkpoint is None:
        model = MOORL(policy, recorder, offline_dataset=None, meta_update=False, seed=seed, **kwargs)
    else:
        if checkpoint["settings"] != settings:
            changed = sorted(key for key in settings if checkpoint["settings"].get(key) != settings[key])
            raise ValueError(
                f"The checkpoint in {checkpoint_dir} is of a medium-replay run with other settings ({', '.join(changed)} "
                "differ): resume it with its own settings, or remove the folder (or give another checkpoint folder) "
                "to start a new run."
            )
        model = MOORL.load(os.path.join(checkpoint["path"], "model.zip"), env=recorder)
        model.load_replay_buffer(os.path.join(checkpoint["path"], "replay_buffer.pkl"))
        with open(os.path.join(checkpoint["path"], "episodes.pkl"), "rb") as file:
            recorder.restore(pickle.load(file))
        stop.evaluations = checkpoint["evaluations"]
        earlier_parts_s, resumed_at = checkpoint["wall_time_s"], [*checkpoint["resumed_at"], model.num_timesteps]
        if verbose >= 1:
            print(f"  resumed from {checkpoint['path']} at step {model.num_timesteps}")
    callbacks: list[BaseCallback] = [stop]
    if checkpoint_dir:
        state = {"settings": settings, "wall_time_s": earlier_parts_s, "resumed_at": resumed_at}
        callbacks.append(SaveAtEpisodeEnd(checkpoint_dir, checkpoint_freq, recorder, stop, state))
    callbacks += [callback] if callback is not None else []
    segment_start = time.perf_counter()
    if model.num_timesteps < max_steps:
        model.learn(
            max_steps - model.num_timesteps,
            callback=CallbackList(callbacks),
            progress_bar=progress,
            reset_num_timesteps=checkpoint is None,
        )
    wall_time_s = earlier_parts_s + time.perf_counter() - segment_start
    if not stop.reached and (not stop.evaluations or stop.evaluations[-1]["timesteps"] < model.num_timesteps):
        stop.evaluate()  # the policy at the end of the budget
    return ReplayRun(
        model,
        recorder.episodes(),
        stop.evaluations,
        stop.target_score,
        stop.reached,
        stored,
        wall_time_s,
        resumed_at,
        earlier_parts_s,
    )

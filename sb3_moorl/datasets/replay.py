"""
medium-replay data (D4RL's fifth quality): the replay buffer of an agent trained until it reaches the medium level.

The agent is SB3's own ``SAC`` at its defaults (issue #37), as D4RL's medium-replay came from SAC with the same
hyperparameters: one gradient step per environment step, batch 256, learning rate 3e-4, 2 x 256 networks, automatic
entropy coefficient. (Before issue #37 it was this project's ``MOORL(meta_update=False)``, whose 4 gradient steps per
environment step reached the medium level after 45K to 120K steps, where D4RL's buffers hold 202K to 402K.)
Every ``eval_freq`` steps its deterministic policy is evaluated; training stops at the first evaluation whose
normalised score reaches the target (D4RL medium: 1/3 of the expert's). A wrapper around the training environment
records every transition the agent made, in order, random warm-up steps included.

Such a run takes hours on a CPU (D4RL's agents took 202K to 402K steps), so with a checkpoint folder it saves itself
at the first episode boundary after every ``checkpoint_freq`` steps (the model, its replay buffer, the recorded
episodes and the evaluations) and resumes from there when started again with the same settings.
"""

from __future__ import annotations

import copy
import inspect
import json
import os
import pickle
import time
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import stable_baselines3
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.save_util import save_to_pkl
from stable_baselines3.common.type_aliases import TrainFreq

from sb3_moorl.checkpoints import CompactReplayBuffer, read_checkpoint, write_checkpoint
from sb3_moorl.datasets.rollouts import EpisodeBuilder, evaluate_teacher
from sb3_moorl.datasets.scoring import normalized_score
from sb3_moorl.datasets.teachers import CallableTeacher

# SAC's arguments for medium-replay, on top of SB3's defaults: none. "SAC at its defaults" is SB3's (lr 3e-4,
# batch 256, buffer 1M, learning_starts 100, tau 0.005, gamma 0.99, train_freq 1, gradient_steps 1, ent_coef "auto",
# MlpPolicy 2 x 256), the hyperparameters of the SAC that made D4RL's medium-replay; `--train-kwargs` changes them
DEFAULT_TRAIN_KWARGS: dict[str, Any] = {}
# The learner's name in a checkpoint's settings: checkpoints without it are of the MOORL-based recipe (before #37)
ALGORITHM = "SAC"
# Arguments of SAC that medium-replay sets itself
FIXED_TRAIN_KWARGS = ("env", "seed", "_init_setup_model")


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
    :param train_kwargs: The arguments of ``SAC`` (on top of SB3's defaults), as stored in the metadata
    :param wall_time_s: Seconds of training, every part of a resumed run included (unrounded: the metadata rounds)
    :param resumed_at: The steps at which the run resumed from a checkpoint
    :param earlier_parts_s: Seconds of training before the last resumption (in other processes)
    :param hyperparameters: SAC's hyperparameters as the model holds them, defaults included (``sac_hyperparameters``)
    """

    model: SAC
    episodes: list[dict[str, Any]]
    evaluations: list[dict[str, float]]
    target_score: float
    reached: bool
    train_kwargs: dict[str, Any] = field(default_factory=dict)
    wall_time_s: float = 0.0
    resumed_at: list[int] = field(default_factory=list)
    earlier_parts_s: float = 0.0
    hyperparameters: dict[str, Any] = field(default_factory=dict)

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
        model, buffer = self.model, getattr(self.model, "replay_buffer", None)
        assert isinstance(model, SAC) and buffer is not None

        def save(path: str) -> None:
            model.save(os.path.join(path, "model.zip"))
            # Its filled rows only: SAC's own save_replay_buffer pickles the whole preallocated buffer (1M rows by
            # default); SAC's load_replay_buffer reads this one back at full size
            save_to_pkl(os.path.join(path, "replay_buffer.pkl"), CompactReplayBuffer(buffer))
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


def sac_hyperparameters(model: SAC) -> dict[str, Any]:
    """
    SAC's hyperparameters as a model holds them, SB3's defaults included: what "SAC at its defaults" meant for a run.

    :param model: The SAC model
    :return: JSON-serialisable values (a learning-rate schedule as its text), and the SB3 version
    """
    learning_rate, train_freq = model.learning_rate, model.train_freq
    assert isinstance(train_freq, TrainFreq)  # SB3 converts the argument at construction
    return {
        "learning_rate": learning_rate if isinstance(learning_rate, (int, float)) else str(learning_rate),
        "buffer_size": model.buffer_size,
        "learning_starts": model.learning_starts,
        "batch_size": model.batch_size,
        "tau": model.tau,
        "gamma": model.gamma,
        "train_freq": [train_freq.frequency, train_freq.unit.value],
        "gradient_steps": model.gradient_steps,
        "ent_coef": model.ent_coef if isinstance(model.ent_coef, str) else float(model.ent_coef),
        "target_update_interval": model.target_update_interval,
        "target_entropy": float(model.target_entropy),
        "net_arch": json.loads(json.dumps(model.policy.net_arch, default=str)),
        "stable_baselines3": stable_baselines3.__version__,
    }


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
    Train SB3's ``SAC`` online (at its defaults: one gradient step per environment step) until an evaluation reaches
    the target score or ``max_steps`` are spent, and record every transition of the training.

    :param env: The training environment (wrapped here in a ``TransitionRecorder``)
    :param eval_env: The evaluation environment
    :param ref_min_score: Mean return of a random policy
    :param ref_max_score: Mean return of the expert
    :param target_fraction: Normalised score to reach, as a fraction of the expert's (D4RL medium: about 1/3)
    :param max_steps: Most environment steps of training
    :param seed: Seed of the agent and its environment
    :param eval_freq: Evaluate every this many steps
    :param eval_episodes: Episodes per evaluation
    :param train_kwargs: Arguments of ``SAC``, on top of ``DEFAULT_TRAIN_KWARGS`` and SB3's defaults (``policy`` picks
        the policy, default ``MlpPolicy``, ``MultiInputPolicy`` for Dict observations). ``env`` and ``seed`` are fixed
    :param checkpoint_dir: Folder of the run's checkpoints: saved at the first episode end after every
        ``checkpoint_freq`` steps, and resumed from when it holds one of a run with the same settings (a larger
        ``max_steps`` may continue a run that missed its target). None: no checkpoints
    :param checkpoint_freq: Environment steps between checkpoints
    :param callback: An extra SB3 callback (tests interrupt a run with one)
    :param progress: Show SB3's progress bar
    :param verbose: 1: print each evaluation
    :return: The run: model, episodes, evaluations, whether the target was reached
    """
    kwargs = {**DEFAULT_TRAIN_KWARGS, **(train_kwargs or {})}
    fixed = set(FIXED_TRAIN_KWARGS) & set(kwargs)
    if fixed:
        raise ValueError(f"train_kwargs must not set {sorted(fixed)}: medium-replay sets the environment and seed of SAC")
    accepted = set(inspect.signature(SAC.__init__).parameters) - {"self"}
    unknown = sorted(set(kwargs) - accepted)
    if unknown:
        raise ValueError(
            f"train_kwargs {unknown} are not arguments of SB3's SAC, which medium-replay trains (issue #37: no longer "
            "MOORL, so MOORL's own arguments such as meta_update or inner_steps do not apply)"
        )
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
        "algorithm": ALGORITHM, "env_id": env_id, "seed": seed, "target_score": stop.target_score,
        "ref_min_score": ref_min_score, "ref_max_score": ref_max_score, "eval_freq": eval_freq,
        "eval_episodes": eval_episodes, "train_kwargs": stored,
    }  # fmt: skip
    checkpoint = read_checkpoint(checkpoint_dir) if checkpoint_dir else None
    earlier_parts_s, resumed_at = 0.0, []
    if checkpoint is None:
        model = SAC(policy, recorder, seed=seed, **copy.deepcopy(kwargs))  # SB3 adds to the policy_kwargs it is given
    else:
        found = checkpoint.get("settings", {})
        if found.get("algorithm") != ALGORITHM:
            raise ValueError(
                f"The checkpoint in {checkpoint_dir} is of a medium-replay run of the old recipe, "
                f"{found.get('algorithm', 'MOORL(meta_update=False)')} (before issue #37): medium-replay now trains SB3's "
                f"SAC, which cannot go on from it. Remove the folder {checkpoint_dir} (or give another checkpoint folder) "
                "to start the SAC run from step 0."
            )
        if found != settings:
            changed = sorted(key for key in settings if found.get(key) != settings[key])
            raise ValueError(
                f"The checkpoint in {checkpoint_dir} is of a medium-replay run with other settings ({', '.join(changed)} "
                "differ): resume it with its own settings, or remove the folder (or give another checkpoint folder) "
                "to start a new run."
            )
        # SAC.load seeds the random generators again from the run's seed; the environment starts a new episode
        model = SAC.load(os.path.join(checkpoint["path"], "model.zip"), env=recorder)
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
        sac_hyperparameters(model),
    )

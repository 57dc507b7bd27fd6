"""Evaluation callback that also reports the D4RL normalised score and the success rate."""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from numpy.typing import ArrayLike
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback
from stable_baselines3.common.vec_env import VecEnv

from sb3_moorl.datasets.envs import spec_differences
from sb3_moorl.datasets.scoring import check_reference_scores, get_reference_scores, normalized_score
from sb3_moorl.offline.loading import dataset_id_of, load_minari_dataset

if TYPE_CHECKING:
    import minari
    from gymnasium.envs.registration import EnvSpec

__all__ = ["NormalizedScoreEvalCallback", "get_reference_scores"]


def _task_mismatch(dataset: minari.MinariDataset, eval_env: VecEnv) -> str | None:
    """
    :return: How the evaluation environment differs from the task of a dataset's scores (its evaluation
        environment's, else its own), None where it does not or a spec is missing
    """
    # Minari keeps the evaluation environment's spec apart (parsed, old gymnasium layouts included), as the zoo reads it
    task: EnvSpec | None = getattr(dataset, "_eval_env_spec", None) or dataset.env_spec
    try:
        spec = eval_env.get_attr("spec", indices=0)[0]
    except Exception:  # a VecEnv that cannot send its spec (unpicklable arguments, ...): nothing to compare
        return None
    if task is None or spec is None:  # an environment without a spec: nothing to compare
        return None
    if spec.id != task.id:
        return f"the evaluation environment is {spec.id}, not {task.id}"
    differences = spec_differences(task, spec)
    return (
        f"the evaluation environment is {task.id} made with other arguments ({', '.join(differences)})"
        if differences
        else None
    )


class NormalizedScoreEvalCallback(EvalCallback):
    """
    ``EvalCallback`` that also logs the D4RL normalised score, ``eval/normalized_score`` =
    100 * (mean return - ref_min_score) / (ref_max_score - ref_min_score), and a success rate for environments
    whose info has ``is_success`` (at the episode end, as ``EvalCallback``) or ``success`` (PointMaze / AntMaze:
    an episode succeeds if ``success`` was true at any step).

    The history of every evaluation is kept in ``history`` (and ``evaluations_normalized_scores``), whether or not
    ``log_path`` is set; with ``log_path``, ``evaluations.npz`` also holds ``normalized_scores`` (per episode)
    and ``mean_normalized_scores``.

    The arguments are ``EvalCallback``'s, in its order, then the reference scores (keyword-only), so that it
    replaces an ``EvalCallback`` called with positional arguments.

    :param eval_env: The environment used for evaluation
    :param callback_on_new_best: Callback to trigger when there is a new best model (by mean reward)
    :param callback_after_eval: Callback to trigger after every evaluation
    :param n_eval_episodes: The number of episodes to test the agent
    :param eval_freq: Evaluate the agent every ``eval_freq`` call of the callback
    :param log_path: Folder where ``evaluations.npz`` is saved
    :param best_model_save_path: Folder where the best model (by mean reward) is saved
    :param deterministic: Whether the evaluation uses deterministic actions
    :param render: Whether to render the environment during evaluation
    :param verbose: Verbosity level: 0 no output, 1 evaluation results
    :param warn: Passed to ``evaluate_policy`` (warns if ``eval_env`` has no Monitor wrapper)
    :param ref_min_score: Mean return of a random policy (or give ``dataset``)
    :param ref_max_score: Mean return of an expert policy (or give ``dataset``)
    :param dataset: A Minari dataset or a local dataset id whose metadata has the reference scores
    :param success_key: Info key of the per-step success flag, used when ``is_success`` is absent
    """

    def __init__(
        self,
        eval_env: gym.Env | VecEnv,
        callback_on_new_best: BaseCallback | None = None,
        callback_after_eval: BaseCallback | None = None,
        n_eval_episodes: int = 5,
        eval_freq: int = 10000,
        log_path: str | None = None,
        best_model_save_path: str | None = None,
        deterministic: bool = True,
        render: bool = False,
        verbose: int = 1,
        warn: bool = True,
        *,
        ref_min_score: float | None = None,
        ref_max_score: float | None = None,
        dataset: minari.MinariDataset | str | None = None,
        success_key: str = "success",
    ):
        if isinstance(callback_on_new_best, (int, float)) or isinstance(callback_after_eval, (int, float)):
            # The reference scores were its 2nd and 3rd positional arguments in earlier, unreleased versions: name the change
            raise TypeError(
                "NormalizedScoreEvalCallback takes EvalCallback's positional arguments: pass the reference scores by "
                "keyword (ref_min_score=..., ref_max_score=...)."
            )
        super().__init__(
            eval_env,
            callback_on_new_best=callback_on_new_best,
            callback_after_eval=callback_after_eval,
            n_eval_episodes=n_eval_episodes,
            eval_freq=eval_freq,
            log_path=log_path,
            best_model_save_path=best_model_save_path,
            deterministic=deterministic,
            render=render,
            verbose=verbose,
            warn=warn,
        )
        if dataset is not None:
            if ref_min_score is not None or ref_max_score is not None:
                raise ValueError("Give either the reference scores or a dataset, not both")
            dataset = load_minari_dataset(dataset) if isinstance(dataset, str) else dataset  # a missing id: how to get it
            ref_min_score, ref_max_score = get_reference_scores(dataset)
            mismatch = _task_mismatch(dataset, self.eval_env)
            if mismatch is not None:
                warnings.warn(
                    f"The reference scores of dataset {dataset_id_of(dataset)!r} are for its task, and {mismatch}: the "
                    "normalised scores would not measure that task. Evaluate in the dataset's environment.",
                    stacklevel=2,
                )
        if ref_min_score is None or ref_max_score is None:
            raise ValueError("NormalizedScoreEvalCallback needs ref_min_score and ref_max_score, or a dataset with them")
        # Given by hand, swapped ones are refused; a dataset's are its own (the collector warned if they run backwards)
        check_reference_scores(ref_min_score, ref_max_score, require_order=dataset is None)
        self.ref_min_score = float(ref_min_score)
        self.ref_max_score = float(ref_max_score)
        self.success_key = success_key
        self.last_normalized_score = -np.inf
        self.best_normalized_score = -np.inf
        self.evaluations_normalized_scores: list[list[float]] = []
        self.history: dict[str, list[float]] = {
            "timesteps": [],
            "mean_reward": [],
            "std_reward": [],
            "normalized_score": [],
            "success_rate": [],
        }
        self._success_seen: dict[int, bool] = {}
        self._episode_rewards: list[float] = []

    def normalize(self, returns: ArrayLike) -> np.ndarray:
        """
        :param returns: Episode return(s)
        :return: The D4RL normalised score(s), x100
        """
        return normalized_score(returns, self.ref_min_score, self.ref_max_score)

    def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        info = locals_["info"]
        env_index = int(locals_.get("i", 0))
        if info.get(self.success_key) is not None:
            self._success_seen[env_index] = self._success_seen.get(env_index, False) or bool(info[self.success_key])
        if locals_["done"]:
            if info.get("is_success") is not None:
                self._is_success_buffer.append(bool(info["is_success"]))
            elif env_index in self._success_seen:
                self._is_success_buffer.append(self._success_seen[env_index])
            self._success_seen.pop(env_index, None)
            # Episode return, taken as evaluate_policy does (Monitor's when wrapped, else the sum of rewards)
            if locals_.get("is_monitor_wrapped", False):
                if "episode" in info:
                    self._episode_rewards.append(float(info["episode"]["r"]))
            elif "current_rewards" in locals_:
                self._episode_rewards.append(float(locals_["current_rewards"][env_index]))

    def _on_step(self) -> bool:
        if not (self.eval_freq > 0 and self.n_calls % self.eval_freq == 0):
            return super()._on_step()
        self._success_seen = {}
        self._episode_rewards = []
        logger = self.logger
        n_evaluations = len(self.history["timesteps"])
        real_dump = logger.dump

        # EvalCallback records its results, then dumps the logger: add ours just before that dump (one-shot hook)
        def dump(step: int = 0) -> None:
            vars(logger).pop("dump", None)
            self._record_normalized_score()
            real_dump(step)

        setattr(logger, "dump", dump)  # noqa: B010
        try:
            continue_training = super()._on_step()
        finally:
            vars(logger).pop("dump", None)
        if len(self.history["timesteps"]) == n_evaluations:  # the parent did not dump (should not happen)
            self._record_normalized_score()
        if self.log_path is not None:
            self._save_npz()
        return continue_training

    def _record_normalized_score(self) -> None:
        score = float(self.normalize(self.last_mean_reward))
        self.last_normalized_score = score
        self.best_normalized_score = max(self.best_normalized_score, score)
        episode_scores = [float(s) for s in self.normalize(np.asarray(self._episode_rewards))]
        self.evaluations_normalized_scores.append(episode_scores)
        success_rate = float(np.mean(self._is_success_buffer)) if self._is_success_buffer else float("nan")
        std_reward = float(np.std(self._episode_rewards)) if self._episode_rewards else float("nan")
        self.history["timesteps"].append(float(self.num_timesteps))
        self.history["mean_reward"].append(self.last_mean_reward)
        self.history["std_reward"].append(std_reward)
        self.history["normalized_score"].append(score)
        self.history["success_rate"].append(success_rate)
        self.logger.record("eval/normalized_score", score)
        if self.verbose >= 1:
            print(f"Normalized score: {score:.2f}")

    def _save_npz(self) -> None:
        assert self.log_path is not None
        kwargs: dict[str, Any] = {}
        if len(self.evaluations_successes) > 0:
            kwargs["successes"] = self.evaluations_successes
        np.savez(
            self.log_path,
            timesteps=self.evaluations_timesteps,
            results=self.evaluations_results,
            ep_lengths=self.evaluations_length,
            normalized_scores=np.array(self.evaluations_normalized_scores, dtype=np.float64),
            mean_normalized_scores=np.array(self.history["normalized_score"], dtype=np.float64),
            ref_scores=np.array([self.ref_min_score, self.ref_max_score]),
            **kwargs,
        )

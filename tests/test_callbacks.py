"""Tests of NormalizedScoreEvalCallback."""

import csv
import warnings

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import A2C
from stable_baselines3.common.callbacks import StopTrainingOnRewardThreshold
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from conftest import rollout_episodes

from sb3_moorl.callbacks import NormalizedScoreEvalCallback, get_reference_scores
from sb3_moorl.datasets import write_dataset


class CountingEnv(gym.Env):
    """Episodes of ``length`` steps, reward 1 per step; ``info["success"]`` is true at step ``success_at`` only."""

    def __init__(self, length: int = 5, success_at: int | None = 3, key: str = "success"):
        self.observation_space = gym.spaces.Box(-1, 1, (2,), np.float32)
        self.action_space = gym.spaces.Box(-1, 1, (1,), np.float32)
        self.length, self.success_at, self.key = length, success_at, key
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(2, dtype=np.float32), {}

    def step(self, action):
        self.t += 1
        info = {self.key: self.t == self.success_at} if self.key else {}
        return np.zeros(2, dtype=np.float32), 1.0, False, self.t >= self.length, info


def _train(callback, tmp_path, steps=20):
    model = A2C("MlpPolicy", CountingEnv(), n_steps=5, seed=0, device="cpu", policy_kwargs=dict(net_arch=[8]))
    model.set_logger(configure(str(tmp_path / "logs"), ["csv"]))
    model.learn(steps, callback=callback)
    with open(tmp_path / "logs" / "progress.csv") as file:
        return list(csv.DictReader(file))


@pytest.mark.parametrize("monitor", [False, True])
def test_normalized_score_logged(tmp_path, monitor):
    env = CountingEnv(length=5)
    callback = NormalizedScoreEvalCallback(
        Monitor(env) if monitor else env,
        ref_min_score=1.0,
        ref_max_score=9.0,
        n_eval_episodes=2,
        eval_freq=5,
        log_path=str(tmp_path / "eval"),
        verbose=0,
        warn=False,
    )
    rows = _train(callback, tmp_path)
    eval_rows = [row for row in rows if row.get("eval/mean_reward")]
    assert len(eval_rows) == 4
    for row in eval_rows:  # logged together with the mean reward, in the same dump
        assert float(row["eval/mean_reward"]) == 5.0
        assert float(row["eval/normalized_score"]) == pytest.approx(50.0)  # 100 * (5 - 1) / (9 - 1)
        assert float(row["eval/success_rate"]) == 1.0
    history = callback.history
    assert history["timesteps"] == [5.0, 10.0, 15.0, 20.0]
    assert history["normalized_score"] == [50.0] * 4 and history["success_rate"] == [1.0] * 4
    assert history["std_reward"] == [0.0] * 4
    assert callback.last_normalized_score == callback.best_normalized_score == 50.0
    data = np.load(tmp_path / "eval" / "evaluations.npz")
    np.testing.assert_allclose(data["normalized_scores"], np.full((4, 2), 50.0))
    np.testing.assert_allclose(data["mean_normalized_scores"], [50.0] * 4)
    np.testing.assert_allclose(data["results"], np.full((4, 2), 5.0))
    np.testing.assert_array_equal(data["successes"], np.ones((4, 2), dtype=bool))
    np.testing.assert_allclose(data["ref_scores"], [1.0, 9.0])


def test_success_keys_and_no_log_path(tmp_path):
    # "success" never true: success rate 0; "is_success" at the end is used as EvalCallback does
    never = NormalizedScoreEvalCallback(
        CountingEnv(success_at=None), ref_min_score=0.0, ref_max_score=10.0, eval_freq=10, verbose=0, warn=False
    )
    rows = _train(never, tmp_path, steps=10)
    assert float(rows[-1]["eval/success_rate"]) == 0.0
    assert never.history["success_rate"] == [0.0] and never.history["normalized_score"] == [50.0]
    final = NormalizedScoreEvalCallback(
        CountingEnv(success_at=5, key="is_success"), ref_min_score=0.0, ref_max_score=10.0, eval_freq=10, verbose=0, warn=False
    )
    _train(final, tmp_path, steps=10)
    assert final.history["success_rate"] == [1.0]
    # No success key at all: no success rate
    none = NormalizedScoreEvalCallback(
        CountingEnv(key=""), ref_min_score=0.0, ref_max_score=10.0, eval_freq=10, verbose=0, warn=False
    )
    rows = _train(none, tmp_path, steps=10)
    assert "eval/success_rate" not in rows[-1] or rows[-1]["eval/success_rate"] == ""
    assert np.isnan(none.history["success_rate"][0])


def test_reference_scores_from_dataset():
    episode = {
        "observations": np.zeros((3, 2), dtype=np.float32),
        "actions": np.zeros((2, 1), dtype=np.float32),
        "rewards": np.ones(2),
        "terminations": np.array([False, True]),
        "truncations": np.zeros(2, dtype=bool),
    }
    spaces = dict(observation_space=gym.spaces.Box(-1, 1, (2,)), action_space=gym.spaces.Box(-1, 1, (1,)))
    dataset = write_dataset("test/refs-v0", [episode], None, -2.0, 8.0, **spaces)
    assert get_reference_scores(dataset) == (-2.0, 8.0)
    callback = NormalizedScoreEvalCallback(CountingEnv(), dataset="test/refs-v0", verbose=0)
    assert (callback.ref_min_score, callback.ref_max_score) == (-2.0, 8.0)
    assert float(callback.normalize(3.0)) == pytest.approx(50.0)

    write_dataset("test/norefs-v0", [episode], None, **spaces)
    with pytest.raises(ValueError, match="no reference scores"):
        NormalizedScoreEvalCallback(CountingEnv(), dataset="test/norefs-v0")
    missing = r"'local/missing/data-v0' is not in the local Minari store .*MINARI_DATASETS_PATH"
    with pytest.raises(FileNotFoundError, match=missing):
        NormalizedScoreEvalCallback(CountingEnv(), dataset="local/missing/data-v0")  # not Minari's download=True
    with pytest.raises(ValueError, match="needs ref_min_score"):
        NormalizedScoreEvalCallback(CountingEnv(), ref_min_score=0.0)
    with pytest.raises(ValueError, match="not both"):
        NormalizedScoreEvalCallback(CountingEnv(), ref_min_score=0.0, ref_max_score=1.0, dataset=dataset)
    with pytest.raises(ValueError, match="differ"):
        NormalizedScoreEvalCallback(CountingEnv(), ref_min_score=1.0, ref_max_score=1.0)
    with pytest.raises(TypeError, match=r"Reference scores must be numbers, got ref_min_score='-1200'"):
        NormalizedScoreEvalCallback(CountingEnv(), ref_min_score="-1200", ref_max_score=1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"ref_min_score 1\.0 \(the random policy's return\) is above ref_max_score 0\.0"):
        NormalizedScoreEvalCallback(CountingEnv(), ref_min_score=1.0, ref_max_score=0.0)  # swapped: scores upside down


def test_positional_arguments_are_eval_callbacks():
    """A drop-in for SB3's EvalCallback: its positional arguments mean what they mean there."""
    on_new_best = StopTrainingOnRewardThreshold(reward_threshold=0.0)
    callback = NormalizedScoreEvalCallback(CountingEnv(), on_new_best, None, 3, 7, ref_min_score=0.0, ref_max_score=1.0)
    assert callback.callback_on_new_best is on_new_best and callback.n_eval_episodes == 3 and callback.eval_freq == 7
    with pytest.raises(TypeError):
        NormalizedScoreEvalCallback(CountingEnv(), None, None, 5, 100, None, None, True, False, 1, True, 0.0)  # type: ignore[misc]
    with pytest.raises(TypeError, match=r"pass the reference scores by keyword \(ref_min_score=\.\.\., ref_max_score"):
        NormalizedScoreEvalCallback(CountingEnv(), -1500.0, -150.0)  # type: ignore[arg-type]


def test_a_dataset_scored_in_another_environment_is_named():
    """Its reference scores are for its own task: scoring another environment, or the same one made otherwise, is said."""
    env = gym.make("Pendulum-v1")
    write_dataset("test/pendulum/refs-v0", rollout_episodes(env, 1), env, -1200.0, -150.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the dataset's own environment: nothing to say
        NormalizedScoreEvalCallback(gym.make("Pendulum-v1"), dataset="test/pendulum/refs-v0", verbose=0)
        # the default given by hand, rendering, normalised observations: the same task
        same_task = VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1", g=10.0, render_mode="rgb_array")]))
        NormalizedScoreEvalCallback(same_task, dataset="test/pendulum/refs-v0", verbose=0)
    other = (
        r"'test/pendulum/refs-v0' are for its task, and the evaluation environment is MountainCarContinuous-v0, not Pendulum"
    )
    with pytest.warns(UserWarning, match=other):
        NormalizedScoreEvalCallback(gym.make("MountainCarContinuous-v0"), dataset="test/pendulum/refs-v0", verbose=0)
    with pytest.warns(
        UserWarning,
        match=r"is Pendulum-v1 made with other arguments \(g: 10\.0 \(default\) against 5\.0, max_episode_steps: 200 "
        r"against 50\)",
    ):
        NormalizedScoreEvalCallback(gym.make("Pendulum-v1", g=5.0, max_episode_steps=50), dataset="test/pendulum/refs-v0")

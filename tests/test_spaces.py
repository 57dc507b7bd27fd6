"""The spaces SAC accepts, MOORL accepts with an offline dataset, stored as SB3's replay buffers store them (issue #15)."""

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import rollout_episodes
from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer

from sb3_moorl import MOORL
from sb3_moorl.offline import OfflineBuffer, check_observation_space

SMALL = dict(batch_size=16, learning_starts=20, buffer_size=1000, policy_kwargs=dict(net_arch=[32]), seed=0)

DISCRETE_SPACES = {
    "Discrete": spaces.Discrete(4),
    "MultiDiscrete": spaces.MultiDiscrete([3, 2, 4]),
    "MultiBinary": spaces.MultiBinary(3),
}


class SpaceEnv(gym.Env):
    """Random observations of any space, 10 steps per episode; actions in ``action_space``."""

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Box | None = None) -> None:
        self.observation_space = observation_space
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32) if action_space is None else action_space
        self.t = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        super().reset(seed=seed)
        self.observation_space.seed(seed)
        self.t = 0
        return self.observation_space.sample(), {}

    def step(self, action: np.ndarray) -> tuple[Any, float, bool, bool, dict]:
        self.t += 1
        return self.observation_space.sample(), -float(np.square(action).sum()), False, self.t >= 10, {}


def _online_buffer(env: SpaceEnv, episodes: list[dict[str, Any]]) -> ReplayBuffer:
    """SB3's replay buffer holding the same transitions, as SAC's rollout collection adds them."""
    buffer_class = DictReplayBuffer if isinstance(env.observation_space, spaces.Dict) else ReplayBuffer
    n = sum(len(episode["rewards"]) for episode in episodes)
    buffer = buffer_class(n, env.observation_space, env.action_space)
    for episode in episodes:
        obs = episode["observations"]
        for t in range(len(episode["rewards"])):
            if isinstance(obs, dict):
                current = {key: value[t : t + 1] for key, value in obs.items()}
                following = {key: value[t + 1 : t + 2] for key, value in obs.items()}
            else:
                current, following = obs[t : t + 1], obs[t + 1 : t + 2]
            buffer.add(
                current,  # type: ignore[arg-type]
                following,  # type: ignore[arg-type]
                episode["actions"][t : t + 1],
                episode["rewards"][t : t + 1],
                episode["terminations"][t : t + 1],
                [{}],
            )
    return buffer


def _assert_same_layout(offline: th.Tensor, online: th.Tensor) -> None:
    assert offline.shape == online.shape and offline.dtype == online.dtype
    assert th.equal(offline, online)


@pytest.mark.parametrize("observation_space", DISCRETE_SPACES.values(), ids=DISCRETE_SPACES.keys())
def test_discrete_observations_stored_as_sb3(make_dataset, observation_space):
    env = SpaceEnv(observation_space)
    episodes = rollout_episodes(env, n_episodes=3)
    dataset = make_dataset("test/space/discrete-v0", episodes, env.observation_space, env.action_space)
    buffer = OfflineBuffer.from_minari(dataset, env.observation_space, env.action_space)
    online = _online_buffer(env, episodes)
    index = th.arange(buffer.size)
    offline_samples = buffer._get_samples(index)
    online_samples = online._get_samples(index.numpy())
    # Same values, shapes and dtypes as SB3's buffer (Discrete: (n, 1) int64): the policy one-hot encodes both alike
    _assert_same_layout(offline_samples.observations, online_samples.observations)
    _assert_same_layout(offline_samples.next_observations, online_samples.next_observations)
    actor = MOORL("MlpPolicy", env, **SMALL).actor
    features = actor.extract_features(offline_samples.observations, actor.features_extractor)
    assert features.shape == (buffer.size, spaces.flatdim(observation_space))


def test_dict_with_discrete_observations_stored_as_sb3(make_dataset):
    space = spaces.Dict({"position": spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32), **DISCRETE_SPACES})
    env = SpaceEnv(space)
    episodes = rollout_episodes(env, n_episodes=3)
    dataset = make_dataset("test/space/dict-v0", episodes, env.observation_space, env.action_space)
    buffer = OfflineBuffer.from_minari(dataset, env.observation_space, env.action_space)
    index = th.arange(buffer.size)
    offline_samples = buffer._get_samples(index)
    online_samples = _online_buffer(env, episodes)._get_samples(index.numpy())
    for key in space.spaces:
        _assert_same_layout(offline_samples.observations[key], online_samples.observations[key])
        _assert_same_layout(offline_samples.next_observations[key], online_samples.next_observations[key])


@pytest.mark.parametrize("sampling_mode", ["pick_buffer", "symmetric"])
@pytest.mark.parametrize("name", [*DISCRETE_SPACES, "Dict"])
def test_train_discrete_observations(make_dataset, name, sampling_mode):
    space = DISCRETE_SPACES.get(name) or spaces.Dict({"position": spaces.Box(-1.0, 1.0, (2,)), **DISCRETE_SPACES})
    env = SpaceEnv(space)
    dataset = make_dataset("test/space/train-v0", rollout_episodes(env, 3), env.observation_space, env.action_space)
    policy = "MultiInputPolicy" if name == "Dict" else "MlpPolicy"
    model = MOORL(policy, SpaceEnv(space), offline_dataset=dataset, sampling_mode=sampling_mode, **SMALL)
    model.learn(50)
    assert model.offline_buffer is not None and model.offline_buffer.size == 30
    assert np.isfinite(model.logger.name_to_value["train/critic_loss"])


def test_discrete_space_mismatch_names_both_spaces():
    # Equal spaces are accepted (the message used to say "dataset has Discrete(4), the environment has Discrete(4)")
    assert check_observation_space(spaces.Discrete(4), spaces.Discrete(4), "test/x-v0") is False
    with pytest.raises(ValueError, match=r"Observation space mismatch.*dataset 'test/x-v0' has Discrete\(4\).*Discrete\(5\)"):
        check_observation_space(spaces.Discrete(4), spaces.Discrete(5), "test/x-v0")
    with pytest.raises(ValueError, match=r"mismatch for 'cell'.*MultiBinary\(3\).*MultiDiscrete"):
        check_observation_space(
            spaces.Dict({"cell": spaces.MultiBinary(3)}), spaces.Dict({"cell": spaces.MultiDiscrete([2, 2, 2])}), "test/x-v0"
        )
    tuple_space = spaces.Tuple((spaces.Discrete(2), spaces.Discrete(3)))
    with pytest.raises(ValueError, match=r"Tuple.*is not supported.*Box.*Discrete, MultiDiscrete, MultiBinary"):
        check_observation_space(tuple_space, tuple_space, "test/x-v0")


def test_discrete_observations_outside_the_space(make_dataset):
    env = SpaceEnv(spaces.Discrete(4))
    episodes = rollout_episodes(env, n_episodes=2)
    episodes[1]["observations"][3] = 7
    dataset = make_dataset("test/space/outside-v0", episodes, env.observation_space, env.action_space)
    with pytest.raises(ValueError, match=r"episode 1: 1 values of observations outside Discrete\(4\)"):
        OfflineBuffer.from_minari(dataset, env.observation_space, env.action_space)


MATRIX_ACTIONS = spaces.Box(-2.0, 2.0, shape=(2, 2), dtype=np.float32)


def test_matrix_actions_flattened_as_sb3(make_dataset):
    env = SpaceEnv(spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32), MATRIX_ACTIONS)
    episodes = rollout_episodes(env, n_episodes=2)
    dataset = make_dataset("test/space/matrix-v0", episodes, env.observation_space, env.action_space)
    buffer = OfflineBuffer.from_minari(dataset, env.observation_space, env.action_space)
    online = _online_buffer(env, episodes)
    offline_actions = buffer.sample(64).actions
    online_actions = online._get_samples(np.arange(buffer.size)).actions
    # SB3 stores (n, action_dim); the offline buffer holds them rescaled to [-1, 1] (bounds [-2, 2])
    assert offline_actions.shape == (64, 4) and online_actions.shape == (buffer.size, 4)
    th.testing.assert_close(buffer.actions, online_actions / 2.0)


@pytest.mark.parametrize("options", [{}, {"sampling_mode": "symmetric"}, {"use_sde": True}])
def test_train_matrix_actions(make_dataset, options):
    env = SpaceEnv(spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32), MATRIX_ACTIONS)
    dataset = make_dataset("test/space/matrix-v0", rollout_episodes(env, 3), env.observation_space, env.action_space)
    model = MOORL("MlpPolicy", env, offline_dataset=dataset, **SMALL, **options)
    model.learn(50)
    assert np.isfinite(model.logger.name_to_value["train/critic_loss"])
    action, _ = model.predict(env.observation_space.sample(), deterministic=True)
    assert action.shape == (2, 2)


def test_box_dtype_kind_and_dict_against_box_are_mismatches():
    """Float data in a uint8 image space would be cast unsafely (0.7 -> 0): refused, as a Dict dataset for a Box env."""
    image = spaces.Box(0, 255, shape=(3, 8, 8), dtype=np.uint8)
    as_float = spaces.Box(0.0, 1.0, shape=(3, 8, 8), dtype=np.float32)
    with pytest.raises(ValueError, match=r"Observation space mismatch.*dtype=float32.*dtype=uint8"):
        check_observation_space(as_float, image, "test/x-v0")
    # the same kind at another precision, and a safe cast, are accepted (stored in the model's dtype)
    wide = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float64)
    assert check_observation_space(wide, spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32), "test/x-v0") is False
    integers = spaces.Box(-5, 5, shape=(3,), dtype=np.int64)
    assert check_observation_space(integers, spaces.Box(-5.0, 5.0, shape=(3,), dtype=np.float32), "test/x-v0") is False
    with pytest.raises(ValueError, match=r"dtype=int64.*dtype=uint8"):
        check_observation_space(spaces.Box(-5, 5, shape=(3, 8, 8), dtype=np.int64), image, "test/x-v0")
    dict_for_box = r"mismatch: dataset 'test/x-v0' has a Dict space with keys \['a'\].*with MultiInputPolicy"
    with pytest.raises(ValueError, match=dict_for_box):
        check_observation_space(spaces.Dict({"a": wide}), wide, "test/x-v0")

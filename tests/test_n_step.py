"""n-step returns on the offline buffer mean what they mean in SB3's NStepReplayBuffer (issue #15)."""

import warnings
from typing import Any

import numpy as np
import pytest
import torch as th
from conftest import CounterEnv
from stable_baselines3.common.buffers import NStepReplayBuffer

from sb3_moorl import MOORL
from sb3_moorl.offline import OfflineBuffer

GAMMA = 0.9


def _sb3_n_step_buffer(env: CounterEnv, episodes: list[dict[str, Any]], n_steps: int) -> NStepReplayBuffer:
    """SB3's NStepReplayBuffer holding the episodes as SAC's rollout collection adds them (done = end of episode)."""
    n = sum(len(episode["rewards"]) for episode in episodes)
    buffer = NStepReplayBuffer(n, env.observation_space, env.action_space, n_steps=n_steps, gamma=GAMMA)
    for episode in episodes:
        for t in range(len(episode["rewards"])):
            terminated, truncated = bool(episode["terminations"][t]), bool(episode["truncations"][t])
            buffer.add(
                episode["observations"][t : t + 1],
                episode["observations"][t + 1 : t + 2],
                episode["actions"][t : t + 1],
                episode["rewards"][t : t + 1],
                np.array([terminated or truncated]),
                [{"TimeLimit.truncated": truncated}],
            )
    return buffer


@pytest.mark.parametrize("n_steps", [2, 3, 8])
def test_n_step_samples_match_sb3(make_dataset, counter_episodes, n_steps):
    env = CounterEnv()
    dataset = make_dataset("test/counter/n-step-v0", counter_episodes, env.observation_space, env.action_space)
    buffer = OfflineBuffer.from_minari(dataset, env.observation_space, env.action_space, n_steps=n_steps, gamma=GAMMA)
    sb3_buffer = _sb3_n_step_buffer(env, counter_episodes, n_steps)
    # both hold the transitions episode after episode: row i is the same transition in both
    index = np.arange(buffer.size)
    offline = buffer._get_samples(th.as_tensor(index))
    online = sb3_buffer._get_samples(index)
    assert th.equal(offline.observations, online.observations)
    assert th.equal(offline.next_observations, online.next_observations)
    assert th.equal(offline.dones, online.dones)
    assert offline.discounts is not None and online.discounts is not None
    th.testing.assert_close(offline.discounts, online.discounts)
    th.testing.assert_close(offline.rewards, online.rewards)


def test_n_step_by_hand(make_dataset, counter_episodes):
    """Rewards of episode e at step t are 1000 e + t; episode 0 (5 steps) terminates, episode 1 (3 steps) is truncated."""
    env = CounterEnv()
    dataset = make_dataset("test/counter/n-step-v0", counter_episodes, env.observation_space, env.action_space)
    buffer = OfflineBuffer.from_minari(dataset, env.observation_space, env.action_space, n_steps=3, gamma=GAMMA)
    rows = buffer._get_samples(th.tensor([0, 3, 6]))  # (episode 0, t=0), (0, t=3), (1, t=1)
    # (0, 0): three rewards, bootstrapped from (0, 3)
    assert rows.rewards[0].item() == pytest.approx(0 + GAMMA * 1 + GAMMA**2 * 2)
    assert rows.discounts[0].item() == pytest.approx(GAMMA**3)
    assert rows.next_observations[0].tolist() == [0, 3] and rows.dones[0].item() == 0.0
    # (0, 3): stops at the termination of step 4, no bootstrap, never into episode 1
    assert rows.rewards[1].item() == pytest.approx(3 + GAMMA * 4)
    assert rows.discounts[1].item() == pytest.approx(GAMMA**2)
    assert rows.next_observations[1].tolist() == [0, 5] and rows.dones[1].item() == 1.0
    # (1, 1): stops at the truncation of step 2, bootstrapped from the last observation
    assert rows.rewards[2].item() == pytest.approx(1001 + GAMMA * 1002)
    assert rows.discounts[2].item() == pytest.approx(GAMMA**2)
    assert rows.next_observations[2].tolist() == [1, 3] and rows.dones[2].item() == 0.0


def test_one_step_samples_have_no_discounts(make_dataset, counter_episodes):
    env = CounterEnv()
    dataset = make_dataset("test/counter/one-step-v0", counter_episodes, env.observation_space, env.action_space)
    buffer = OfflineBuffer.from_minari(dataset, env.observation_space, env.action_space)
    assert buffer.sample(8).discounts is None  # as SB3's ReplayBuffer: the model uses gamma


@pytest.mark.parametrize("sampling_mode", ["pick_buffer", "symmetric", "offline_then_online"])
def test_train_n_step_with_dataset(pendulum_dataset, sampling_mode):
    model = MOORL(
        "MlpPolicy",
        "Pendulum-v1",
        offline_dataset=pendulum_dataset,
        n_steps=3,
        sampling_mode=sampling_mode,
        batch_size=16,
        learning_starts=20,
        policy_kwargs=dict(net_arch=[32]),
        seed=0,
    )
    model.learn(60)
    assert isinstance(model.replay_buffer, NStepReplayBuffer)
    assert model.offline_buffer is not None and model.offline_buffer.n_steps == 3
    assert np.isfinite(model.logger.name_to_value["train/critic_loss"])
    # every inner batch, offline, online or mixed, carries the discounts of its n-step returns
    for batch in model._sample_batches(model.inner_steps, 16, offline=True):
        assert batch.discounts is not None and batch.discounts.shape == (16, 1)
        assert th.all(batch.discounts <= model.gamma) and th.all(batch.discounts >= model.gamma**3 - 1e-6)


def test_reward_shift_inside_n_step_returns(make_dataset, counter_episodes):
    """``reward_scale * r + reward_shift`` applies to every reward of an n-step return, as if the dataset held them."""
    env = CounterEnv()
    scale, shift = 2.0, -1.0
    shifted = [{**episode, "rewards": scale * episode["rewards"] + shift} for episode in counter_episodes]
    plain = make_dataset("test/counter/plain-v0", counter_episodes, env.observation_space, env.action_space)
    shifted_dataset = make_dataset("test/counter/shifted-v0", shifted, env.observation_space, env.action_space)
    model = MOORL(
        "MlpPolicy", CounterEnv(), offline_dataset=plain, n_steps=3, gamma=GAMMA, reward_scale=scale, reward_shift=shift
    )
    model._setup_offline_buffer()
    assert model.offline_buffer is not None
    reference = OfflineBuffer.from_minari(shifted_dataset, env.observation_space, env.action_space, n_steps=3, gamma=GAMMA)
    index = th.arange(model.offline_buffer.size)
    transformed = model._transform_rewards(model.offline_buffer._get_samples(index))
    th.testing.assert_close(transformed.rewards, reference._get_samples(index).rewards)


def test_loading_an_n_step_model_does_not_warn_that_n_steps_is_ignored(tmp_path):
    """
    SB3 2.9.2 warns that `n_steps` is ignored whenever `replay_buffer_class` is set, so at every load of an n-step
    model (the class is saved). MOORL silences that warning only where the buffer's kwargs carry n_steps and gamma.
    """
    model = MOORL("MlpPolicy", "Pendulum-v1", n_steps=3, gamma=GAMMA, buffer_size=100, policy_kwargs=dict(net_arch=[8]))
    model.save(tmp_path / "model.zip")
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message=r".*n_steps.*ignored")
        loaded = MOORL.load(tmp_path / "model.zip")
    assert isinstance(loaded.replay_buffer, NStepReplayBuffer)
    assert (loaded.replay_buffer.n_steps, loaded.replay_buffer.gamma) == (3, GAMMA)
    # where n_steps really is ignored (a custom class without it in its kwargs: the buffer's own 3), SB3's warning stays
    with pytest.warns(UserWarning, match=r"`n_steps=5` is ignored because a custom `replay_buffer_class`"):
        MOORL("MlpPolicy", "Pendulum-v1", n_steps=5, replay_buffer_class=NStepReplayBuffer, buffer_size=100)

"""
What each inner batch holds, in every sampling mode (issue #14).

The offline dataset's observations are negative in their first coordinate, the online environment's
(``CounterEnv``: the episode index) never are, so every row of a batch names its source.
"""

import pytest
import torch as th
from conftest import CounterEnv

from sb3_moorl import MOORL
from sb3_moorl.offline import concat_samples, interleave_samples, split_samples
from sb3_moorl.offline.batches import Samples


@pytest.fixture
def marked_dataset(make_dataset, counter_episodes):
    """The counter episodes with their first observation coordinate moved below zero: -1 - episode."""
    episodes = []
    for episode in counter_episodes:
        observations = episode["observations"].copy()
        observations[:, 0] = -1.0 - observations[:, 0]
        episodes.append({**episode, "observations": observations})
    env = CounterEnv()
    return make_dataset("test/counter/marked-v0", episodes, env.observation_space, env.action_space)


# conftest's counter_episodes: lengths, and which episodes end terminated (the others truncated)
EPISODE_LENGTHS = th.tensor([5, 3, 1, 7, 4])
EPISODE_TERMINATED = th.tensor([True, False, True, False, True])


def _check_rows(batch: Samples, offline: th.Tensor, scale: float = 1.0, shift: float = 0.0) -> None:
    """
    Every row of a batch is one transition, its fields aligned, whatever the mode mixed (issue #14); its reward is
    ``scale * r + shift`` (``reward_scale``, ``reward_shift``).
    """
    observations, next_observations = batch.observations, batch.next_observations
    assert isinstance(observations, th.Tensor) and isinstance(next_observations, th.Tensor)
    actions, rewards, dones = batch.actions[:, 0], batch.rewards[:, 0], batch.dones[:, 0]
    # offline rows as the dataset holds them: episode e's step t has reward 1000 e + t, action t / 10 - 2 (stored
    # rescaled from [-2, 2] to [-1, 1]: t / 20 - 1), and is terminal at the last step of a terminated episode
    episode, t = -1.0 - observations[offline, 0], observations[offline, 1]
    assert th.equal(next_observations[offline, 0], observations[offline, 0])
    assert th.equal(next_observations[offline, 1], t + 1)
    th.testing.assert_close(rewards[offline], scale * (1000.0 * episode + t) + shift)
    th.testing.assert_close(actions[offline], t / 20.0 - 1.0)
    index = episode.long()
    terminal = EPISODE_TERMINATED[index] & (t == EPISODE_LENGTHS[index] - 1)
    assert th.equal(dones[offline], terminal.float())
    # online rows as CounterEnv gave them: reward -(2 a - 1)^2 of the stored action a (2 a in the env's bounds),
    # never terminal (its episodes end by truncation), the next observation one step on
    online = ~offline
    th.testing.assert_close(rewards[online], scale * -((2.0 * actions[online] - 1.0) ** 2) + shift)
    assert not dones[online].any()
    assert th.equal(next_observations[online, 1], observations[online, 1] + 1)


def _check_n_step_rows(batch: Samples, offline: th.Tensor, n_steps: int, gamma: float) -> None:
    """
    Every row of an n-step batch is one n-step return from its own source, with the discount of its own length,
    whatever the mode mixed: k = min(n, steps left in the episode) steps, reward sum_j gamma^j r_(t+j), discount
    gamma^k, terminal only where the k steps reach a termination (SB3's ``NStepReplayBuffer``).
    """
    observations, next_observations = batch.observations, batch.next_observations
    assert isinstance(observations, th.Tensor) and isinstance(next_observations, th.Tensor)
    assert batch.discounts is not None
    rewards, dones, discounts = batch.rewards[:, 0], batch.dones[:, 0], batch.discounts[:, 0]
    t = observations[:, 1]
    k = next_observations[:, 1] - t  # the return's length, read from the observations' step counters
    assert th.equal(next_observations[:, 0], observations[:, 0])  # the same episode
    th.testing.assert_close(discounts, gamma**k)
    # offline rows: episode e's steps have rewards 1000 e + t, so the return is known in closed form
    episode = (-1.0 - observations[offline, 0]).long()
    steps_left = EPISODE_LENGTHS[episode] - t[offline]
    assert th.equal(k[offline], th.clamp(steps_left, max=n_steps).float())
    j = th.arange(n_steps, dtype=th.float32)
    within = j[None, :] < k[offline, None]
    step_rewards = 1000.0 * episode[:, None].float() + t[offline, None] + j[None, :]
    th.testing.assert_close(rewards[offline], (within * gamma**j * step_rewards).sum(dim=1))
    assert th.equal(dones[offline], (EPISODE_TERMINATED[episode] & (k[offline] == steps_left)).float())
    # online rows: CounterEnv's episodes are truncated at 20 steps, so never terminal
    online = ~offline
    assert th.equal(k[online], th.clamp(CounterEnv().max_steps - t[online], max=n_steps))
    assert not dones[online].any()


def _record_inner_batches(model: MOORL) -> list[th.Tensor]:
    """Make ``model`` record, for every inner gradient step, which rows of its batch are offline (True)."""
    recorded: list[th.Tensor] = []
    inner_step = model._inner_step

    def recording_inner_step(batch: Samples, stats: dict[str, th.Tensor]) -> None:
        assert isinstance(batch.observations, th.Tensor)
        offline = batch.observations[:, 0] < 0
        # next observations come from the same transition, so from the same source
        assert th.equal(offline, batch.next_observations[:, 0] < 0)  # type: ignore[index]
        if model.n_steps > 1:
            _check_n_step_rows(batch, offline, model.n_steps, model.gamma)
        else:
            _check_rows(batch, offline, model.reward_scale, model.reward_shift)
        recorded.append(offline)
        inner_step(batch, stats)

    model._inner_step = recording_inner_step  # type: ignore[method-assign]
    return recorded


def _trained_model(dataset, batch_size: int, inner_steps: int, gradient_steps: int, **kwargs) -> tuple[MOORL, list[th.Tensor]]:
    model = MOORL(
        "MlpPolicy",
        CounterEnv(),
        offline_dataset=dataset,
        batch_size=batch_size,
        inner_steps=inner_steps,
        learning_starts=30,
        policy_kwargs=dict(net_arch=[16]),
        seed=0,
        meta_learning_rate=0.5,
        **kwargs,
    )
    model.learn(40)  # fills the online buffer with 40 (non-negative) transitions
    recorded = _record_inner_batches(model)
    model.train(gradient_steps=gradient_steps, batch_size=batch_size)
    assert len(recorded) == gradient_steps * inner_steps
    return model, recorded


@pytest.mark.parametrize("inner_steps", [1, 4])
@pytest.mark.parametrize(("batch_size", "offline_ratio"), [(16, 0.5), (15, 0.5), (20, 0.25), (10, 0.9)])
def test_symmetric_mixes_every_batch(marked_dataset, inner_steps, batch_size, offline_ratio):
    _, recorded = _trained_model(
        marked_dataset, batch_size, inner_steps, gradient_steps=5, sampling_mode="symmetric", offline_ratio=offline_ratio
    )
    n_offline = round(batch_size * offline_ratio)
    for offline in recorded:
        assert offline.shape == (batch_size,)
        assert int(offline.sum()) == n_offline


def test_symmetric_offline_share_logged(marked_dataset):
    model, _ = _trained_model(marked_dataset, 15, 4, gradient_steps=2, sampling_mode="symmetric")
    assert model.logger.name_to_value["train/offline_share"] == 8 / 15  # round(7.5) = 8 offline rows of 15


@pytest.mark.parametrize("offline_ratio", [0.0, 1.0])
def test_symmetric_with_one_buffer_only(marked_dataset, offline_ratio):
    _, recorded = _trained_model(
        marked_dataset, 16, 2, gradient_steps=3, sampling_mode="symmetric", offline_ratio=offline_ratio
    )
    for offline in recorded:
        assert bool(offline.all()) if offline_ratio == 1.0 else not bool(offline.any())


@pytest.mark.parametrize("inner_steps", [1, 4])
def test_pick_buffer_one_source_per_iteration(marked_dataset, inner_steps):
    _, recorded = _trained_model(marked_dataset, 16, inner_steps, gradient_steps=40)
    sources = []
    for iteration in range(40):
        batches = recorded[iteration * inner_steps : (iteration + 1) * inner_steps]
        combined = th.cat(batches)
        # every batch of one meta-iteration is pure, and all K come from the same buffer
        assert bool(combined.all()) or not bool(combined.any())
        sources.append(bool(combined[0]))
    # both buffers are picked over 40 iterations (each with chance 0.5)
    assert 0 < sum(sources) < 40


@pytest.mark.parametrize("sampling_mode", ["pick_buffer", "symmetric", "offline_then_online"])
def test_reward_transform_in_every_row(marked_dataset, sampling_mode):
    """``reward_scale * r + reward_shift`` on one-step batches (PointMaze's -1 shift), offline and online rows alike."""
    _, recorded = _trained_model(
        marked_dataset, 16, 4, gradient_steps=20, sampling_mode=sampling_mode, reward_scale=2.0, reward_shift=-1.0
    )
    # the rows were checked as they were trained on: both sources came up
    assert any(bool(offline.any()) for offline in recorded) and any(not bool(offline.all()) for offline in recorded)


@pytest.mark.parametrize("sampling_mode", ["pick_buffer", "symmetric", "offline_then_online"])
def test_n_step_rows_in_every_batch(marked_dataset, sampling_mode):
    """n-step returns and their discounts stay aligned row by row where offline and online rows are mixed."""
    _, recorded = _trained_model(marked_dataset, 16, 4, gradient_steps=20, sampling_mode=sampling_mode, n_steps=3, gamma=0.9)
    # the rows were checked as they were trained on: both sources came up
    assert any(bool(offline.any()) for offline in recorded) and any(not bool(offline.all()) for offline in recorded)


@pytest.mark.parametrize("sampling_mode", ["pick_buffer", "symmetric", "offline_then_online"])
def test_k_fresh_batches_per_iteration(marked_dataset, sampling_mode):
    """The K inner steps of a meta-iteration train on K batches drawn afresh, not one batch K times."""
    model = MOORL(
        "MlpPolicy",
        CounterEnv(),
        offline_dataset=marked_dataset,
        batch_size=16,
        learning_starts=30,
        seed=0,
        sampling_mode=sampling_mode,
        meta_learning_rate=0.5,
        policy_kwargs=dict(net_arch=[8]),
    )
    model.learn(40)
    seen: list[th.Tensor] = []
    inner_step = model._inner_step

    def recording_inner_step(batch: Samples, stats: dict[str, th.Tensor]) -> None:
        seen.append(th.cat((batch.observations, batch.actions), dim=1).clone())  # type: ignore[arg-type]
        inner_step(batch, stats)

    model._inner_step = recording_inner_step  # type: ignore[method-assign]
    model.train(gradient_steps=3, batch_size=16)
    k = model.inner_steps
    assert len(seen) == 3 * k and k > 1
    for iteration in range(3):
        batches = seen[k * iteration : k * (iteration + 1)]
        assert all(not th.equal(a, b) for i, a in enumerate(batches) for b in batches[i + 1 :])


def test_offline_then_online_order(marked_dataset):
    _, recorded = _trained_model(marked_dataset, 16, 4, gradient_steps=3, sampling_mode="offline_then_online")
    for iteration in range(3):
        batches = recorded[iteration * 4 : (iteration + 1) * 4]
        # K = 4 and half offline: two pure offline batches, then two pure online ones, every iteration
        assert [bool(batch.all()) for batch in batches] == [True, True, False, False]
        assert [bool(batch.any()) for batch in batches] == [True, True, False, False]


def test_offline_then_online_split_batch(marked_dataset):
    # K = 3, half offline: 24 offline samples of 48, so the middle batch is half and half
    _, recorded = _trained_model(marked_dataset, 16, 3, gradient_steps=2, sampling_mode="offline_then_online")
    assert [int(batch.sum()) for batch in recorded[:3]] == [16, 8, 0]


def test_interleave_samples_layout(marked_dataset):
    model, _ = _trained_model(marked_dataset, 8, 1, gradient_steps=1)
    assert model.offline_buffer is not None and model.replay_buffer is not None
    offline = model.offline_buffer.sample(3 * 2)
    online = model.replay_buffer.sample(3 * 5)
    batches = split_samples(interleave_samples(offline, online, 3), 3)
    for k, batch in enumerate(batches):
        assert isinstance(batch.observations, th.Tensor)
        # batch k: offline rows 2k, 2k + 1 then online rows 5k ... 5k + 4, each row with its own fields
        th.testing.assert_close(batch.observations[:2], offline.observations[2 * k : 2 * k + 2])
        th.testing.assert_close(batch.observations[2:], online.observations[5 * k : 5 * k + 5].float())
        th.testing.assert_close(batch.rewards[2:], online.rewards[5 * k : 5 * k + 5].float())
        th.testing.assert_close(batch.actions[:2], offline.actions[2 * k : 2 * k + 2])
    with pytest.raises(ValueError, match="Cannot interleave"):
        interleave_samples(offline, model.replay_buffer.sample(4), 3)
    n_step_offline = offline._replace(discounts=th.full((6, 1), 0.99))
    for merge in (lambda a, b: interleave_samples(a, b, 3), concat_samples):
        with pytest.raises(ValueError, match="Cannot mix n-step samples"):
            merge(n_step_offline, online)

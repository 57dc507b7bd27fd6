"""From a Minari dataset to training tensors: alignment of every transition, layouts, and errors on bad data."""

import json
import os
import warnings

import minari
import minari.storage.hosting
import numpy as np
import pytest
import torch as th
from conftest import CounterEnv, GoalEnv, ImageEnv, dataset_path, rollout_episodes
from gymnasium import spaces
from minari.data_collector import EpisodeBuffer
from stable_baselines3.common.vec_env import VecTransposeImage

from sb3_moorl import MOORL
from sb3_moorl.offline import OfflineBuffer, load_minari_dataset


def test_every_transition_aligned(make_dataset, counter_episodes):
    env = CounterEnv()
    dataset = make_dataset("test/counter/aligned-v0", counter_episodes, env.observation_space, env.action_space)
    buffer = OfflineBuffer.from_minari(dataset, env.observation_space, env.action_space)

    n_steps = sum(len(e["rewards"]) for e in counter_episodes)
    assert buffer.size == n_steps
    # About one copy of the observations: T + 1 per episode, not 2 T
    assert buffer.observations.shape[0] == n_steps + len(counter_episodes)

    obs = buffer.observations[buffer.obs_index].numpy()
    next_obs = buffer.observations[buffer.obs_index + 1].numpy()
    seen = set()
    for i in range(buffer.size):
        episode, t = int(obs[i, 0]), int(obs[i, 1])
        seen.add((episode, t))
        source = counter_episodes[episode]
        length = len(source["rewards"])
        assert next_obs[i].tolist() == [episode, t + 1]
        assert buffer.rewards[i, 0].item() == pytest.approx(episode * 1000 + t)
        # actions were stored in [-2, 2]; the buffer holds them rescaled to [-1, 1] as SB3 does
        assert buffer.actions[i, 0].item() == pytest.approx(source["actions"][t, 0] / 2.0, abs=1e-6)
        # only the last step of a terminated episode is terminal; truncation is not
        terminal = t == length - 1 and bool(source["terminations"][-1])
        assert buffer.dones[i, 0].item() == float(terminal)
    assert seen == {(e, t) for e, source in enumerate(counter_episodes) for t in range(len(source["rewards"]))}
    assert buffer.observations.dtype == th.float32


def test_sample_shapes_and_device(make_dataset, counter_episodes):
    env = CounterEnv()
    dataset = make_dataset("test/counter/sample-v0", counter_episodes, env.observation_space, env.action_space)
    buffer = OfflineBuffer.from_minari(dataset, env.observation_space, env.action_space)
    th.manual_seed(0)
    batch = buffer.sample(64)
    assert batch.observations.shape == (64, 2)
    assert batch.next_observations.shape == (64, 2)
    assert batch.actions.shape == (64, 1)
    assert batch.rewards.shape == (64, 1) and batch.dones.shape == (64, 1)
    # next observation is always t + 1 of the same episode
    assert th.equal(batch.next_observations[:, 0], batch.observations[:, 0])
    assert th.equal(batch.next_observations[:, 1], batch.observations[:, 1] + 1)


def test_dict_observations(make_dataset):
    env = GoalEnv()
    episodes = rollout_episodes(env, n_episodes=4)
    dataset = make_dataset("test/goal/random-v0", episodes, env.observation_space, env.action_space)
    buffer = OfflineBuffer.from_minari(dataset, env.observation_space, env.action_space)
    assert isinstance(buffer.observations, dict)
    assert set(buffer.observations) == {"observation", "desired_goal"}
    start = 0
    for episode in episodes:
        length = len(episode["rewards"])
        index = buffer.obs_index[start : start + length]
        for key in ("observation", "desired_goal"):
            np.testing.assert_allclose(buffer.observations[key][index].numpy(), episode["observations"][key][:-1], rtol=1e-6)
            np.testing.assert_allclose(
                buffer.observations[key][index + 1].numpy(), episode["observations"][key][1:], rtol=1e-6
            )
        start += length
    batch = buffer.sample(8)
    assert batch.observations["observation"].shape == (8, 2)


def test_images_transposed_like_sb3(make_dataset):
    env = ImageEnv()
    episodes = rollout_episodes(env, n_episodes=2)
    dataset = make_dataset("test/image/random-v0", episodes, env.observation_space, env.action_space)
    model_space = VecTransposeImage.transpose_space(env.observation_space)
    buffer = OfflineBuffer.from_minari(dataset, model_space, env.action_space)
    assert buffer.observations.shape[1:] == (3, 36, 36)
    assert buffer.observations.dtype == th.uint8  # kept as bytes, SB3's preprocessing scales them
    first = buffer.observations[buffer.obs_index[3]]
    assert int(first[0, 0, 0]) == 3 and int(first[2, 5, 5]) == 7  # channel 0 holds t, channel 2 is constant


def test_missing_dataset_names_the_fix():
    with pytest.raises(FileNotFoundError, match=r"minari download nowhere/none/missing-v0.*MINARI_DATASETS_PATH"):
        load_minari_dataset("nowhere/none/missing-v0")


def test_a_missing_local_dataset_is_built_not_downloaded():
    """Minari's remote holds no ``local/`` dataset: `minari download local/...` would only fail again."""
    with pytest.raises(FileNotFoundError) as raised:
        load_minari_dataset("local/nowhere/missing-v0")
    said = str(raised.value)
    assert "Build it (`python -m sb3_moorl.datasets collect ...`) or copy it from the machine that built it" in said
    assert "MINARI_DATASETS_PATH" in said and "minari download" not in said and "download_dataset=True" not in said


def test_a_local_dataset_is_never_asked_of_minari_s_remote(monkeypatch):
    """With ``download=True`` too: no remote holds it, so no download attempt (offline: retries, then a network error)."""

    def download_dataset(dataset_id):
        raise AssertionError(f"asked the remote for {dataset_id}")

    monkeypatch.setattr(minari, "download_dataset", download_dataset)
    not_stored = r"'local/nowhere/missing-v0' is not in the local Minari store \(.*\)\. Build it"
    with pytest.raises(FileNotFoundError, match=not_stored):
        load_minari_dataset("local/nowhere/missing-v0", download=True)


def test_observation_shape_mismatch(make_dataset, counter_episodes):
    env = CounterEnv()
    dataset = make_dataset("test/counter/shape-v0", counter_episodes, env.observation_space, env.action_space)
    wrong = spaces.Box(-np.inf, np.inf, shape=(3,), dtype=np.float32)
    with pytest.raises(ValueError, match=r"Observation space mismatch.*shape=\(2,\).*shape=\(3,\)"):
        OfflineBuffer.from_minari(dataset, wrong, env.action_space)


def test_action_mismatch(make_dataset, counter_episodes):
    env = CounterEnv()
    dataset = make_dataset("test/counter/action-v0", counter_episodes, env.observation_space, env.action_space)
    with pytest.raises(ValueError, match=r"Action bounds mismatch"):
        OfflineBuffer.from_minari(dataset, env.observation_space, spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32))
    with pytest.raises(ValueError, match=r"Action space mismatch.*shape \(1,\).*shape \(2,\)"):
        OfflineBuffer.from_minari(dataset, env.observation_space, spaces.Box(-2.0, 2.0, shape=(2,), dtype=np.float32))


def test_discrete_action_dataset_is_refused(make_dataset, counter_episodes):
    env = CounterEnv()
    for episode in counter_episodes:
        episode["actions"] = np.zeros(len(episode["rewards"]), dtype=np.int64)
    dataset = make_dataset("test/counter/discrete-v0", counter_episodes, env.observation_space, spaces.Discrete(3))
    with pytest.raises(ValueError, match=r"Action space mismatch.*Discrete.*MOORL needs continuous \(Box\) actions"):
        OfflineBuffer.from_minari(dataset, env.observation_space, env.action_space)


def test_dict_keys_mismatch(make_dataset):
    env = GoalEnv()
    dataset = make_dataset("test/goal/keys-v0", rollout_episodes(env, 1), env.observation_space, env.action_space)
    other = spaces.Dict(
        {"observation": env.observation_space["observation"], "achieved_goal": env.observation_space["observation"]}
    )
    with pytest.raises(ValueError, match=r"Observation keys mismatch.*desired_goal.*achieved_goal"):
        OfflineBuffer.from_minari(dataset, other, env.action_space)
    with pytest.raises(ValueError, match=r"MultiInputPolicy"):
        OfflineBuffer.from_minari(dataset, env.observation_space["observation"], env.action_space)


def test_nan_is_an_error_and_data_is_untouched(make_dataset, counter_episodes):
    env = CounterEnv()
    counter_episodes[3]["rewards"][2] = np.nan
    counter_episodes[1]["observations"][0, 1] = np.inf
    dataset = make_dataset("test/counter/nan-v0", counter_episodes, env.observation_space, env.action_space)
    with pytest.raises(
        ValueError, match=r"(?s)episode 1: 1 non-finite.*observations.*episode 3: 1 non-finite.*rewards.*never changes"
    ):
        OfflineBuffer.from_minari(dataset, env.observation_space, env.action_space)
    # the dataset on disk still holds the NaN
    episode = next(iter(dataset.iterate_episodes([3])))
    assert np.isnan(episode.rewards[2])


def test_float64_beyond_float32_range_is_an_error(make_dataset, counter_episodes):
    """Finite float64 values that float32 cannot hold would become inf once stored: named, like NaN."""
    env = CounterEnv()
    wide_space = spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float64)
    for episode in counter_episodes:
        episode["observations"] = episode["observations"].astype(np.float64)
    counter_episodes[2]["observations"][1, 0] = -1e39
    counter_episodes[4]["rewards"] = counter_episodes[4]["rewards"].astype(np.float64)
    counter_episodes[4]["rewards"][0] = 1e300
    dataset = make_dataset("test/counter/wide-v0", counter_episodes, wide_space, env.action_space)
    with pytest.raises(
        ValueError,
        match=r"(?s)episode 2: 1 values in observations beyond float32's range.*episode 4: 1 values in rewards beyond",
    ):
        OfflineBuffer.from_minari(dataset, env.observation_space, env.action_space)
    # float64 values float32 can hold are read as before
    counter_episodes[2]["observations"][1, 0] = -1e30
    counter_episodes[4]["rewards"][0] = 1e30
    dataset = make_dataset("test/counter/wide-v1", counter_episodes, wide_space, env.action_space)
    buffer = OfflineBuffer.from_minari(dataset, env.observation_space, env.action_space)
    assert th.isfinite(buffer.observations).all() and th.isfinite(buffer.rewards).all()  # type: ignore[arg-type]


def _hand_made_dataset(
    dataset_id: str, episodes: list[dict], observation_space: spaces.Space, action_space: spaces.Space
) -> minari.MinariDataset:
    """Episodes in any spaces, written with Minari's own buffers, unchecked (the project's writer refuses bad ones)."""
    buffers = [EpisodeBuffer(id=i, **episode) for i, episode in enumerate(episodes)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # Minari's reminders of unset metadata
        return minari.create_dataset_from_buffers(
            dataset_id, buffers, observation_space=observation_space, action_space=action_space, data_format="hdf5"
        )


def _hand_made_counter_dataset(dataset_id: str, episodes: list[dict]) -> minari.MinariDataset:
    """Counter episodes written with Minari's own buffers, unchecked."""
    env = CounterEnv()
    return _hand_made_dataset(dataset_id, episodes, env.observation_space, env.action_space)


def test_termination_before_the_last_step_warns_and_is_kept(counter_episodes):
    """A hand-made episode flagged terminal mid-way: a warning names it; the flags are used as written."""
    env = CounterEnv()
    counter_episodes[3]["terminations"][2] = True  # episode 3 (7 steps) "terminates" at step 2, then goes on
    dataset = _hand_made_counter_dataset("test/counter/early-end-v0", counter_episodes)
    with pytest.warns(
        UserWarning, match=r"1 episode is terminated or truncated before the last step \(first: episode 3, step 2 of 7\)"
    ):
        buffer = OfflineBuffer.from_minari(dataset, env.observation_space, env.action_space)
    # episode 3 starts after 5 + 3 + 1 transitions; its step 2 is terminal, its step 3 is kept, non-terminal
    first = 5 + 3 + 1
    assert buffer.dones[first + 2, 0] == 1.0 and buffer.dones[first + 3, 0] == 0.0
    assert buffer.size == 5 + 3 + 1 + 7 + 4


def test_actions_out_of_bounds(make_dataset, counter_episodes):
    """The project's writer refuses them; a dataset written otherwise is refused when it is read."""
    env = CounterEnv()
    counter_episodes[0]["actions"][1, 0] = 2.5
    with pytest.raises(ValueError, match=r"Episode 0: actions: 1 values outside the action space's bounds.*step 1"):
        make_dataset("test/counter/bounds-v0", counter_episodes, env.observation_space, env.action_space)
    dataset = _hand_made_counter_dataset("test/counter/bounds-v0", counter_episodes)
    with pytest.raises(ValueError, match=r"episode 0: 1 action values outside"):
        OfflineBuffer.from_minari(dataset, env.observation_space, env.action_space)


def test_download_without_network_names_the_offline_ways(monkeypatch):
    class ConnectError(Exception):
        """What Minari's remote client (httpx) raises without network."""

    def unreachable(dataset_id: str, force_download: bool = False) -> None:
        raise ConnectError("[Errno -2] Name or service not known")

    monkeypatch.setattr(minari, "download_dataset", unreachable)
    monkeypatch.setattr(minari.storage.hosting, "download_dataset", unreachable)
    message = (
        r"(?s)Could not download offline dataset 'mujoco/hopper/medium-v0'.*ConnectError: \[Errno -2\]"
        r".*MINARI_DATASETS_PATH.*python -m sb3_moorl\.datasets collect"
    )
    with pytest.raises(ConnectionError, match=message):
        load_minari_dataset("mujoco/hopper/medium-v0", download=True)
    model = MOORL("MlpPolicy", "Pendulum-v1", offline_dataset="mujoco/hopper/medium-v0", download_dataset=True)
    with pytest.raises(ConnectionError, match=message):
        model.learn(10)


def test_episodes_beyond_the_stored_dataset(pendulum_dataset):
    subset = load_minari_dataset("test/pendulum/random-v0", episode_indices=[2, 0])
    assert subset.total_episodes == 2 and list(subset.episode_indices) == [2, 0]
    with pytest.raises(ValueError, match=r"up to episode 5, but the stored dataset has 3 episodes.*set_offline_dataset"):
        load_minari_dataset("test/pendulum/random-v0", episode_indices=[0, 5])


def test_per_step_arrays_of_another_length_are_named(counter_episodes):
    """A hand-made dataset whose actions or terminations do not match its rewards: one error naming each episode."""
    env = CounterEnv()
    counter_episodes[1]["actions"] = counter_episodes[1]["actions"][:-1]
    counter_episodes[3]["terminations"] = np.zeros(8, dtype=bool)
    dataset = _hand_made_counter_dataset("test/counter/lengths-v0", counter_episodes)
    with pytest.raises(
        ValueError, match=r"(?s)episode 1: 2 actions for 3 rewards.*episode 3: 8 terminations for 7 rewards.*never changes"
    ):
        OfflineBuffer.from_minari(dataset, env.observation_space, env.action_space)


def test_a_subset_with_no_episodes_names_the_filter(make_dataset, counter_episodes):
    env = CounterEnv()
    dataset = make_dataset("test/counter/empty-v0", counter_episodes, env.observation_space, env.action_space)
    empty = dataset.filter_episodes(lambda episode: episode.rewards.sum() > 1e9)
    assert empty.total_episodes == 0
    with pytest.raises(ValueError, match=r"'test/counter/empty-v0' has no transitions \(0 episodes\).*filter_episodes"):
        OfflineBuffer.from_minari(empty, env.observation_space, env.action_space)
    with pytest.raises(ValueError, match=r"has no transitions"):
        MOORL("MlpPolicy", env, offline_dataset=empty, learning_starts=0).learn(1)


@pytest.mark.parametrize("offset", [-1, 1])
def test_metadata_step_count_that_disagrees_with_the_episodes(make_dataset, counter_episodes, offset):
    """A copy whose metadata.json says one step fewer or more than its episodes hold: an error, never a short buffer."""
    env = CounterEnv()
    dataset_id = "test/counter/metadata-v0"
    n_steps = make_dataset(dataset_id, counter_episodes, env.observation_space, env.action_space).total_steps
    metadata_file = os.path.join(dataset_path(dataset_id), "data", "metadata.json")
    with open(metadata_file) as file:
        metadata = json.load(file)
    metadata["total_steps"] = n_steps + offset
    with open(metadata_file, "w") as file:
        json.dump(metadata, file)
    dataset = minari.load_dataset(dataset_id)
    assert dataset.total_steps == n_steps + offset
    if offset < 0:
        said = f"holds more steps than its metadata says \\({n_steps - 1}\\)"
    else:
        said = f"holds {n_steps} steps, its metadata says {n_steps + 1}"
    with pytest.raises(ValueError, match=rf"'{dataset_id}' {said}\. Its files disagree.*minari download {dataset_id}"):
        OfflineBuffer.from_minari(dataset, env.observation_space, env.action_space)


def _integer_episodes(rows: list[list[int]], dtype: type) -> list[dict]:
    n_steps = len(rows) - 1
    return [
        {
            "observations": np.asarray(rows, dtype=dtype),
            "actions": np.zeros((n_steps, 1), dtype=np.float32),
            "rewards": np.zeros(n_steps),
            "terminations": np.zeros(n_steps, dtype=bool),
            "truncations": np.eye(1, n_steps, n_steps - 1, dtype=bool)[0],
        }
    ]


def test_integers_the_environments_dtype_cannot_hold_are_an_error_not_wrapped():
    """uint16 data in a uint8 space: 300 would be stored as 44 (300 mod 256); refused with the count, never wrapped."""
    env_space = spaces.Box(0, 255, shape=(4,), dtype=np.uint8)
    action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
    wide_space = spaces.Box(0, 65535, shape=(4,), dtype=np.uint16)
    rows = [[300, 256, 1000, 7], [1, 2, 3, 4], [0, 255, 65535, 9]]
    dataset = _hand_made_dataset("test/integers/wide-v0", _integer_episodes(rows, np.uint16), wide_space, action_space)
    with pytest.raises(ValueError, match=r"episode 0: 4 values in observations outside uint8's range \[0, 255\].*wrap"):
        OfflineBuffer.from_minari(dataset, env_space, action_space)
    # values of a wider dtype that the environment's dtype holds are read exactly
    rows = [[0, 1, 254, 255], [1, 2, 3, 4], [9, 8, 7, 6]]
    dataset = _hand_made_dataset("test/integers/fits-v0", _integer_episodes(rows, np.uint16), wide_space, action_space)
    buffer = OfflineBuffer.from_minari(dataset, env_space, action_space)
    assert buffer.observations.dtype == th.uint8
    assert buffer.observations.tolist() == rows
    # uint8 into int8 (a signed space) wraps 200 to -56 the same way
    signed_space = spaces.Box(-128, 127, shape=(4,), dtype=np.int8)
    unsigned = _integer_episodes([[200, 0, 0, 0]] * 3, np.uint8)
    dataset = _hand_made_dataset("test/integers/unsigned-v0", unsigned, env_space, action_space)
    with pytest.raises(ValueError, match=r"episode 0: 3 values in observations outside int8's range \[-128, 127\]"):
        OfflineBuffer.from_minari(dataset, signed_space, action_space)


@pytest.mark.parametrize("flag", ["terminations", "truncations"])
def test_flags_other_than_0_and_1_are_an_error(counter_episodes, flag):
    """NaN or 0.5 as a done would weigh (or poison) the bootstrap silently: named, as NaN rewards are."""
    env = CounterEnv()
    counter_episodes[1][flag] = np.array([0.0, np.nan, 1.0])
    counter_episodes[3][flag] = np.full(7, 0.5)
    dataset = _hand_made_counter_dataset(f"test/counter/flags-{flag}-v0", counter_episodes)
    with pytest.raises(
        ValueError,
        match=rf"(?s)episode 1: 1 {flag} other than 0 and 1 \(first: nan\).*episode 3: 7 {flag} other than 0 and 1 "
        r"\(first: 0.5\).*never changes",
    ):
        OfflineBuffer.from_minari(dataset, env.observation_space, env.action_space)
    # 0 / 1 floats are booleans written as numbers: read as the flags they are
    counter_episodes[1][flag] = np.array([0.0, 0.0, 1.0])
    counter_episodes[3][flag] = np.eye(1, 7, 6)[0]
    dataset = _hand_made_counter_dataset(f"test/counter/flags-{flag}-v1", counter_episodes)
    OfflineBuffer.from_minari(dataset, env.observation_space, env.action_space)


def test_per_step_arrays_of_another_shape_are_named(counter_episodes):
    """Rewards of shape (T, 1) (Minari writes them): the dataset, episode, array and the shape expected, not numpy's."""
    env = CounterEnv()
    counter_episodes[2]["rewards"] = counter_episodes[2]["rewards"].reshape(-1, 1)
    counter_episodes[4]["terminations"] = counter_episodes[4]["terminations"].reshape(-1, 1)
    dataset = _hand_made_counter_dataset("test/counter/shapes-v0", counter_episodes)
    with pytest.raises(
        ValueError,
        match=r"(?s)episode 2: rewards of shape \(1, 1\); Minari stores one value a step, of shape \(1,\)"
        r".*episode 4: terminations of shape \(4, 1\).*of shape \(4,\)",
    ):
        OfflineBuffer.from_minari(dataset, env.observation_space, env.action_space)


def test_a_data_file_cut_short_names_its_dataset(make_dataset, counter_episodes):
    """A copy cut short: h5py's error, with the dataset it belongs to and the fix."""
    env = CounterEnv()
    dataset_id = "test/counter/cut-short-v0"
    make_dataset(dataset_id, counter_episodes, env.observation_space, env.action_space)
    data_file = os.path.join(dataset_path(dataset_id), "data", "main_data.hdf5")
    with open(data_file, "rb") as file:
        head = file.read(os.path.getsize(data_file) // 2)
    with open(data_file, "wb") as file:  # this test's own copy, in its own store
        file.write(head)
    dataset = minari.load_dataset(dataset_id)
    with pytest.raises(OSError, match=rf"'{dataset_id}': its data file .* cannot be read .*minari download {dataset_id}"):
        OfflineBuffer.from_minari(dataset, env.observation_space, env.action_space)
    # a local/ dataset (built here, on no remote): rebuilt, not downloaded
    local_id = "local/counter/cut-short-v0"
    make_dataset(local_id, counter_episodes, env.observation_space, env.action_space)
    local_file = os.path.join(dataset_path(local_id), "data", "main_data.hdf5")
    with open(local_file, "wb") as file:
        file.write(head)
    rebuild = r"cannot be read .*: build it \(`python -m sb3_moorl\.datasets collect \.\.\.`\)"
    with pytest.raises(OSError, match=rebuild) as raised:
        OfflineBuffer.from_minari(minari.load_dataset(local_id), env.observation_space, env.action_space)
    assert "minari download" not in str(raised.value)

"""MOORL saves its replay buffer's filled rows only, and every loader reads it back as SB3 saved it (issue #18)."""

import os
from typing import Any

import gymnasium as gym
import gymnasium_robotics
import numpy as np
import pytest
from conftest import GoalEnv
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.buffers import DictReplayBuffer, NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.save_util import load_from_pkl, save_to_pkl

from sb3_moorl import MOORL
from sb3_moorl.checkpoints import CompactReplayBuffer

gym.register_envs(gymnasium_robotics)

# No gradient step: the tests look at what rollout collection stored
COLLECT = dict(batch_size=16, learning_starts=10**6, buffer_size=5000, policy_kwargs=dict(net_arch=[16]), seed=0)


def _assert_same_buffer(loaded: ReplayBuffer, saved: ReplayBuffer) -> None:
    assert type(loaded) is type(saved)
    assert loaded.__dict__.keys() - {"env"} == saved.__dict__.keys() - {"env"}
    for name, value in saved.__dict__.items():
        if name == "env":
            continue
        other = loaded.__dict__[name]
        if isinstance(value, dict) and value and isinstance(next(iter(value.values())), np.ndarray):
            assert value.keys() == other.keys(), name
            for key in value:
                assert other[key].dtype == value[key].dtype and np.array_equal(other[key], value[key]), (name, key)
        elif isinstance(value, np.ndarray):
            assert other.dtype == value.dtype and np.array_equal(other, value), name
        else:
            assert other == value, name


def _pointmaze_her() -> tuple[str, Any, dict[str, Any]]:
    options = dict(replay_buffer_class=HerReplayBuffer, replay_buffer_kwargs=dict(n_sampled_goal=2))
    return "MultiInputPolicy", gym.make("PointMaze_UMaze-v3", max_episode_steps=30), options


BUFFERS = {
    "replay": lambda: ("MlpPolicy", "Pendulum-v1", {}),
    "two_envs": lambda: ("MlpPolicy", "Pendulum-v1", {"n_envs": 2}),
    "optimize_memory_usage": lambda: (
        "MlpPolicy",
        "Pendulum-v1",
        {"optimize_memory_usage": True, "replay_buffer_kwargs": {"handle_timeout_termination": False}},
    ),
    "n_step": lambda: ("MlpPolicy", "Pendulum-v1", {"n_steps": 3}),
    "dict": lambda: ("MultiInputPolicy", GoalEnv(), {}),
    "her": _pointmaze_her,
}
BUFFER_CLASSES = {"n_step": NStepReplayBuffer, "dict": DictReplayBuffer, "her": HerReplayBuffer}


@pytest.mark.parametrize("kind", list(BUFFERS))
def test_replay_buffer_saved_compact_and_read_back_whole(kind, tmp_path):
    policy, env, options = BUFFERS[kind]()
    n_envs = options.pop("n_envs", 1)
    if n_envs > 1:
        env = make_vec_env(env, n_envs=n_envs, seed=0)
    model = MOORL(policy, env, **{**COLLECT, **options})
    model.learn(250)
    buffer = model.replay_buffer
    assert isinstance(buffer, BUFFER_CLASSES.get(kind, ReplayBuffer)) and not buffer.full and buffer.pos > 0
    model.save_replay_buffer(tmp_path / "compact.pkl")
    save_to_pkl(tmp_path / "sb3.pkl", buffer)  # what SB3's OffPolicyAlgorithm.save_replay_buffer writes
    # 250 steps of a 5000-row buffer: a small fraction of the whole
    assert os.path.getsize(tmp_path / "compact.pkl") < 0.2 * os.path.getsize(tmp_path / "sb3.pkl")

    # pickle.load gives back the buffer itself at full size (rows past pos are zeros as SB3 allocates them)
    _assert_same_buffer(load_from_pkl(tmp_path / "compact.pkl"), buffer)
    # MOORL and SB3's own algorithms load it as one of SB3's files, and go on storing transitions
    model.save(tmp_path / "model.zip")
    loaded = MOORL.load(tmp_path / "model.zip", env=model.get_env())
    loaded.load_replay_buffer(tmp_path / "compact.pkl")
    if kind != "her":  # HerReplayBuffer.load truncates the unfinished episode, as for SB3's files
        _assert_same_buffer(loaded.replay_buffer, buffer)  # type: ignore[arg-type]
    loaded.learn(30, reset_num_timesteps=False)
    assert loaded.replay_buffer.pos == buffer.pos + 30 // n_envs  # type: ignore[union-attr]
    if kind in ("replay", "dict"):
        sac = SAC(policy, model.get_env(), buffer_size=5000, learning_starts=10**6)
        sac.load_replay_buffer(tmp_path / "compact.pkl")
        _assert_same_buffer(sac.replay_buffer, buffer)  # type: ignore[arg-type]


def test_full_replay_buffer_saved_as_sb3_saves_it(tmp_path):
    model = MOORL("MlpPolicy", "Pendulum-v1", **{**COLLECT, "buffer_size": 100})
    model.learn(130)
    assert model.replay_buffer is not None and model.replay_buffer.full
    model.save_replay_buffer(tmp_path / "compact.pkl")
    save_to_pkl(tmp_path / "sb3.pkl", model.replay_buffer)
    assert abs(os.path.getsize(tmp_path / "compact.pkl") - os.path.getsize(tmp_path / "sb3.pkl")) < 1000
    _assert_same_buffer(load_from_pkl(tmp_path / "compact.pkl"), model.replay_buffer)


def test_rows_written_before_a_reset_are_kept(tmp_path):
    """Only rows that are all zeros are cut: after reset() the rows past pos still hold the old transitions."""
    model = MOORL("MlpPolicy", "Pendulum-v1", **COLLECT)
    model.learn(250)
    assert model.replay_buffer is not None
    model.replay_buffer.reset()
    model.learn(30, reset_num_timesteps=False)
    assert model.replay_buffer.pos == 30 and model.replay_buffer.observations[200].any()
    model.save_replay_buffer(tmp_path / "compact.pkl")
    _assert_same_buffer(load_from_pkl(tmp_path / "compact.pkl"), model.replay_buffer)


def test_unreadable_replay_buffer_file_refused(tmp_path):
    model = MOORL("MlpPolicy", "Pendulum-v1", **COLLECT)
    model.learn(60)
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    own_buffer = model.replay_buffer
    (tmp_path / "garbage.pkl").write_bytes(b"this is not a pickle")
    (tmp_path / "truncated.pkl").write_bytes((tmp_path / "buffer.pkl").read_bytes()[:1000])
    for name in ("garbage.pkl", "truncated.pkl"):
        message = rf"{name} cannot be read .*truncated or not a pickle\. Load a complete file written by save_replay_buffer"
        with pytest.raises(ValueError, match=message):
            model.load_replay_buffer(tmp_path / name)
        assert model.replay_buffer is own_buffer
    # SB3's own check, after it has set the buffer: the model keeps its own one all the same
    save_to_pkl(tmp_path / "not_a_buffer.pkl", {"observations": []})
    with pytest.raises(AssertionError, match="must inherit from ReplayBuffer"):
        model.load_replay_buffer(tmp_path / "not_a_buffer.pkl")
    assert model.replay_buffer is own_buffer


@pytest.mark.parametrize(
    "other, message",
    [
        ("MountainCarContinuous-v0", r"observation space Box\(.*\(3,\).* where the model has Box\(.*\(2,\)"),
        ("two_pendulums", r"number of environments 2 where the model has 1"),
        # the same observations, other action bounds: only the action space differs
        ("rescaled_actions", r"action space Box\(-2\.0, 2\.0.* where the model has Box\(-1\.0, 1\.0"),
        ("n_step", r"n-step returns \(n_steps, gamma\) \(1, 0\.99\) where the model has \(3, 0\.99\)"),
    ],
)
def test_replay_buffer_of_another_environment_refused(other, message, tmp_path):
    env = make_vec_env("Pendulum-v1", n_envs=2) if other == "two_pendulums" else "Pendulum-v1"
    filled = MOORL("MlpPolicy", env, **COLLECT)
    filled.learn(60)
    filled.save_replay_buffer(tmp_path / "buffer.pkl")
    if other == "n_step":
        model = MOORL("MlpPolicy", "Pendulum-v1", n_steps=3, **COLLECT)
    elif other == "rescaled_actions":
        model = MOORL("MlpPolicy", gym.wrappers.RescaleAction(gym.make("Pendulum-v1"), -1.0, 1.0), **COLLECT)
    else:
        model = MOORL("MlpPolicy", "Pendulum-v1" if other == "two_pendulums" else other, **COLLECT)
    own_buffer = model.replay_buffer
    with pytest.raises(ValueError, match=rf"buffer\.pkl was filled by another environment or model: its {message}.*\. Load"):
        model.load_replay_buffer(tmp_path / "buffer.pkl")
    assert model.replay_buffer is own_buffer


@pytest.mark.parametrize("kind", list(BUFFERS))
def test_replay_buffer_loaded_into_a_model_without_one(kind, tmp_path):
    """Issue #36: SB3 loads a buffer after `del model.replay_buffer` (its HER save/load tests); MOORL does too."""
    policy, env, options = BUFFERS[kind]()
    n_envs = options.pop("n_envs", 1)
    if n_envs > 1:
        env = make_vec_env(env, n_envs=n_envs, seed=0)
    model = MOORL(policy, env, **{**COLLECT, **options})
    model.learn(100)
    saved = model.replay_buffer
    assert saved is not None
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    del model.replay_buffer
    model.load_replay_buffer(tmp_path / "buffer.pkl")
    assert isinstance(model.replay_buffer, BUFFER_CLASSES.get(kind, ReplayBuffer))
    if kind != "her":  # HerReplayBuffer.load truncates the unfinished episode
        _assert_same_buffer(model.replay_buffer, saved)
    pos = model.replay_buffer.pos
    model.learn(20, reset_num_timesteps=False)  # and it goes on storing and training on transitions
    assert model.replay_buffer.pos == pos + 20 // n_envs


def test_replay_buffer_of_another_environment_refused_by_a_model_without_one(tmp_path):
    """The checks against the model (spaces, number of environments) hold with no buffer to compare with."""
    filled = MOORL("MlpPolicy", "MountainCarContinuous-v0", **COLLECT)
    filled.learn(60)
    filled.save_replay_buffer(tmp_path / "buffer.pkl")
    model = MOORL("MlpPolicy", "Pendulum-v1", **COLLECT)
    del model.replay_buffer
    with pytest.raises(ValueError, match=r"filled by another environment or model: its observation space"):
        model.load_replay_buffer(tmp_path / "buffer.pkl")
    assert "replay_buffer" not in model.__dict__  # as it was: no buffer, not the refused one
    (tmp_path / "garbage.pkl").write_bytes(b"this is not a pickle")
    with pytest.raises(ValueError, match="cannot be read"):
        model.load_replay_buffer(tmp_path / "garbage.pkl")
    assert "replay_buffer" not in model.__dict__


def test_next_observations_shared_with_the_next_row_are_pickled_once(tmp_path):
    """Issue #35: within an episode the next observation is the next row's observation; the file holds it once."""
    model = MOORL("MlpPolicy", gym.make("Pendulum-v1", max_episode_steps=100), **COLLECT)
    model.learn(250)
    buffer = model.replay_buffer
    assert buffer is not None and buffer.pos == 250
    _, (_, state, _, _, shared) = CompactReplayBuffer(buffer).__reduce__()
    # the next observations kept: the two episode ends (rows 99, 199: the terminal observation, then a reset), the
    # newest row (its successor is not written yet) and row 250 (kept for optimize_memory_usage, unwritten here)
    assert state["next_observations"].shape == (4, 3) and len(shared) == 1
    ((key, mask),) = shared
    assert key is None and mask.shape == (251, 1) and np.flatnonzero(~mask[:, 0]).tolist() == [99, 199, 249, 250]
    model.save_replay_buffer(tmp_path / "shared.pkl")
    _assert_same_buffer(load_from_pkl(tmp_path / "shared.pkl"), buffer)


def test_shared_next_observations_come_back_bit_for_bit(tmp_path):
    """Rows are compared by their bits: -0.0 is not 0.0, and a NaN row is shared with the same NaN bits."""
    buffer = ReplayBuffer(10, gym.spaces.Box(-np.inf, np.inf, (2,)), gym.spaces.Box(-1, 1, (1,)))
    observations = np.arange(16, dtype=np.float32).reshape(8, 2)
    observations[3] = [-0.0, np.nan]
    for i in range(7):
        next_observation = observations[i + 1].copy()
        if i == 2:
            next_observation[0] = 0.0  # +0.0 where the next row holds -0.0: equal values, other bits
        buffer.add(observations[i], next_observation, np.zeros(1), np.zeros(1), np.zeros(1), [{}])
    save_to_pkl(tmp_path / "buffer.pkl", CompactReplayBuffer(buffer))
    loaded = load_from_pkl(tmp_path / "buffer.pkl")
    _assert_same_buffer_bits(loaded, buffer)
    assert not np.signbit(loaded.next_observations[2, 0, 0]) and np.isnan(loaded.next_observations[2, 0, 1])


def test_a_file_written_before_shared_next_observations_still_loads():
    """Files written before issue #35 call restore_replay_buffer without `shared`."""
    from sb3_moorl.checkpoints import restore_replay_buffer

    model = MOORL("MlpPolicy", "Pendulum-v1", **COLLECT)
    model.learn(60)
    buffer = model.replay_buffer
    assert buffer is not None
    state = {
        name: value[:61] if isinstance(value, np.ndarray) and len(value) == 5000 else value
        for name, value in vars(buffer).items()
    }
    cut = [(name, None) for name, value in vars(buffer).items() if isinstance(value, np.ndarray) and len(value) == 5000]
    _assert_same_buffer(restore_replay_buffer(type(buffer), state, 5000, cut), buffer)


def _assert_same_buffer_bits(loaded: ReplayBuffer, saved: ReplayBuffer) -> None:
    for name in ("observations", "next_observations", "actions", "rewards", "dones"):
        a, b = getattr(loaded, name), getattr(saved, name)
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), name


def test_an_n_step_buffer_loaded_into_a_model_without_one_resets_the_offline_returns(pendulum_dataset, tmp_path):
    """The offline returns follow the online buffer's (issue #15): loading a 3-step buffer where a 1-step one was
    deleted makes the offline buffer be read again with 3-step returns, not keep its 1-step ones."""
    filled = MOORL("MlpPolicy", "Pendulum-v1", n_steps=3, **COLLECT)
    filled.learn(60)
    filled.save_replay_buffer(tmp_path / "n_step.pkl")
    model = MOORL("MlpPolicy", "Pendulum-v1", offline_dataset=pendulum_dataset, **COLLECT)
    model.learn(20)
    assert model.offline_buffer is not None and model.offline_buffer.n_steps == 1
    del model.replay_buffer
    model.load_replay_buffer(tmp_path / "n_step.pkl")
    assert model.offline_buffer is None
    model.learn(20, reset_num_timesteps=False)
    assert model.offline_buffer is not None and (model.offline_buffer.n_steps, model.offline_buffer.gamma) == (3, 0.99)

    # the same returns: the offline buffer is kept
    same = MOORL("MlpPolicy", "Pendulum-v1", offline_dataset=pendulum_dataset, n_steps=3, **COLLECT)
    same.learn(20)
    offline = same.offline_buffer
    del same.replay_buffer
    same.load_replay_buffer(tmp_path / "n_step.pkl")
    assert same.offline_buffer is offline

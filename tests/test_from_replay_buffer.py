"""
An SB3 replay buffer as a Minari dataset (issue #38): ``python -m sb3_moorl.datasets from-replay-buffer``.

Every test fills a buffer by rollout collection alone (``learning_starts=10**6``: no gradient step), in an environment
wrapped by ``TransitionRecorder``, which records what the environment saw: the episodes a rollout of the same steps
records. The dataset must hold those, transition by transition, and MOORL's ``OfflineBuffer`` must read back the
buffer's own rows (observations, rescaled actions, rewards, next observations, terminations).
"""

import hashlib
from typing import Any

import gymnasium as gym
import minari
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer
from stable_baselines3.common.save_util import load_from_pkl, save_to_pkl
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_moorl import MOORL
from sb3_moorl.datasets import (
    COLLECTION_METADATA_KEY,
    DatasetExistsError,
    TransitionRecorder,
    dataset_exists,
    dataset_from_replay_buffer,
    get_reference_scores,
)
from sb3_moorl.datasets.__main__ import build_parser, main
from sb3_moorl.offline import OfflineBuffer


class EndsEnv(gym.Env):
    """Observations encode (episode, t); odd episodes terminate at t = 3, the others are truncated at 5 (TimeLimit)."""

    observation_space = spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float32)
    action_space = spaces.Box(-2.0, 2.0, shape=(1,), dtype=np.float32)

    def __init__(self) -> None:
        self.episode, self.t = -1, 0

    def _obs(self) -> np.ndarray:
        return np.array([self.episode, self.t], dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.episode, self.t = self.episode + 1, 0
        return self._obs(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.t += 1
        return self._obs(), float(action[0]), self.episode % 2 == 1 and self.t == 3, False, {}


ENDS = "sb3_moorl_tests/ReplayEnds-v0"
GOAL = "sb3_moorl_tests/ReplayGoal-v0"
IMAGE = "sb3_moorl_tests/ReplayImage-v0"
gym.register(ENDS, entry_point=f"{__name__}:EndsEnv", max_episode_steps=5)
gym.register(GOAL, entry_point="conftest:GoalEnv")  # Dict observations; truncated at 30 steps by itself
gym.register(IMAGE, entry_point="conftest:ImageEnv")  # 36 x 36 x 3 uint8 images, SB3 stores them channel-first
PENDULUM_20 = {"max_episode_steps": 20}

# No gradient step: the tests look at what rollout collection stored
COLLECT = dict(learning_starts=10**6, buffer_size=1000, policy_kwargs=dict(net_arch=[16]), seed=0, device="cpu")


def _collect(
    env_id: str, steps: int, env_kwargs: dict[str, Any] | None = None, n_envs: int = 1, algo: Any = SAC, **kwargs: Any
) -> tuple[Any, list[TransitionRecorder]]:
    """A model whose buffer holds ``steps`` steps per environment, and the recorders of what its environments saw."""
    recorders = [TransitionRecorder(gym.make(env_id, **(env_kwargs or {}))) for _ in range(n_envs)]
    env = DummyVecEnv([lambda recorder=recorder: recorder for recorder in recorders])  # type: ignore[misc]
    is_dict = isinstance(recorders[0].observation_space, spaces.Dict)
    policy = "MultiInputPolicy" if is_dict else "CnnPolicy" if env_id == IMAGE else "MlpPolicy"
    model = algo(policy, env, **{**COLLECT, **kwargs})
    model.learn(steps * n_envs)
    return model, recorders


def _episodes(dataset_id: str) -> list[Any]:
    return list(minari.load_dataset(dataset_id).iterate_episodes())


def _assert_same_observations(found: Any, expected: Any) -> None:
    if isinstance(expected, dict):
        assert found.keys() == expected.keys()
        for key in expected:
            _assert_same_observations(found[key], expected[key])
        return
    assert found.dtype == expected.dtype and np.array_equal(found, expected)


def _assert_same_episodes(dataset_id: str, expected: list[dict[str, Any]]) -> None:
    """The dataset's episodes, transition by transition, are the recorded ones (actions: float32 rescaling round-off)."""
    episodes = _episodes(dataset_id)
    assert [len(episode.rewards) for episode in episodes] == [len(episode["rewards"]) for episode in expected]
    for episode, recorded in zip(episodes, expected, strict=True):
        _assert_same_observations(episode.observations, recorded["observations"])
        np.testing.assert_allclose(episode.actions, recorded["actions"], atol=1e-5)
        np.testing.assert_allclose(episode.rewards, recorded["rewards"], rtol=1e-6)
        assert np.array_equal(episode.terminations, recorded["terminations"])
        assert np.array_equal(episode.truncations, recorded["truncations"])


def _recorded(recorders: list[TransitionRecorder]) -> list[dict[str, Any]]:
    """What the environments saw: environment 0's episodes, then environment 1's, as the dataset orders them."""
    return [episode for recorder in recorders for episode in recorder.episodes()]


def _buffer_rows(buffer: ReplayBuffer) -> list[tuple[int, int]]:
    """(row, env) of every transition in the buffer, environment after environment, oldest first."""
    size, pos = buffer.buffer_size, buffer.pos
    rows = [*range(pos, size), *range(pos)] if buffer.full else list(range(pos))
    return [(row, env) for env in range(buffer.n_envs) for row in rows]


def _assert_offline_buffer_reads_the_buffer(dataset_id: str, model: Any) -> None:
    """MOORL's offline buffer of the dataset holds the replay buffer's transitions, row by row, as SB3 samples them."""
    buffer = model.replay_buffer
    offline = OfflineBuffer.from_minari(minari.load_dataset(dataset_id), model.observation_space, model.action_space)
    where = _buffer_rows(buffer)
    assert len(offline) == len(where)
    samples = offline._get_samples(th.arange(len(offline)))
    rows, envs = np.array([row for row, _ in where]), np.array([env for _, env in where])

    def assert_rows(found: Any, stored: Any) -> None:
        if isinstance(stored, dict):
            for key in stored:
                assert_rows(found[key], stored[key])
            return
        expected = stored[rows, envs]
        np.testing.assert_array_equal(found.numpy(), expected.astype(found.numpy().dtype).reshape(found.shape))

    assert_rows(samples.observations, buffer.observations)
    assert_rows(samples.next_observations, buffer.next_observations)
    np.testing.assert_allclose(samples.actions.numpy(), buffer.actions[rows, envs], atol=1e-6)  # SB3's [-1, 1] actions
    np.testing.assert_array_equal(samples.rewards.numpy()[:, 0], buffer.rewards[rows, envs])
    # SB3's samples: dones * (1 - timeouts), a truncation is bootstrapped
    terminations = buffer.dones[rows, envs] * (1 - buffer.timeouts[rows, envs])
    np.testing.assert_array_equal(samples.dones.numpy()[:, 0], terminations)


def _collection(dataset_id: str) -> dict[str, Any]:
    return minari.load_dataset(dataset_id).storage.metadata[COLLECTION_METADATA_KEY]


def _digest(path: Any) -> str:
    with open(path, "rb") as file:
        return hashlib.sha256(file.read()).hexdigest()


@pytest.mark.parametrize("saved_by", ["sac", "moorl"])
def test_replay_buffer(saved_by, tmp_path, capsys):
    algo = SAC if saved_by == "sac" else MOORL
    model, recorders = _collect("Pendulum-v1", 50, PENDULUM_20, algo=algo)
    path = tmp_path / "buffer.pkl"
    model.save_replay_buffer(path)  # SAC: SB3's plain pickle; MOORL: its compact one
    digest = _digest(path)
    args = ["from-replay-buffer", str(path), "--env", "Pendulum-v1", "--env-kwargs", '{"max_episode_steps": 20}']
    main([*args, "--dataset-id", "test/pendulum/buffer-v0", "--ref-min-score", "-1200", "--ref-max-score", "-150"])
    assert "episodes / steps: 3 / 50" in capsys.readouterr().out
    assert _digest(path) == digest  # only read

    # Two timeouts, then the episode in progress, marked truncated
    _assert_same_episodes("test/pendulum/buffer-v0", _recorded(recorders))
    _assert_offline_buffer_reads_the_buffer("test/pendulum/buffer-v0", model)
    collection = _collection("test/pendulum/buffer-v0")
    assert collection["cut_episodes"] == [2] and collection["split_episodes"] == []
    assert collection["replay_buffer"]["class"] == "ReplayBuffer" and collection["replay_buffer"]["path"] == str(path)
    assert get_reference_scores("test/pendulum/buffer-v0") == (-1200.0, -150.0)
    dataset = minari.load_dataset("test/pendulum/buffer-v0")
    assert dataset.env_spec is not None and dataset.env_spec.max_episode_steps == 20

    # An existing id: an error naming --overwrite, then replaced with it
    with pytest.raises(SystemExit):
        main([*args, "--dataset-id", "test/pendulum/buffer-v0", "--quiet"])
    assert "--overwrite" in capsys.readouterr().err
    main([*args, "--dataset-id", "test/pendulum/buffer-v0", "--quiet", "--overwrite"])
    assert minari.load_dataset("test/pendulum/buffer-v0").storage.metadata.get("ref_max_score") is None


def test_dict_replay_buffer():
    model, recorders = _collect(GOAL, 70)
    assert isinstance(model.replay_buffer, DictReplayBuffer)
    # --ref-max-score alone: the random return is measured, as `collect` measures it
    dataset_from_replay_buffer(model.replay_buffer, GOAL, "test/goal/buffer-v0", ref_max_score=0.0, ref_random_episodes=2)
    _assert_same_episodes("test/goal/buffer-v0", _recorded(recorders))
    _assert_offline_buffer_reads_the_buffer("test/goal/buffer-v0", model)
    ref_min_score, ref_max_score = get_reference_scores("test/goal/buffer-v0")
    assert ref_max_score == 0.0 and -30.0 * 10 < ref_min_score < 0.0  # 2 random episodes of 30 steps


def test_two_environments_are_two_streams():
    model, recorders = _collect("Pendulum-v1", 30, PENDULUM_20, n_envs=2)
    assert model.replay_buffer.n_envs == 2
    dataset_from_replay_buffer(model.replay_buffer, "Pendulum-v1", "test/pendulum/two-v0", env_kwargs=PENDULUM_20, verbose=0)
    _assert_same_episodes("test/pendulum/two-v0", _recorded(recorders))
    _assert_offline_buffer_reads_the_buffer("test/pendulum/two-v0", model)
    collection = _collection("test/pendulum/two-v0")
    assert [(s["first_episode"], s["n_episodes"], s["n_steps"]) for s in collection["streams"]] == [(0, 2, 30), (2, 2, 30)]
    assert collection["cut_episodes"] == [1, 3]


def _flat(episodes: list[Any]) -> dict[str, np.ndarray]:
    """Transitions of episodes, one after another: obs, next obs, action, reward, termination, truncation."""

    def get(episode: Any, name: str) -> Any:
        return episode[name] if isinstance(episode, dict) else getattr(episode, name)

    return {
        "obs": np.concatenate([get(e, "observations")[:-1] for e in episodes]),
        "next_obs": np.concatenate([get(e, "observations")[1:] for e in episodes]),
        "actions": np.concatenate([get(e, "actions") for e in episodes]),
        "rewards": np.concatenate([get(e, "rewards") for e in episodes]),
        "terminations": np.concatenate([get(e, "terminations") for e in episodes]),
        "truncations": np.concatenate([get(e, "truncations") for e in episodes]),
    }


@pytest.mark.parametrize("optimize_memory_usage", [False, True])
def test_a_wrapped_buffer_starts_at_its_oldest_row(optimize_memory_usage):
    options: dict[str, Any] = {"buffer_size": 32}
    env_kwargs = PENDULUM_20
    if optimize_memory_usage:  # SB3 needs handle_timeout_termination=False; no episode end in 50 steps
        options.update(optimize_memory_usage=True, replay_buffer_kwargs={"handle_timeout_termination": False})
        env_kwargs = {"max_episode_steps": 200}
    model, recorders = _collect("Pendulum-v1", 50, env_kwargs, **options)
    assert model.replay_buffer.full and model.replay_buffer.pos == 50 - 32
    dataset_from_replay_buffer(
        model.replay_buffer, "Pendulum-v1", "test/pendulum/wrapped-v0", env_kwargs=env_kwargs, verbose=0
    )
    episodes = _episodes("test/pendulum/wrapped-v0")
    found, recorded = _flat(episodes), _flat(recorders[0].episodes())
    # The newest 32 transitions; with optimize_memory_usage the oldest row's observation was overwritten: 31
    kept = 31 if optimize_memory_usage else 32
    for name, values in found.items():
        expected = recorded[name][-kept:]
        if name in ("actions", "rewards"):
            np.testing.assert_allclose(values, expected, atol=1e-5)
        elif name == "truncations":
            assert np.array_equal(values, [*expected[:-1].tolist(), True])  # the episode in progress is cut
        else:
            assert np.array_equal(values, expected), name
    collection = _collection("test/pendulum/wrapped-v0")
    if optimize_memory_usage:
        assert [len(e.rewards) for e in episodes] == [31] and collection["cut_episodes"] == [0]
        assert collection["replay_buffer"]["dropped_rows"] == 1
    else:
        # steps 18 .. 49: the end of the first episode (its start overwritten), one whole, the one in progress
        assert [len(e.rewards) for e in episodes] == [2, 20, 10] and collection["cut_episodes"] == [0, 2]
        _assert_offline_buffer_reads_the_buffer("test/pendulum/wrapped-v0", model)


def test_optimize_memory_usage_recoverable_or_not(tmp_path):
    options = dict(optimize_memory_usage=True, replay_buffer_kwargs={"handle_timeout_termination": False})
    # One episode, ended at the buffer's newest row: its last observation is still there
    model, recorders = _collect("Pendulum-v1", 20, PENDULUM_20, **options)
    dataset_from_replay_buffer(
        model.replay_buffer, "Pendulum-v1", "test/pendulum/om-v0", env_kwargs=PENDULUM_20, dones_as="truncations", verbose=0
    )
    _assert_same_episodes("test/pendulum/om-v0", _recorded(recorders))
    # The buffer does not tell timeouts from terminations: by default its dones are what SB3 trained on, terminations
    dataset_from_replay_buffer(model.replay_buffer, "Pendulum-v1", "test/pendulum/om-v1", env_kwargs=PENDULUM_20, verbose=0)
    (episode,) = _episodes("test/pendulum/om-v1")
    assert episode.terminations[-1] and not episode.truncations.any()

    # An episode end before the newest row: its last observation was overwritten by the next episode's first one
    model, _ = _collect("Pendulum-v1", 30, PENDULUM_20, **options)
    model.save_replay_buffer(tmp_path / "om.pkl")
    with pytest.raises(ValueError, match=r"optimize_memory_usage=True.*cannot be recovered.*optimize_memory_usage=False"):
        dataset_from_replay_buffer(tmp_path / "om.pkl", "Pendulum-v1", "test/pendulum/om-v2", env_kwargs=PENDULUM_20)
    assert not dataset_exists("test/pendulum/om-v2")

    # --dones-as is for buffers without timeouts only
    model, _ = _collect("Pendulum-v1", 20, PENDULUM_20)
    with pytest.raises(ValueError, match="recorded its timeouts"):
        dataset_from_replay_buffer(model.replay_buffer, "Pendulum-v1", "test/pendulum/om-v3", dones_as="truncations")


@pytest.mark.parametrize("handle_timeout_termination", [True, False])
def test_timeouts_and_terminations(handle_timeout_termination):
    kwargs = {"replay_buffer_kwargs": {"handle_timeout_termination": handle_timeout_termination}}
    model, recorders = _collect(ENDS, 30, **kwargs)
    dataset_from_replay_buffer(model.replay_buffer, ENDS, "test/ends/buffer-v0", verbose=0)
    recorded = _recorded(recorders)
    # episodes of 5 (timeout), 3 (termination), ..., then the one in progress (1 step)
    assert [len(e["rewards"]) for e in recorded] == [5, 3, 5, 3, 5, 3, 5, 1]
    if not handle_timeout_termination:  # SB3 recorded no timeouts, and trained on every done as a termination
        for episode in recorded[:-1]:
            episode["terminations"] = episode["terminations"] | episode["truncations"]
            episode["truncations"] = np.zeros_like(episode["truncations"])
    _assert_same_episodes("test/ends/buffer-v0", recorded)
    _assert_offline_buffer_reads_the_buffer("test/ends/buffer-v0", model)
    ends = [(bool(e.terminations[-1]), bool(e.truncations[-1])) for e in _episodes("test/ends/buffer-v0")]
    if handle_timeout_termination:
        assert ends == [(False, True), (True, False)] * 3 + [(False, True), (False, True)]
    else:
        assert ends == [(True, False)] * 7 + [(False, True)]


def test_a_reset_without_a_done_cuts_the_episode():
    model, recorders = _collect("Pendulum-v1", 15, PENDULUM_20)
    model.learn(15)  # reset_num_timesteps=True: the environment is reset mid-episode, SB3 records no done
    dataset_from_replay_buffer(model.replay_buffer, "Pendulum-v1", "test/pendulum/split-v0", env_kwargs=PENDULUM_20, verbose=0)
    _assert_same_episodes("test/pendulum/split-v0", _recorded(recorders))  # the recorder cuts at the reset too
    assert [len(e.rewards) for e in _episodes("test/pendulum/split-v0")] == [15, 15]
    collection = _collection("test/pendulum/split-v0")
    assert collection["split_episodes"] == [0] and collection["cut_episodes"] == [0, 1]


def test_images_are_put_back_channel_last_and_kept_exact_by_default():
    model, recorders = _collect(IMAGE, 25, buffer_size=100)
    assert model.replay_buffer.observations.shape[2:] == (3, 36, 36)  # VecTransposeImage's
    dataset_from_replay_buffer(model.replay_buffer, IMAGE, "test/image/buffer-v0", verbose=0)  # no JPEG: the user's data
    _assert_same_episodes("test/image/buffer-v0", _recorded(recorders))
    assert minari.load_dataset("test/image/buffer-v0").storage.metadata["jpeg_encoding"] is False


def test_jpeg_is_opt_in_for_a_conversion_and_opt_out_for_a_collection():
    parser = build_parser()
    convert = ["from-replay-buffer", "buffer.pkl", "--env", "Pendulum-v1", "--id", "test/pendulum/buffer-v0"]
    collect = ["collect", "--env", "Pendulum-v1"]
    assert parser.parse_args(convert).jpeg_encoding is False
    assert parser.parse_args([*convert, "--jpeg"]).jpeg_encoding is True
    assert parser.parse_args(collect).jpeg_encoding is True  # Minari's default for new data
    assert parser.parse_args([*collect, "--no-jpeg"]).jpeg_encoding is False
    with pytest.raises(SystemExit):
        parser.parse_args([*convert, "--no-jpeg"])


def test_a_buffer_filled_by_hand_with_raw_actions():
    """SB3 issue #278: a controller's transitions added to a buffer by hand, in the environment's units."""
    env = gym.make("Pendulum-v1", max_episode_steps=20)
    buffer = ReplayBuffer(100, env.observation_space, env.action_space, device="cpu")
    obs, _ = env.reset(seed=0)
    actions = []
    for _ in range(25):
        action = np.clip([-10.0 * obs[1] - obs[2]], -2.0, 2.0).astype(np.float32)  # a PD controller, torques to 2
        next_obs, reward, terminated, truncated, _ = env.step(action)
        infos = [{"TimeLimit.truncated": truncated and not terminated}]
        buffer.add(obs[None], next_obs[None], action[None], np.array([reward]), np.array([terminated or truncated]), infos)
        actions.append(action)
        obs = env.reset()[0] if terminated or truncated else next_obs
    assert np.abs(actions).max() > 1  # outside SB3's [-1, 1]
    with pytest.raises(ValueError, match="--raw-actions"):
        dataset_from_replay_buffer(buffer, "Pendulum-v1", "test/pendulum/pd-v0", env_kwargs=PENDULUM_20)
    dataset_from_replay_buffer(
        buffer, "Pendulum-v1", "test/pendulum/pd-v0", env_kwargs=PENDULUM_20, scaled_actions=False, verbose=0
    )
    episodes = _episodes("test/pendulum/pd-v0")
    assert [len(e.rewards) for e in episodes] == [20, 5] and episodes[0].truncations[-1]
    np.testing.assert_array_equal(np.concatenate([e.actions for e in episodes]), np.stack(actions))


def test_spaces_that_differ_from_the_environment(tmp_path, capsys):
    model, _ = _collect("Pendulum-v1", 20, PENDULUM_20)
    model.save_replay_buffer(tmp_path / "pendulum.pkl")
    with pytest.raises(SystemExit) as error:
        main(["from-replay-buffer", str(tmp_path / "pendulum.pkl"), "--env", "MountainCarContinuous-v0", "--id", "test/mc-v0"])
    assert error.value.code == 2
    message = capsys.readouterr().err
    assert "observation space" in message and "action space" in message and "--env" in message
    assert not dataset_exists("test/mc-v0")
    with pytest.raises(ValueError, match=r"spaces differ \(observation space: Box.*\(3,\).*\(2,\)"):
        dataset_from_replay_buffer(tmp_path / "pendulum.pkl", ENDS, "test/mc-v1")
    assert not dataset_exists("test/mc-v1")


def _not_buffers(tmp_path: Any) -> dict[str, tuple[Any, str]]:
    model, _ = _collect("Pendulum-v1", 20, PENDULUM_20)
    model.save_replay_buffer(tmp_path / "whole.pkl")
    data = (tmp_path / "whole.pkl").read_bytes()
    (tmp_path / "truncated.pkl").write_bytes(data[: len(data) // 2])
    (tmp_path / "text.pkl").write_text("not a pickle\n")
    save_to_pkl(tmp_path / "dict.pkl", {"observations": np.zeros(3)})
    model.save(tmp_path / "model.zip")
    return {
        "truncated": (tmp_path / "truncated.pkl", "truncated or not a pickle"),
        "text": (tmp_path / "text.pkl", "truncated or not a pickle"),
        "dict": (tmp_path / "dict.pkl", "holds a builtins.dict, not an SB3 replay buffer"),
        "model": (tmp_path / "model.zip", "model.save_replay_buffer"),
    }


def test_a_file_that_is_not_a_replay_buffer(tmp_path, capsys):
    for path, message in _not_buffers(tmp_path).values():
        digest = _digest(path)
        with pytest.raises(ValueError, match=message):
            dataset_from_replay_buffer(path, "Pendulum-v1", "test/pendulum/bad-v0")
        assert _digest(path) == digest and not dataset_exists("test/pendulum/bad-v0")
    with pytest.raises(SystemExit):
        main(["from-replay-buffer", str(tmp_path / "missing.pkl"), "--env", "Pendulum-v1", "--id", "test/pendulum/bad-v0"])
    assert "No replay buffer file" in capsys.readouterr().err
    assert isinstance(load_from_pkl(tmp_path / "whole.pkl"), ReplayBuffer)  # the file the broken ones come from is one


def test_an_existing_dataset_is_refused_before_the_buffer_is_read(tmp_path):
    model, _ = _collect("Pendulum-v1", 20, PENDULUM_20)
    dataset_from_replay_buffer(model.replay_buffer, "Pendulum-v1", "test/pendulum/once-v0", env_kwargs=PENDULUM_20, verbose=0)
    with pytest.raises(DatasetExistsError, match="--overwrite"):
        dataset_from_replay_buffer(tmp_path / "missing.pkl", "Pendulum-v1", "test/pendulum/once-v0")

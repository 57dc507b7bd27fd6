"""
Tests of sb3_moorl.datasets: writing, collecting, reference scores, CLI. All datasets go to a temporary folder (the
Minari store of conftest.py's autouse fixture ``minari_store``).
"""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import minari
import numpy as np
import pytest
from conftest import ImageEnv, dataset_path, write_episodes
from stable_baselines3 import SAC

from sb3_moorl.datasets import (
    COLLECTION_METADATA_KEY,
    DatasetExistsError,
    MazeController,
    NoisyTeacher,
    RandomTeacher,
    collect_dataset,
    dataset_exists,
    combine_datasets,
    dataset_fingerprint,
    guess_algo,
    load_sb3_model,
    make_env,
    normalized_score,
    read_episodes,
    rollout,
    shortest_path,
    summarize_dataset,
    write_dataset,
)
from sb3_moorl.callbacks import NormalizedScoreEvalCallback
from sb3_moorl.datasets.__main__ import main

AGENTS_DIR = Path(os.environ.get("AGENTS_DIR", Path(__file__).resolve().parents[2] / "shared" / "agents"))
# Few random episodes for the reference scores, to keep the tests fast
FAST = dict(ref_random_episodes=3, ref_episodes=2, progress=False, verbose=0)


@pytest.fixture(scope="module")
def sac_pendulum(tmp_path_factory):
    """An untrained (but seeded) SAC model file, named like the zoo's."""
    path = tmp_path_factory.mktemp("agents") / "sac_Pendulum.zip"
    model = SAC("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[16]), seed=0, device="cpu")
    model.save(path)
    return str(path)


def hand_made_episodes(n_episodes=3, obs_dim=3, act_dim=1):
    """Episodes whose observations encode (episode, t), actions encode (episode, t) too."""
    episodes = []
    for ep in range(n_episodes):
        length = 4 + ep
        t = np.arange(length + 1, dtype=np.float64)
        obs = np.stack([np.full(length + 1, ep, dtype=np.float64), t] + [t * 0 + k for k in range(obs_dim - 2)], axis=1)
        episodes.append(
            {
                "observations": obs,
                "actions": np.stack([(100.0 * ep + t[:-1]) / 1000.0] * act_dim, axis=1).astype(np.float32),
                "rewards": np.arange(length, dtype=np.float64) + ep,
                "terminations": np.arange(length) == length - 1,
                "truncations": np.zeros(length, dtype=bool),
                "seed": 10 + ep,
            }
        )
    return episodes


def test_write_dataset_box_exact():
    episodes = hand_made_episodes()
    obs_space = gym.spaces.Box(-np.inf, np.inf, (3,), np.float64)
    act_space = gym.spaces.Box(-1000, 1000, (1,), np.float32)
    dataset = write_dataset(
        "test/box-v0",
        episodes,
        None,
        ref_min_score=-1.0,
        ref_max_score=9.0,
        observation_space=obs_space,
        action_space=act_space,
        description="hand made",
        collection_info={"quality": "hand"},
    )
    assert dataset.total_episodes == 3
    assert dataset.total_steps == 4 + 5 + 6
    loaded = minari.load_dataset("test/box-v0")
    for ep, episode in enumerate(loaded.iterate_episodes()):
        np.testing.assert_array_equal(episode.observations, episodes[ep]["observations"])
        np.testing.assert_array_equal(episode.actions, episodes[ep]["actions"])
        np.testing.assert_array_equal(episode.rewards, episodes[ep]["rewards"])
        np.testing.assert_array_equal(episode.terminations, episodes[ep]["terminations"])
        np.testing.assert_array_equal(episode.truncations, episodes[ep]["truncations"])
    metadata = loaded.storage.metadata
    assert metadata["description"] == "hand made"
    assert metadata[COLLECTION_METADATA_KEY] == {"quality": "hand"}
    assert [m["seed"] for m in loaded.storage.get_episode_metadata([0, 1, 2])] == [10, 11, 12]
    np.testing.assert_allclose(minari.get_normalized_score(loaded, np.array([4.0])), [0.5])


def test_read_episodes_gives_back_what_write_dataset_took():
    """The input format of ``write_dataset``, read back (``combine``'s path): arrays, infos and seeds, in order."""
    episodes = hand_made_episodes()
    for episode in episodes:
        episode["infos"] = {"success": np.arange(len(episode["observations"])) % 2 == 0}
    spaces = dict(
        observation_space=gym.spaces.Box(-np.inf, np.inf, (3,), np.float64),
        action_space=gym.spaces.Box(-1000, 1000, (1,), np.float32),
    )
    read = list(read_episodes(write_dataset("test/round-trip-v0", episodes, None, **spaces)))
    assert len(read) == len(episodes)
    for original, back in zip(episodes, read, strict=True):
        assert back.keys() == original.keys() and back["seed"] == original["seed"]
        np.testing.assert_array_equal(back["infos"]["success"], original["infos"]["success"])
        for key in ("observations", "actions", "rewards", "terminations", "truncations"):
            np.testing.assert_array_equal(back[key], original[key])


def test_write_dataset_env_id_and_dict_observations():
    space = gym.spaces.Dict(
        {"observation": gym.spaces.Box(-np.inf, np.inf, (4,)), "desired_goal": gym.spaces.Box(-np.inf, np.inf, (2,))}
    )
    length = 5
    episode = {
        "observations": {
            "observation": np.arange((length + 1) * 4, dtype=np.float32).reshape(length + 1, 4),
            "desired_goal": np.ones((length + 1, 2), dtype=np.float32),
        },
        "actions": np.zeros((length, 2), dtype=np.float32),
        "rewards": np.ones(length),
        "terminations": np.zeros(length, dtype=bool),
        "truncations": np.arange(length) == length - 1,
    }
    dataset = write_dataset("test/dict-v0", [episode], None, observation_space=space, action_space=gym.spaces.Box(-1, 1, (2,)))
    stored = dataset[0].observations
    assert isinstance(stored, dict) and set(stored) == {"observation", "desired_goal"}
    np.testing.assert_array_equal(stored["observation"], episode["observations"]["observation"])
    # Without reference scores there is no normalised score
    assert "ref_max_score" not in dataset.storage.metadata

    # Spaces from an environment id
    pendulum = hand_made_episodes(1)
    dataset = write_dataset("test/pendulum-v0", pendulum, "Pendulum-v1", -1.0, 1.0)
    assert dataset.env_spec.id == "Pendulum-v1"
    assert dataset.recover_environment().spec.id == "Pendulum-v1"


def test_write_dataset_images_exact_without_jpeg():
    rng = np.random.default_rng(0)
    space = gym.spaces.Box(0, 255, (32, 32, 3), np.uint8)
    length = 3
    images = rng.integers(0, 256, size=(length + 1, 32, 32, 3), dtype=np.uint8)
    episode = {
        "observations": images,
        "actions": np.zeros((length, 1), dtype=np.float32),
        "rewards": np.zeros(length),
        "terminations": np.zeros(length, dtype=bool),
        "truncations": np.arange(length) == length - 1,
    }
    action_space = gym.spaces.Box(-1, 1, (1,))
    raw = write_dataset(
        "test/raw-v0", [episode], None, observation_space=space, action_space=action_space, jpeg_encoding=False
    )
    np.testing.assert_array_equal(minari.load_dataset("test/raw-v0")[0].observations, images)
    assert raw.storage.metadata["jpeg_encoding"] is False
    jpeg = write_dataset("test/jpeg-v0", [episode], None, observation_space=space, action_space=action_space)
    decoded = jpeg[0].observations
    assert decoded.shape == images.shape and decoded.dtype == np.uint8
    with pytest.raises(ValueError, match="uint8"):
        bad = dict(episode, observations=images.astype(np.float32))
        write_dataset("test/bad-v0", [bad], None, observation_space=space, action_space=action_space)


def test_write_dataset_errors():
    spaces = dict(
        observation_space=gym.spaces.Box(-np.inf, np.inf, (3,), np.float64),
        action_space=gym.spaces.Box(-1000, 1000, (1,), np.float32),
    )
    episode = hand_made_episodes(1)[0]
    with pytest.raises(ValueError, match="expected 5 entries"):  # T+1 observations expected
        write_dataset("test/e-v0", [dict(episode, observations=episode["observations"][:-1])], None, **spaces)
    with pytest.raises(ValueError, match=r"observations: entries have shape \(2,\), the space"):
        write_dataset("test/e-v0", [dict(episode, observations=episode["observations"][:, :2])], None, **spaces)
    with pytest.raises(ValueError, match="same length"):
        write_dataset("test/e-v0", [dict(episode, terminations=episode["terminations"][:-1])], None, **spaces)
    early_end = np.zeros(len(episode["rewards"]), dtype=bool)
    early_end[1] = True
    with pytest.raises(ValueError, match=r"Episode 0: The episode is terminated or truncated at step 1 of 4.*split it"):
        write_dataset("test/e-v0", [dict(episode, terminations=early_end)], None, **spaces)
    with pytest.raises(ValueError, match=r"Episode 0: actions: 1 values are NaN or infinite"):
        write_dataset("test/e-v0", [dict(episode, actions=np.r_[episode["actions"][:-1], [[np.nan]]])], None, **spaces)
    outside = dict(spaces, action_space=gym.spaces.Box(-1, 1, (1,), np.float32))
    with pytest.raises(ValueError, match=r"actions: 1 values outside the action space's bounds.*step 2.*np\.clip"):
        write_dataset("test/e-v0", [dict(episode, actions=np.array([[0.0], [1.0], [1.5], [-1.0]]))], None, **outside)
    with pytest.raises(ValueError, match=r"infos\['success'\]: 4 entries, expected 5 \(one per observation"):
        write_dataset("test/e-v0", [dict(episode, infos={"success": np.zeros(4, dtype=bool)})], None, **spaces)
    with pytest.raises(ValueError, match=r"infos\['stats'\]\['name'\]: values of dtype <U1 cannot be stored"):
        write_dataset("test/e-v0", [dict(episode, infos={"stats": {"name": np.array(list("abcde"))}})], None, **spaces)
    with pytest.raises(ValueError, match="both"):
        write_dataset("test/e-v0", [episode], None, ref_min_score=0.0, **spaces)
    with pytest.raises(ValueError, match="observation_space and action_space"):
        write_dataset("test/e-v0", [episode], None)
    with pytest.raises(ValueError, match="Invalid dataset id"):
        write_dataset("test/no-version", [episode], None, **spaces)
    # Nothing was written by the failed calls
    assert not minari.list_local_datasets()

    write_dataset("test/e-v0", [episode], None, **spaces)
    with pytest.raises(DatasetExistsError, match="--overwrite"):
        write_dataset("test/e-v0", [episode], None, **spaces)
    dataset = write_dataset("test/e-v0", [episode, episode], None, overwrite=True, **spaces)
    assert dataset.total_episodes == 2


@pytest.mark.parametrize("overwrite", [False, True])
def test_an_interrupted_write_leaves_no_partial_dataset(monkeypatch, overwrite):
    """Ctrl-C (or any error) once Minari has written the data: no half dataset; the one it was to replace is back."""
    spaces = dict(
        observation_space=gym.spaces.Box(-np.inf, np.inf, (3,), np.float64),
        action_space=gym.spaces.Box(-1000, 1000, (1,), np.float32),
    )
    if overwrite:
        write_dataset("test/interrupted/e-v0", hand_made_episodes(2), None, **spaces)
    create = minari.create_dataset_from_buffers

    def interrupted_create(*args, **kwargs):
        create(*args, **kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(minari, "create_dataset_from_buffers", interrupted_create)
    with pytest.raises(KeyboardInterrupt):
        write_dataset("test/interrupted/e-v0", hand_made_episodes(3), None, overwrite=overwrite, **spaces)
    if overwrite:
        assert minari.load_dataset("test/interrupted/e-v0").total_episodes == 2  # the old dataset, whole
    else:
        assert not dataset_exists("test/interrupted/e-v0")
    namespace = os.path.join(os.environ["MINARI_DATASETS_PATH"], "test", "interrupted")
    assert sorted(os.listdir(namespace)) == (["e-v0"] if overwrite else []) + ["namespace_metadata.json"]


def test_an_environment_without_a_spec_names_the_fix():
    from gymnasium.envs.classic_control import PendulumEnv

    with pytest.raises(ValueError, match=r"env_id is an environment without a spec.*env_id=None with observation_space"):
        write_dataset("test/nospec/e-v0", hand_made_episodes(1), PendulumEnv())
    assert not dataset_exists("test/nospec/e-v0")


def test_collect_random_with_reference_scores():
    dataset = collect_dataset(
        "Pendulum-v1", None, n_steps=450, dataset_id="test/pendulum/random-v0", quality="random", ref_max_score=-150.0, **FAST
    )
    assert dataset.total_steps == 450
    assert dataset.total_episodes == 3  # 200 + 200 + 50
    last = dataset[2]
    assert len(last.rewards) == 50 and last.truncations[-1]
    metadata = dataset.storage.metadata
    assert metadata["ref_max_score"] == -150.0
    assert metadata["ref_min_score"] < -500  # random Pendulum
    assert metadata["data_format"] == "hdf5"
    assert metadata[COLLECTION_METADATA_KEY]["cut_episodes"] == [2]
    summary = summarize_dataset("test/pendulum/random-v0")
    assert summary.n_scored_episodes == 2  # the cut episode is not scored
    returns = [float(np.sum(dataset[i].rewards)) for i in range(2)]
    assert summary.mean_return == pytest.approx(np.mean(returns))
    expected = 100 * minari.get_normalized_score(dataset, np.array([np.mean(returns)]))[0]
    assert summary.normalized_score == pytest.approx(expected)
    assert summary.size_mb is not None and summary.size_mb > 0
    assert "normalized score" in str(summary)


def test_collect_without_reference_scores():
    dataset = collect_dataset(
        "MountainCarContinuous-v0", "random", n_steps=100, dataset_id="test/mc/random-v0", quality="random", **FAST
    )
    assert "ref_min_score" not in dataset.storage.metadata
    assert summarize_dataset(dataset).normalized_score is None


def _arrays(dataset):
    return [(e.observations, e.actions, e.rewards, e.terminations, e.truncations) for e in dataset.iterate_episodes()]


def _assert_same(a, b):
    assert len(a) == len(b)
    for episode_a, episode_b in zip(a, b, strict=True):
        for x, y in zip(episode_a, episode_b, strict=True):
            np.testing.assert_array_equal(x, y)


def test_reproducible(sac_pendulum):
    kwargs = dict(n_steps=300, quality="medium", noise_sigma=0.3, random_prob=0.1, seed=3, **FAST)
    first = collect_dataset("Pendulum-v1", sac_pendulum, dataset_id="test/a-v0", **kwargs)
    second = collect_dataset("Pendulum-v1", sac_pendulum, dataset_id="test/b-v0", **kwargs)
    _assert_same(_arrays(first), _arrays(second))
    assert first.storage.metadata["ref_min_score"] == second.storage.metadata["ref_min_score"]
    third = collect_dataset("Pendulum-v1", sac_pendulum, dataset_id="test/c-v0", **dict(kwargs, seed=4))
    assert not np.array_equal(first[0].observations, third[0].observations)
    # Random data too
    random_kwargs = dict(n_steps=250, quality="random", seed=1, **FAST)
    _assert_same(
        _arrays(collect_dataset("MountainCarContinuous-v0", None, dataset_id="test/r1-v0", **random_kwargs)),
        _arrays(collect_dataset("MountainCarContinuous-v0", None, dataset_id="test/r2-v0", **random_kwargs)),
    )


def test_collect_sb3_policy_qualities(sac_pendulum):
    expert = collect_dataset("Pendulum-v1", sac_pendulum, n_steps=200, dataset_id="test/p/expert-v0", **FAST)
    metadata = expert.storage.metadata
    info = metadata[COLLECTION_METADATA_KEY]
    assert info["algo"] == "sac" and info["policy"] == sac_pendulum and info["quality"] == "expert"
    assert "sac" in metadata["algorithm_name"]
    assert np.isfinite(metadata["ref_max_score"]) and metadata["num_episodes_average_score"] == 2

    medium = collect_dataset(
        "Pendulum-v1",
        sac_pendulum,
        n_steps=200,
        dataset_id="test/p/medium-v0",
        quality="medium",
        calibration_grid=[0.2, 1.0],
        calibration_episodes=1,
        **FAST,
    )
    info = medium.storage.metadata[COLLECTION_METADATA_KEY]
    calibration = info["calibration"]
    table = calibration["table"]
    assert [(row["noise_type"], row["level"], row["stage"]) for row in table[:2]] == [
        ("gaussian", 0.2, "grid"),
        ("gaussian", 1.0, "grid"),
    ]  # then the wider range, the other noise type, ... until the target is reached
    # The data's noise is the calibration's closest setting to the target
    closest = min(table, key=lambda row: abs(row["mean_return"] - calibration["target_return"]))
    assert (info["noise_sigma"], info["random_prob"]) == (closest["noise_sigma"], closest["random_prob"])
    assert calibration["reached"] and info["target"]["reached_normalized_score"] == closest["normalized_score"]
    assert medium.storage.metadata["ref_max_score"] == metadata["ref_max_score"]  # same fixed reference seed

    mixed = collect_dataset(
        "Pendulum-v1", sac_pendulum, n_steps=400, dataset_id="test/p/me-v0", quality="medium-expert", noise_sigma=0.5, **FAST
    )
    parts = mixed.storage.metadata[COLLECTION_METADATA_KEY]["parts"]
    assert [(p["name"], p["n_steps"]) for p in parts] == [("medium", 200), ("expert", 200)]
    assert mixed.total_steps == 400

    combined = combine_datasets(["test/p/medium-v0", "test/p/expert-v0"], "test/p/combined-v0")
    assert combined.total_steps == 400 and combined.total_episodes == 2
    assert combined.storage.metadata["ref_max_score"] == metadata["ref_max_score"]
    assert combined.storage.metadata["combined_datasets"] == ["test/p/medium-v0", "test/p/expert-v0"]
    np.testing.assert_array_equal(combined[1].observations, expert[0].observations)
    # a source's episode cut by its step budget stays marked, renumbered, and out of the summary's returns
    collect_dataset("Pendulum-v1", None, n_steps=250, dataset_id="test/p/cut-v0", quality="random", **FAST)
    with_cut = combine_datasets(["test/p/expert-v0", "test/p/cut-v0"], "test/p/with-cut-v0")
    assert with_cut.total_episodes == 3 and with_cut.storage.metadata[COLLECTION_METADATA_KEY]["cut_episodes"] == [2]
    complete = [float(np.sum(episode.rewards)) for episode in with_cut.iterate_episodes() if episode.id != 2]
    assert summarize_dataset(with_cut).mean_return == pytest.approx(np.mean(complete))
    with pytest.raises(DatasetExistsError, match="--overwrite"):
        combine_datasets(["test/p/medium-v0", "test/p/expert-v0"], "test/p/combined-v0")
    with pytest.raises(FileNotFoundError, match="missing-v0"):
        combine_datasets(["test/p/medium-v0", "test/p/missing-v0"], "test/p/other-v0")
    # the same environment id made with other arguments: other dynamics, refused
    collect_dataset(
        "Pendulum-v1", None, n_steps=200, dataset_id="test/p/low-gravity-v0", quality="random", env_kwargs={"g": 2.0}, **FAST
    )
    with pytest.raises(ValueError, match=r"Pendulum-v1 made with other arguments \(g: 10\.0 \(default\) against 2\.0\)"):
        combine_datasets(["test/p/cut-v0", "test/p/low-gravity-v0"], "test/p/other-v0")
    # a source named twice (its episodes written twice), reference scores swapped: refused before the sources are read
    with pytest.raises(ValueError, match=r"'test/p/cut-v0' named more than once: its episodes would be written twice"):
        combine_datasets(["test/p/cut-v0", "test/p/expert-v0", "test/p/cut-v0"], "test/p/other-v0")
    with pytest.raises(ValueError, match=r"ref_min_score 10\.0 .* is above ref_max_score -5\.0 .*swapped"):
        combine_datasets(["test/p/cut-v0", "test/p/expert-v0"], "test/p/other-v0", ref_min_score=10.0, ref_max_score=-5.0)
    with pytest.raises(ValueError, match=r"Give both ref_min_score and ref_max_score, or neither \(the first dataset's\)"):
        combine_datasets(["test/p/cut-v0", "test/p/expert-v0"], "test/p/other-v0", ref_min_score=10.0)
    assert not dataset_exists("test/p/other-v0")


def test_environment_arguments_the_environment_does_not_take_are_named(capsys):
    """A typo in --env-kwargs: the environment and its arguments named in one error line, not gym's traceback."""
    with pytest.raises(
        ValueError, match=r"Pendulum-v1 could not be made with the environment arguments \{'gg': 2\.0\}: .*'gg'"
    ):
        make_env("Pendulum-v1", {"gg": 2.0})
    with pytest.raises(SystemExit) as error:
        main(["collect", "--env", "Pendulum-v1", "--quality", "random", "--env-kwargs", '{"gg": 2.0}', *FAST_CLI])
    assert error.value.code == 2 and "could not be made with the environment arguments" in capsys.readouterr().err


def test_policy_errors(sac_pendulum, tmp_path):
    assert guess_algo("x/tqc_Hopper.zip") == "tqc"
    assert guess_algo("sac-pendulum.zip") == "sac"
    with pytest.raises(ValueError, match="--algo"):
        guess_algo("expert.zip")
    env = gym.make("MountainCarContinuous-v0")
    with pytest.raises(FileNotFoundError, match="not found"):
        load_sb3_model(str(tmp_path / "sac_missing.zip"), env.observation_space, env.action_space)
    # the saved space's shape is read (gymnasium's `_shape`): our message, not torch's size mismatch
    with pytest.raises(ValueError, match=r"trained with observations of shape \(3,\)"):
        load_sb3_model(sac_pendulum, env.observation_space, env.action_space)
    pendulum = gym.make("Pendulum-v1")
    for wrong in ("td3", "tqc"):  # td3: SB3 fails inside load; tqc: loads, and would run SAC under TQC's name
        with pytest.raises(ValueError, match=rf"was saved by sac .*not {wrong}: pass --algo sac"):
            load_sb3_model(sac_pendulum, pendulum.observation_space, pendulum.action_space, algo=wrong)
    with pytest.raises(ValueError, match="needs a teacher"):
        collect_dataset("Pendulum-v1", None, n_steps=10, dataset_id="test/x-v0", quality="expert", **FAST)
    with pytest.raises(ValueError, match="quality"):
        collect_dataset("Pendulum-v1", sac_pendulum, n_steps=10, dataset_id="test/x-v0", quality="good", **FAST)
    collect_dataset("Pendulum-v1", None, n_steps=10, dataset_id="test/x-v0", quality="random", **FAST)
    with pytest.raises(DatasetExistsError, match="--overwrite"):  # raised before any collection
        collect_dataset("Pendulum-v1", None, n_steps=10, dataset_id="test/x-v0", quality="random", **FAST)
    dataset = collect_dataset(
        "Pendulum-v1", None, n_steps=20, dataset_id="test/x-v0", quality="random", overwrite=True, **FAST
    )
    assert dataset.total_steps == 20


def test_an_expert_measured_worse_than_random_is_named():
    """Full throttle on MountainCarContinuous never swings up: it pays more action cost than random actions do.

    A warning, not an error: an untrained model is a cheap teacher for trying the collector (these tests use some).
    """
    expected = r"ref_max_score -99\.90 \(measured, the expert's return\) is below ref_min_score -3\d\.\d\d \(measured, the"
    with pytest.warns(UserWarning, match=expected):
        dataset = collect_dataset(
            "MountainCarContinuous-v0", lambda observation: np.array([1.0]), n_steps=10, dataset_id="test/x-v0", **FAST
        )
    assert dataset.storage.metadata["ref_max_score"] < dataset.storage.metadata["ref_min_score"]
    # ... and training can still evaluate on it: the dataset's own scores, whatever their order
    callback = NormalizedScoreEvalCallback(gym.make("MountainCarContinuous-v0"), dataset="test/x-v0")
    assert callback.ref_max_score < callback.ref_min_score
    # one of them given: the warning says which
    with pytest.warns(UserWarning, match=r"ref_max_score -200\.00 \(given, the expert's return\) .* \(measured, the random"):
        collect_dataset(
            "MountainCarContinuous-v0",
            None,
            n_steps=10,
            dataset_id="test/y-v0",
            ref_max_score=-200.0,
            quality="random",
            **FAST,
        )


@pytest.mark.parametrize(
    ("setting", "message"),
    [
        (dict(ref_episodes=0), "ref_episodes must be at least 1, got 0"),
        (dict(ref_random_episodes=0), "ref_random_episodes must be at least 1"),
        (dict(checkpoint_freq=0), "checkpoint_freq must be at least 1"),
        (dict(expert_noise_sigma=-0.5), "expert_noise_sigma must be 0 or more, got -0.5"),
        (dict(ref_min_score=1.0, ref_max_score=1.0), "both 1.0: normalised scores would divide by 0"),
        (dict(ref_min_score=0.0, ref_max_score=float("nan")), "Reference scores must be finite numbers"),
        (dict(ref_min_score=10.0, ref_max_score=-5.0), "ref_min_score 10.0 (the random policy's return) is above"),
    ],
)
def test_settings_that_would_fail_late_are_refused_first(setting, message):
    """Before anything is measured or collected: no NaN reference scores written, no error after minutes of work."""
    arguments = {**FAST, **setting}
    with pytest.raises(ValueError, match=re.escape(message)):
        collect_dataset("Pendulum-v1", None, n_steps=10, dataset_id="test/x-v0", quality="random", **arguments)
    assert not dataset_exists("test/x-v0")


@pytest.mark.parametrize(
    ("quality", "setting", "message"),
    [
        ("random", dict(noise_sigma=0.5), "'random' does not use noise_sigma (--noise-sigma), options of medium or"),
        ("random", dict(expert_noise_sigma=0.1), "expert_noise_sigma (--expert-noise-sigma), options of expert or"),
        ("random", dict(train_kwargs={"gamma": 0.9}, eval_freq=100), "train_kwargs (--train-kwargs), eval_freq (--eval-freq)"),
        ("medium-replay", dict(calibration_grid=[0.1]), "'medium-replay' does not use calibration_grid"),
    ],
)
def test_options_of_another_kind_of_data_are_refused(quality, setting, message):
    """`--quality expert --noise-sigma 0.5` wrote clean expert data: an option the quality would not use is an error."""
    arguments = {**FAST, **setting}
    with pytest.raises(ValueError, match=re.escape(message)):
        collect_dataset("Pendulum-v1", None, 10, "test/x-v0", quality=quality, ref_max_score=1.0, **arguments)
    assert not dataset_exists("test/x-v0")


def test_a_teacher_outside_the_bounds_fails_at_its_first_action():
    """Not after the whole collection, at the writer: the error names the teacher and the fix."""
    with pytest.raises(ValueError, match=r"Teacher 'callable' gave the action \[3\.\] outside.*clip its actions"):
        collect_dataset("Pendulum-v1", lambda obs: np.array([3.0]), n_steps=10, dataset_id="test/x-v0", **FAST)
    assert not dataset_exists("test/x-v0")


def test_a_random_teacher_instance_is_no_teacher():
    """RandomTeacher as `policy` means quality "random" only, as the string "random" does: other qualities say so."""
    env = gym.make("Pendulum-v1")
    with pytest.raises(ValueError, match="Quality 'medium' needs a teacher policy"):
        collect_dataset(
            "Pendulum-v1", RandomTeacher(env.action_space), n_steps=10, dataset_id="test/x-v0", quality="medium", **FAST
        )
    dataset = collect_dataset(
        "Pendulum-v1",
        RandomTeacher(env.action_space),
        n_steps=10,
        dataset_id="test/x-v0",
        quality="random",
        ref_max_score=0.0,
        **FAST,
    )
    assert dataset.total_steps == 10


def test_collect_tuple_observations():
    """Tuple observations (Blackjack) are stacked per part, as write_dataset takes them."""
    dataset = collect_dataset(
        "Blackjack-v1", None, n_steps=30, dataset_id="test/blackjack/random-v0", quality="random", **FAST
    )
    episode = dataset[0]
    assert isinstance(episode.observations, tuple) and len(episode.observations) == 3
    assert all(len(part) == len(episode.rewards) + 1 for part in episode.observations)


def test_noisy_teacher():
    env = gym.make("Pendulum-v1")
    noisy = NoisyTeacher(RandomTeacher(env.action_space), env.action_space, noise_sigma=5.0)
    noisy.seed(0)
    actions = np.array([noisy(np.zeros(3)) for _ in range(200)])
    assert actions.dtype == np.float32 and np.all(np.abs(actions) <= 2.0)
    assert np.any(np.abs(actions) == 2.0)  # clipped
    noisy.seed(0)
    np.testing.assert_array_equal(actions, [noisy(np.zeros(3)) for _ in range(200)])
    with pytest.raises(ValueError, match="Box"):
        NoisyTeacher(RandomTeacher(gym.spaces.Discrete(2)), gym.spaces.Discrete(2), noise_sigma=0.1)
    np.testing.assert_allclose(normalized_score([0.0, 5.0], -5.0, 5.0), [50.0, 100.0])


def test_shortest_path():
    free = np.array([[1, 1, 1], [0, 0, 1], [1, 1, 1]], dtype=bool)
    assert shortest_path(free, (0, 0), (2, 0)) == [(0, 0), (0, 1), (0, 2), (1, 2), (2, 2), (2, 1), (2, 0)]
    assert shortest_path(free, (0, 0), (0, 0)) == [(0, 0)]
    blocked = np.array([[1, 0, 1]], dtype=bool)
    assert shortest_path(blocked, (0, 0), (0, 2)) == [(0, 0)]


def test_pointmaze_controller_dataset():
    env = make_env("PointMaze_UMaze-v3")
    controller = MazeController(env)
    episodes = rollout(env, controller, n_episodes=5, seed=0)
    successes = [bool(np.any(e["infos"]["success"])) for e in episodes]
    assert np.mean(successes) >= 0.8
    dataset = collect_dataset(
        "PointMaze_UMaze-v3", "maze", n_steps=600, dataset_id="test/pointmaze/umaze-v0", quality="expert", **FAST
    )
    episode = dataset[0]
    assert isinstance(episode.observations, dict)
    assert set(episode.observations) == {"observation", "achieved_goal", "desired_goal"}
    assert episode.observations["observation"].shape == (301, 4)
    assert episode.infos["success"].shape == (301,)
    summary = summarize_dataset(dataset)
    assert summary.success_rate is not None and summary.success_rate >= 0.5
    assert summary.ref_max_score > summary.ref_min_score
    with pytest.raises(ValueError, match="PointMaze"):
        MazeController(gym.make("Pendulum-v1"))


def test_cli(capsys, sac_pendulum):
    args = ["collect", "--env", "Pendulum-v1", "--quality", "random", "--steps", "200", "--id", "test/cli/random-v0"]
    args += ["--ref-random-episodes", "2", "--ref-max-score", "-100", "--no-progress"]
    main(args)
    out = capsys.readouterr().out
    assert "episodes / steps: 1 / 200" in out and "normalized score" in out
    main(["info", "test/cli/random-v0", "--json"])
    assert '"dataset_id": "test/cli/random-v0"' in capsys.readouterr().out
    with pytest.raises(SystemExit) as error:
        main(args)
    assert error.value.code == 2
    assert "--overwrite" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["collect", "--env", "Pendulum-v1", "--policy", "nowhere/sac_x.zip", "--id", "test/cli/e-v0", "--quiet"])
    assert "not found" in capsys.readouterr().err
    main([*args, "--overwrite", "--quiet", "--seed", "1"])
    expert_args = ["collect", "--env", "Pendulum-v1", "--policy", sac_pendulum, "--steps", "200", "--id", "test/cli/expert-v0"]
    main([*expert_args, *FAST_CLI])
    with pytest.warns(UserWarning, match="differ"):  # the random dataset was given another ref_max_score
        main(["combine", "test/cli/random-v0", "test/cli/expert-v0", "--id", "test/cli/mixed-v0", "--description", "mixed"])
    assert "episodes / steps: 2 / 400" in capsys.readouterr().out
    assert minari.load_dataset("test/cli/mixed-v0").storage.metadata["description"] == "mixed"


FAST_CLI = ["--ref-random-episodes", "2", "--ref-episodes", "1", "--no-progress", "--quiet"]


def test_a_relative_store_is_written_and_summarised(capsys, monkeypatch, tmp_path):
    """Minari 0.5.4 joins a relative store's dataset folder to itself in `get_size`: writing and `info` still work."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MINARI_DATASETS_PATH", "store")
    write_dataset("test/relative/random-v0", hand_made_episodes(), "Pendulum-v1")
    assert os.environ["MINARI_DATASETS_PATH"] == str(tmp_path / "store")
    assert (tmp_path / "store" / "test" / "relative" / "random-v0" / "data" / "main_data.hdf5").is_file()
    monkeypatch.setenv("MINARI_DATASETS_PATH", "store")  # a later process, as relative as the first
    main(["info", "test/relative/random-v0", "--json"])
    (summary,) = json.loads(capsys.readouterr().out)
    assert summary["n_steps"] == 4 + 5 + 6 and summary["size_mb"] > 0


def test_info_of_a_missing_dataset_names_the_ways_to_get_it(capsys):
    with pytest.raises(SystemExit) as error:
        main(["info", "test/nowhere/missing-v0"])
    assert error.value.code == 2
    said = capsys.readouterr().err
    assert "minari download test/nowhere/missing-v0" in said and "or build it (`python -m sb3_moorl.datasets collect" in said


@pytest.mark.parametrize("command", ["info", "combine"])
@pytest.mark.parametrize("damage", ["data file cut short", "metadata not JSON"])
def test_info_or_combine_of_a_damaged_copy_names_the_file_and_the_fix(capsys, damage, command):
    """A copy cut short or edited by hand: one line naming the dataset, its file and the fix, not h5py's traceback."""
    collect_dataset("Pendulum-v1", "random", n_steps=50, dataset_id="test/damaged/random-v0", quality="random", **FAST)
    collect_dataset("Pendulum-v1", "random", n_steps=50, dataset_id="test/damaged/intact-v0", quality="random", **FAST)
    data = Path(dataset_path("test/damaged/random-v0")) / "data"
    damaged = data / ("main_data.hdf5" if damage == "data file cut short" else "metadata.json")
    content = damaged.read_bytes()  # this test's own copy, in its own store
    damaged.write_bytes(content[: len(content) // 2])
    with pytest.raises(SystemExit) as error:
        if command == "info":
            main(["info", "test/damaged/random-v0"])
        else:
            main(["combine", "test/damaged/intact-v0", "test/damaged/random-v0", "--id", "test/damaged/both-v0"])
    assert error.value.code == 2
    assert not dataset_exists("test/damaged/both-v0")
    said = capsys.readouterr().err
    assert f"Dataset 'test/damaged/random-v0': its {'data' if damage == 'data file cut short' else 'metadata'} file" in said
    assert "minari download test/damaged/random-v0" in said and "Traceback" not in said


BUILD_SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "build_datasets.sh"


def _script_environment() -> dict[str, str]:
    """The caller's environment without the settings the build script reads (its ``NAME="${NAME:-default}"`` lines):
    a test names those it needs, and none leaks in from the caller's shell."""
    settings = set(re.findall(r'^(\w+)="\$\{\1:-', BUILD_SCRIPT.read_text(), flags=re.MULTILINE))
    return {key: value for key, value in os.environ.items() if key not in settings}


@pytest.mark.slow
def test_build_script_applies_pins(sac_pendulum, tmp_path):
    """build_datasets.sh gives a dataset its PINS entry's arguments (the learning benchmark's reference scores)."""
    pins = tmp_path / "pins.json"
    pins.write_text(json.dumps({"local/pendulum/expert-v0": {"ref_min_score": -1500.25, "ref_max_score": -140.125}}))
    settings = dict(DATASETS="pendulum", SMALL_STEPS="200", AGENTS_DIR=os.path.dirname(sac_pendulum), PINS=str(pins))
    env = {**_script_environment(), **settings, "PYTHON": sys.executable, "EXTRA_ARGS": "--no-progress --quiet"}
    subprocess.run(["bash", str(BUILD_SCRIPT)], env=env, check=True, capture_output=True)
    metadata = minari.load_dataset("local/pendulum/expert-v0").storage.metadata
    assert (metadata["ref_min_score"], metadata["ref_max_score"]) == (-1500.25, -140.125)
    pins.write_text("{not json")  # a broken PINS file stops the build instead of building without its pins
    build = subprocess.run(["bash", str(BUILD_SCRIPT)], env={**env, "OVERWRITE": "1"}, capture_output=True, text=True)
    assert build.returncode != 0 and "JSONDecodeError" in build.stderr


@pytest.mark.slow
def test_build_script_builds_only_the_named_datasets(sac_pendulum):
    """ONLY names the datasets to build: the others are left as they are, and their teachers are not needed."""
    # no MountainCar teacher in AGENTS_DIR: the build fails if it reaches MountainCar
    settings = dict(DATASETS="pendulum mountaincar", SMALL_STEPS="200", AGENTS_DIR=os.path.dirname(sac_pendulum))
    env = {**_script_environment(), **settings, "PYTHON": sys.executable, "EXTRA_ARGS": "--no-progress --quiet"}
    subprocess.run(
        ["bash", str(BUILD_SCRIPT)], env={**env, "ONLY": "local/pendulum/expert-v0"}, check=True, capture_output=True
    )
    assert set(minari.list_local_datasets()) == {"local/pendulum/expert-v0"}
    build = subprocess.run(["bash", str(BUILD_SCRIPT)], env=env, capture_output=True, text=True)
    assert build.returncode != 0 and "sac_MountainCarContinuous.zip not found" in build.stderr


@pytest.mark.skipif(not (AGENTS_DIR / "tqc_Hopper.zip").exists(), reason="teacher files not available")
def test_shared_teacher_loads():
    env = gym.make("Hopper-v5")
    model = load_sb3_model(str(AGENTS_DIR / "tqc_Hopper.zip"), env.observation_space, env.action_space)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action.astype(np.float32))


def test_image_teacher_loads_on_its_channel_last_env(tmp_path):
    """SB3 saves a CNN policy's transposed (channel-first) space; the teacher loads and acts on the env's images."""
    env = ImageEnv()
    path = tmp_path / "sac_Image.zip"
    SAC("CnnPolicy", env, buffer_size=1, policy_kwargs=dict(net_arch=[8]), seed=0, device="cpu").save(path)
    teacher = load_sb3_model(str(path), env.observation_space, env.action_space)
    assert teacher.observation_space.shape == (3, 36, 36)
    observation, _ = env.reset(seed=0)
    action, _ = teacher.predict(observation, deterministic=True)
    assert action.shape == (1,) and env.action_space.contains(action)


def test_fingerprint_names_the_transitions_not_the_metadata(counter_episodes):
    """Issue #35: a learning cell pins its dataset by content; the same episodes with other metadata are the same."""
    space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
    action_space = gym.spaces.Box(-2.0, 2.0, (1,), np.float32)
    first = write_episodes("test/counter/a-v0", counter_episodes, space, action_space)
    same = write_dataset(
        "test/counter/b-v0", counter_episodes, None, observation_space=space, action_space=action_space,
        jpeg_encoding=False, collection_info={"seed": 7, "collection_time_s": 12.5}, ref_min_score=0.0, ref_max_score=1.0,
    )  # fmt: skip
    fingerprint = dataset_fingerprint(first)
    assert re.fullmatch(r"[0-9a-f]{64}", fingerprint) and dataset_fingerprint(same) == fingerprint
    assert summarize_dataset(first).fingerprint == fingerprint
    # each of the five arrays counts, and so does the episodes' order
    for index, field in enumerate(["observations", "actions", "rewards", "terminations", "truncations"]):
        episodes = [dict(episode) for episode in counter_episodes]
        changed = episodes[1][field].copy()
        changed[-1] = changed[-1] + 1 if changed.dtype != bool else not changed[-1]
        episodes[1][field] = changed
        other = write_episodes(f"test/counter/changed{index}-v0", episodes, space, action_space)
        assert dataset_fingerprint(other) != fingerprint, field
    reordered = write_episodes("test/counter/reordered-v0", counter_episodes[::-1], space, action_space)
    assert dataset_fingerprint(reordered) != fingerprint

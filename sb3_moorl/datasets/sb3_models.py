"""Saved SB3 model files: the algorithm of a file, the data it stores, and loading it for inference."""

from __future__ import annotations

import json
import os
import zipfile
from typing import Any

import gymnasium as gym
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.preprocessing import is_image_space, is_image_space_channels_first
from stable_baselines3.common.vec_env import VecTransposeImage


def _algorithm_classes() -> dict[str, type[BaseAlgorithm]]:
    import sb3_contrib
    import stable_baselines3 as sb3

    return {
        "a2c": sb3.A2C,
        "ddpg": sb3.DDPG,
        "dqn": sb3.DQN,
        "ppo": sb3.PPO,
        "sac": sb3.SAC,
        "td3": sb3.TD3,
        "ars": sb3_contrib.ARS,
        "crossq": sb3_contrib.CrossQ,
        "qrdqn": sb3_contrib.QRDQN,
        "tqc": sb3_contrib.TQC,
        "trpo": sb3_contrib.TRPO,
    }


def guess_algo(path: str) -> str:
    """
    Guess the SB3 algorithm of a saved model from its file name prefix (``tqc_Hopper.zip`` -> ``tqc``).

    :param path: Path to the model file
    :return: Lower-case algorithm name
    """
    name = os.path.basename(path).lower()
    for algo in sorted(_algorithm_classes(), key=len, reverse=True):
        if name.startswith((algo + "_", algo + "-", algo + ".")):
            return algo
    raise ValueError(
        f"Cannot guess the algorithm of {path!r} from its file name; pass --algo (algo=...), "
        f"one of {sorted(_algorithm_classes())}"
    )


def read_model_data(path: str) -> dict[str, Any]:
    """
    Read the ``data`` entry of a saved SB3 model (its JSON: constructor arguments, spaces, counters) without
    loading the model.

    :param path: Path to the ``.zip`` model file
    :return: The decoded ``data`` entry (values SB3 could not serialise as JSON are its own descriptions of them)
    :raises ValueError: for a file that is not a zip, or a zip without a ``data`` entry (not a model SB3 saved)
    """
    try:
        with zipfile.ZipFile(path) as archive:
            return json.loads(archive.read("data"))
    except zipfile.BadZipFile as error:
        raise ValueError(f"{path} is not a model saved by SB3: it is not a zip file ({error})") from error
    except KeyError as error:
        raise ValueError(f"{path} is not a model saved by SB3, or it was cut short: it has no 'data' entry") from error


def _saved_shapes(path: str) -> tuple[Any, Any]:
    """Shapes of the observation and action spaces recorded in an SB3 model file (None where unknown)."""
    try:
        data = read_model_data(path)
    except ValueError:
        return None, None

    def shape(key: str) -> Any:
        # SB3 writes the space's attributes: gymnasium's keep the shape in `_shape`, old gym's in `shape`
        entry = data.get(key)
        if not isinstance(entry, dict):
            return None
        found = entry.get("_shape", entry.get("shape"))
        return tuple(found) if isinstance(found, list) else None

    return shape("observation_space"), shape("action_space")


def _policy_modules(algorithm: type[BaseAlgorithm]) -> set[str]:
    return {policy.__module__ for policy in algorithm.policy_aliases.values()}


def check_algorithm(path: str, algo: str) -> None:
    """
    Check that a saved model's policy is one of ``algo``'s (as SB3 records its class), where another algorithm's
    it is: loading it with the wrong class fails inside SB3 or, for a compatible one, runs it under a wrong name.

    :param path: Path to the model file
    :param algo: The algorithm it is to be loaded with
    """
    try:
        policy_class = read_model_data(path).get("policy_class")
    except ValueError:  # not a model: loading it says so
        return
    saved = policy_class.get("__module__") if isinstance(policy_class, dict) else None
    classes = _algorithm_classes()
    if saved is None or saved in _policy_modules(classes[algo]):
        return
    owners = sorted(name for name, algorithm in classes.items() if saved in _policy_modules(algorithm))
    if owners:  # a custom policy class (a module of the user's) is not checked
        raise ValueError(
            f"Policy {path!r} was saved by {' or '.join(owners)} (its policy is in {saved}), not {algo}: "
            f"pass --algo {owners[0]} (algo={owners[0]!r})"
        )


def model_observation_space(space: gym.Space) -> gym.Space:
    """
    The observation space an SB3 model of ``space`` holds: SB3 wraps channel-last image environments in
    ``VecTransposeImage`` and saves the channel-first space (``predict`` transposes the observations itself).
    """
    if isinstance(space, gym.spaces.Box) and is_image_space(space) and not is_image_space_channels_first(space):
        return VecTransposeImage.transpose_space(space)
    if isinstance(space, gym.spaces.Dict):
        return gym.spaces.Dict({key: model_observation_space(subspace) for key, subspace in space.spaces.items()})
    return space


def check_spaces(path: str, observation_space: gym.Space, action_space: gym.Space) -> None:
    """
    Check that a saved SB3 model was trained with spaces of the same shapes as the environment's.

    :param path: Path to the model file
    :param observation_space: The environment's observation space
    :param action_space: The environment's action space
    """
    saved_obs, saved_action = _saved_shapes(path)
    for kind, saved, space in (("observation", saved_obs, observation_space), ("action", saved_action, action_space)):
        if saved is not None and not isinstance(space, gym.spaces.Dict) and tuple(saved) != space.shape:
            raise ValueError(
                f"Policy {path!r} was trained with {kind}s of shape {tuple(saved)}, "
                f"but the environment's {kind} space is {space} (shape {space.shape})"
            )


def load_sb3_model(
    path: str,
    observation_space: gym.Space,
    action_space: gym.Space,
    algo: str | None = None,
    device: str = "cpu",
) -> BaseAlgorithm:
    """
    Load an SB3 model for inference, also one trained on an older environment version or on the old ``gym`` package.

    :param path: Path to the ``.zip`` model file
    :param observation_space: The environment's observation space (replaces the pickled one; channel-last images
        as SB3 saves them, channel-first)
    :param action_space: The environment's action space (replaces the pickled one)
    :param algo: Algorithm name (``sac``, ``tqc``, ...); None: guessed from the file name
    :param device: Torch device
    :return: The loaded model
    """
    if not os.path.isfile(path):
        raise FileNotFoundError(f"Policy file not found: {path!r}")
    algo = (algo or guess_algo(path)).lower()
    classes = _algorithm_classes()
    if algo not in classes:
        raise ValueError(f"Unknown algorithm {algo!r}, expected one of {sorted(classes)}")
    check_algorithm(path, algo)
    observation_space = model_observation_space(observation_space)
    check_spaces(path, observation_space, action_space)
    custom_objects = {
        "observation_space": observation_space,
        "action_space": action_space,
        "learning_rate": 0.0,
        "lr_schedule": lambda _: 0.0,
    }
    try:
        return classes[algo].load(path, custom_objects=custom_objects, device=device)
    except RuntimeError as e:
        if "size mismatch" in str(e) or "state_dict" in str(e):
            raise ValueError(
                f"Policy {path!r} ({algo}) does not fit the environment spaces "
                f"(observations {observation_space}, actions {action_space}): {e}"
            ) from e
        raise

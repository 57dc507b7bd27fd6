"""Finding a Minari dataset and checking it against the environment the model trains in."""

import json
import os
from collections.abc import Iterator, Sequence

import minari
import numpy as np
from gymnasium import spaces
from minari import EpisodeData, MinariDataset
from minari.dataset.minari_dataset import parse_dataset_id
from minari.storage.datasets_root_dir import get_dataset_path
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.vec_env import VecTransposeImage

from sb3_moorl.offline.store import how_to_get, is_local_id, minari_store

# Observation spaces SB3's replay buffers store and its policies preprocess (one-hot / float), besides Box
DISCRETE_OBSERVATION_SPACES = (spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)

_OFFLINE_WAYS = (
    "point the MINARI_DATASETS_PATH environment variable at a folder that holds the dataset, "
    "or build one locally with `python -m sb3_moorl.datasets collect ...`"
)


def check_dataset_id_form(dataset_id: str) -> None:
    """Raise when ``dataset_id`` is not of the form of a Minari dataset id (the error names the form)."""
    try:
        parse_dataset_id(dataset_id)
    except (ValueError, TypeError) as error:  # TypeError: no version
        raise ValueError(
            f"Invalid dataset id {dataset_id!r}: expected '(namespace/)(env_name/)dataset_name-v(version)', "
            "e.g. 'mujoco/hopper/medium-v0' or 'local/hopper/medium-v0'"
        ) from error


def load_minari_dataset(
    dataset_id: str, download: bool = False, episode_indices: Sequence[int] | None = None
) -> MinariDataset:
    """
    Load a Minari dataset from the local Minari store.

    :param dataset_id: Minari dataset id, e.g. ``"mujoco/hopper/medium-v0"``
    :param download: Download the dataset from Minari's remote when it is not stored locally.
        Off by default: nothing is downloaded unless asked for.
    :param episode_indices: only these episodes of the dataset, in this order (a subset, as
        ``minari.split_dataset`` or ``dataset.filter_episodes`` make them); None: all of them
    :return: the dataset handle (reads metadata only, no transitions)
    """
    check_dataset_id_form(dataset_id)
    if download and not is_local_id(dataset_id) and not (get_dataset_path(dataset_id) / "data").exists():
        try:
            minari.download_dataset(dataset_id)
        except ValueError:
            raise  # Minari's own messages: no such dataset or version on the remote
        except Exception as error:
            # Without network, Minari's remote client ends in a raw connection error (issue #15)
            raise ConnectionError(
                f"Could not download offline dataset '{dataset_id}' from Minari's remote "
                f"({type(error).__name__}: {error}). Without network: copy the dataset into the local Minari store "
                f"({minari_store()}) and train with `download_dataset=False`, {_OFFLINE_WAYS}."
            ) from error
    try:
        dataset = minari.load_dataset(dataset_id)
    except FileNotFoundError as error:
        fix = how_to_get(dataset_id) + ("" if is_local_id(dataset_id) else ", pass `download_dataset=True`")
        raise FileNotFoundError(
            f"Offline dataset '{dataset_id}' is not in the local Minari store ({minari_store()}). {fix[0].upper()}{fix[1:]}, "
            "or point the MINARI_DATASETS_PATH environment variable at a folder that holds it."
        ) from error
    except json.JSONDecodeError as error:
        metadata_file = get_dataset_path(dataset_id) / "data" / "metadata.json"
        raise ValueError(
            f"Dataset '{dataset_id}': its metadata file {metadata_file} is not valid JSON ({error}). "
            + damaged_copy_fix(dataset_id)
        ) from error
    if episode_indices is None:
        return dataset
    indices = np.asarray(episode_indices, dtype=np.int64)
    n_stored = dataset.storage.total_episodes
    if indices.size and (indices.min() < 0 or indices.max() >= n_stored):
        raise ValueError(
            f"The model was trained on {indices.size} episodes of offline dataset '{dataset_id}', up to episode "
            f"{int(indices.max())}, but the stored dataset has {n_stored} episodes: it is not the dataset the model "
            "was trained with. Re-attach that dataset with `model.set_offline_dataset(dataset)` "
            "(or `MOORL.load(path, offline_dataset=dataset)`)."
        )
    return MinariDataset(dataset.storage, episode_indices=indices)


def damaged_copy_fix(dataset_id: str) -> str:
    """The fix for a dataset copy that cannot be read as it is (cut short, edited by hand)."""
    return f"The copy may be incomplete or edited by hand: {how_to_get(dataset_id)} again."


def unreadable_data_file(dataset: MinariDataset, error: OSError) -> OSError:
    """The error for a data file that cannot be read (h5py's ``error``: a copy cut short), naming its dataset."""
    dataset_id = dataset_id_of(dataset)
    return OSError(
        f"Dataset '{dataset_id}': its data file in {dataset.storage.data_path} cannot be read ({error}). "
        + damaged_copy_fix(dataset_id)
    )


def iterate_episodes(dataset: MinariDataset) -> Iterator[EpisodeData]:
    """``dataset.iterate_episodes()``, where a data file that cannot be read (a copy cut short) names its dataset."""
    try:
        yield from dataset.iterate_episodes()
    except OSError as error:
        raise unreadable_data_file(dataset, error) from error


def dataset_id_of(dataset: MinariDataset) -> str:
    """The id under which a dataset is stored."""
    return dataset.spec.dataset_id


def dataset_episodes_of(dataset: MinariDataset) -> list[int] | None:
    """
    The episodes of its stored dataset that ``dataset`` holds, when it is a subset (issue #15).

    :param dataset: a Minari dataset, possibly from ``minari.split_dataset`` or ``dataset.filter_episodes``
    :return: the episode indices in the dataset's order, or None when it is the whole stored dataset in stored order
    """
    indices = np.asarray(dataset.episode_indices)
    if np.array_equal(indices, np.arange(dataset.storage.total_episodes)):
        return None
    return [int(index) for index in indices]


def is_in_store(dataset: MinariDataset) -> bool:
    """Whether loading ``dataset``'s id from the local Minari store opens the files ``dataset`` reads."""
    stored = os.path.join(get_dataset_path(dataset_id_of(dataset)), "data")
    return os.path.realpath(dataset.spec.data_path) == os.path.realpath(stored)


def _describe(space: spaces.Space) -> str:
    if isinstance(space, spaces.Box):
        return f"Box(shape={space.shape}, dtype={space.dtype})"
    return repr(space)


def _mismatch(dataset_space: spaces.Space, model_space: spaces.Space, name: str, dataset_id: str) -> ValueError:
    where = f" for '{name}'" if name else ""
    return ValueError(
        f"Observation space mismatch{where}: dataset '{dataset_id}' has {_describe(dataset_space)}, "
        f"the environment has {_describe(model_space)}. Use the environment the dataset was collected in "
        "(`dataset.recover_environment()`), or a dataset collected in this environment."
    )


def _leaf_layout(dataset_space: spaces.Space, model_space: spaces.Space, name: str, dataset_id: str) -> bool:
    """Check one non-Dict observation space; return True when channel-last images must be transposed."""
    if isinstance(dataset_space, spaces.Dict):
        raise ValueError(
            f"Observation space mismatch: dataset '{dataset_id}' has a Dict space with keys "
            f"{sorted(dataset_space.spaces)}, the environment has {_describe(model_space)}. Use the environment the "
            "dataset was collected in (`dataset.recover_environment()`) with MultiInputPolicy."
        )
    supported = (spaces.Box, *DISCRETE_OBSERVATION_SPACES)
    if not isinstance(model_space, supported) or not isinstance(dataset_space, supported):
        unsupported = model_space if not isinstance(model_space, supported) else dataset_space
        where = f" '{name}'" if name else ""
        raise ValueError(
            f"Observation space{where} {_describe(unsupported)} (dataset '{dataset_id}') is not supported. MOORL "
            "supports the observation spaces of SB3's SAC: Box (MlpPolicy, CnnPolicy), Discrete, MultiDiscrete, "
            "MultiBinary (MlpPolicy), and a Dict of them (MultiInputPolicy)."
        )
    if isinstance(model_space, spaces.Box) and isinstance(dataset_space, spaces.Box):
        # Observations are stored in the model's dtype: float data in a uint8 image space would be cast unsafely
        # (0.7 -> 0). Safe casts and casts within a kind (float64 -> float32, integers -> float) are fine.
        if not np.can_cast(dataset_space.dtype, model_space.dtype, casting="same_kind"):
            raise _mismatch(dataset_space, model_space, name or "observation", dataset_id)
        if dataset_space.shape == model_space.shape:
            return False
        # SB3 wraps channel-last image envs in VecTransposeImage: the model sees (C, H, W)
        if (
            is_image_space(dataset_space, check_channels=False)
            and VecTransposeImage.transpose_space(dataset_space) == model_space
        ):
            return True
        raise _mismatch(dataset_space, model_space, name or "observation", dataset_id)
    # Discrete, MultiDiscrete, MultiBinary: the same space (sizes, and starts for Discrete / MultiDiscrete)
    if dataset_space != model_space:
        raise _mismatch(dataset_space, model_space, name, dataset_id)
    return False


def check_observation_space(dataset_space: spaces.Space, model_space: spaces.Space, dataset_id: str) -> bool | dict[str, bool]:
    """
    Check that the dataset's observations fit the model's observation space.

    :param dataset_space: observation space stored in the dataset
    :param model_space: observation space of the model (after SB3's wrappers, e.g. image transposition)
    :param dataset_id: used in error messages
    :return: whether to transpose channel-last images (per key for Dict spaces)
    """
    if isinstance(model_space, spaces.Dict):
        if not isinstance(dataset_space, spaces.Dict):
            raise ValueError(
                f"Observation space mismatch: dataset '{dataset_id}' has {_describe(dataset_space)}, "
                f"the environment has a Dict space with keys {sorted(model_space.spaces)}. Use MultiInputPolicy "
                "with a dataset of Dict observations collected in this environment."
            )
        if set(dataset_space.spaces) != set(model_space.spaces):
            raise ValueError(
                f"Observation keys mismatch: dataset '{dataset_id}' has keys {sorted(dataset_space.spaces)}, "
                f"the environment has keys {sorted(model_space.spaces)}."
            )
        return {key: _leaf_layout(dataset_space[key], model_space[key], key, dataset_id) for key in model_space.spaces}
    return _leaf_layout(dataset_space, model_space, "", dataset_id)


def check_action_space(dataset_space: spaces.Space, model_space: spaces.Space, dataset_id: str) -> None:
    """Check that the dataset's actions have the environment's shape and bounds."""
    if not isinstance(dataset_space, spaces.Box) or not isinstance(model_space, spaces.Box):
        raise ValueError(
            f"Action space mismatch: dataset '{dataset_id}' has {_describe(dataset_space)}, "
            f"the environment has {_describe(model_space)}; MOORL needs continuous (Box) actions."
        )
    if dataset_space.shape != model_space.shape:
        raise ValueError(
            f"Action space mismatch: dataset '{dataset_id}' has actions of shape {dataset_space.shape}, "
            f"the environment has shape {model_space.shape}."
        )
    if not (np.allclose(dataset_space.low, model_space.low) and np.allclose(dataset_space.high, model_space.high)):
        raise ValueError(
            f"Action bounds mismatch: dataset '{dataset_id}' has low={dataset_space.low}, high={dataset_space.high}; "
            f"the environment has low={model_space.low}, high={model_space.high}."
        )

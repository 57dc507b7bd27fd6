"""Write episodes held as numpy arrays into a Minari dataset, with Minari's own writer."""

from __future__ import annotations

import contextlib
import os
import shutil
import warnings
from collections.abc import Iterable, Iterator, Mapping
from typing import Any

import gymnasium as gym
import minari
import numpy as np
from gymnasium.envs.registration import EnvSpec
from minari.data_collector import EpisodeBuffer
from minari.storage.datasets_root_dir import get_dataset_path

from sb3_moorl.datasets.envs import ensure_env_registered, spec_differences
from sb3_moorl.datasets.scoring import check_reference_scores, read_reference_scores
from sb3_moorl.datasets.store import make_minari_store_absolute, minari_store
from sb3_moorl.offline.buffer import actions_outside_bounds
from sb3_moorl.offline.loading import check_dataset_id_form, iterate_episodes, load_minari_dataset, unreadable_data_file

# Warnings Minari emits for optional metadata left unset
_MINARI_NONE_WARNINGS = r"`(code_permalink|author|author_email|algorithm_name|description|eval_env)` is set to None"

# Reserved key of the dataset metadata where the collection settings are stored
COLLECTION_METADATA_KEY = "sb3_moorl_collection"


class DatasetExistsError(FileExistsError):
    """Raised when a dataset id is already used locally and overwriting was not asked for."""


def dataset_exists(dataset_id: str) -> bool:
    """
    :param dataset_id: Minari dataset id
    :return: Whether a local dataset (in ``MINARI_DATASETS_PATH`` or ``~/.minari/datasets``) uses this id
    """
    return get_dataset_path(dataset_id).exists()


def check_dataset_id(dataset_id: str, overwrite: bool = False) -> None:
    """
    Check that ``dataset_id`` is a valid Minari id and, unless ``overwrite``, not used yet.

    :param dataset_id: Minari dataset id, e.g. ``local/hopper/medium-v0``
    :param overwrite: Whether an existing dataset with this id may be replaced
    """
    check_dataset_id_form(dataset_id)
    path = get_dataset_path(dataset_id)
    if path.exists() and not overwrite:
        raise DatasetExistsError(
            f"A Minari dataset with id {dataset_id!r} already exists at {path}. "
            "Pass --overwrite (overwrite=True) to replace it, or choose another id or version."
        )


@contextlib.contextmanager
def _replacing(dataset_id: str, overwrite: bool) -> Iterator[None]:
    """
    Write a dataset in the ``with`` block, all or nothing: on any error (or Ctrl-C) its folder is removed, and a
    dataset it was to replace (``overwrite``) is put back. The old one is deleted only once the new one is complete.
    """
    check_dataset_id(dataset_id, overwrite)
    path = get_dataset_path(dataset_id)
    aside = None
    if path.exists():
        # A hidden name in the same folder: one rename, and Minari's listing skips hidden folders
        aside = path.with_name(f".{path.name}.replaced-{os.getpid()}")
        shutil.rmtree(aside, ignore_errors=True)
        os.replace(path, aside)
    try:
        yield
    except BaseException:
        shutil.rmtree(path, ignore_errors=True)
        if aside is not None:
            os.replace(aside, path)
        raise
    if aside is not None:
        shutil.rmtree(aside, ignore_errors=True)


def _as_tree(data: Any, space: gym.Space | None, length: int, name: str) -> Any:
    """Convert ``data`` (array, or dict/tuple of arrays for Dict/Tuple spaces) into numpy arrays and check lengths."""
    if isinstance(space, gym.spaces.Dict) or (space is None and isinstance(data, Mapping)):
        if not isinstance(data, Mapping):
            raise ValueError(f"{name}: the space is a Dict space, expected a dict of arrays, got {type(data).__name__}")
        if space is not None and set(data.keys()) != set(space.spaces.keys()):
            raise ValueError(f"{name}: keys {sorted(data.keys())} do not match the space keys {sorted(space.spaces.keys())}")
        return {
            key: _as_tree(value, None if space is None else space[key], length, f"{name}[{key!r}]")
            for key, value in data.items()
        }
    if isinstance(space, gym.spaces.Tuple) or (space is None and isinstance(data, tuple)):
        if space is not None and len(data) != len(space.spaces):
            raise ValueError(f"{name}: expected a tuple of {len(space.spaces)} arrays, got {len(data)}")
        return tuple(
            _as_tree(value, None if space is None else space[i], length, f"{name}[{i}]") for i, value in enumerate(data)
        )
    array = np.asarray(data)
    if array.ndim == 0 or len(array) != length:
        raise ValueError(f"{name}: expected {length} entries, got {'a scalar' if array.ndim == 0 else len(array)}")
    if space is not None and space.shape is not None and array.shape[1:] != space.shape:
        raise ValueError(f"{name}: entries have shape {array.shape[1:]}, the space {space} expects {space.shape}")
    if isinstance(space, gym.spaces.Box) and space.dtype == np.uint8 and array.dtype != np.uint8:
        raise ValueError(f"{name}: image (uint8) space, got dtype {array.dtype}")
    return array


def _check_specs(**envs: str | EnvSpec | gym.Env | None) -> None:
    for name, value in envs.items():
        if isinstance(value, gym.Env) and value.spec is None:
            raise ValueError(
                f"{name} is an environment without a spec (made without gym.make), which Minari needs to store. Pass "
                "an environment id, an environment made by gym.make(), or env_id=None with observation_space and "
                "action_space."
            )


def _check_actions(actions: np.ndarray, action_space: gym.spaces.Box) -> None:
    """Actions MOORL's offline buffer would refuse: not finite, or outside the Box's bounds."""
    values = np.asarray(actions, dtype=np.float64)
    if not np.all(np.isfinite(values)):
        raise ValueError(f"actions: {int(np.count_nonzero(~np.isfinite(values)))} values are NaN or infinite")
    outside = actions_outside_bounds(values, action_space.low, action_space.high)
    if outside.any():
        step = int(np.flatnonzero(outside.reshape(len(values), -1).any(axis=1))[0])
        raise ValueError(
            f"actions: {int(outside.sum())} values outside the action space's bounds [{action_space.low}, "
            f"{action_space.high}] (first at step {step}), which training refuses. Store the actions the environment "
            "was given (clipped, e.g. np.clip(actions, low, high))."
        )


def _as_infos(infos: Mapping[str, Any], length: int, name: str = "infos") -> dict[str, Any]:
    """Infos as Minari stores them: one entry per observation (T + 1), numbers or booleans, dicts nested."""
    converted: dict[str, Any] = {}
    for key, value in infos.items():
        if isinstance(value, Mapping):
            converted[key] = _as_infos(value, length, f"{name}[{key!r}]")
            continue
        array = np.asarray(value)
        if array.ndim == 0 or len(array) != length:
            raise ValueError(
                f"{name}[{key!r}]: {0 if array.ndim == 0 else len(array)} entries, expected {length} (one per "
                "observation, the reset's info first, as Minari's DataCollector records them)"
            )
        if array.dtype.kind not in "biuf":
            raise ValueError(f"{name}[{key!r}]: values of dtype {array.dtype} cannot be stored: store numbers or booleans")
        converted[key] = array
    return converted


def episode_to_buffer(
    episode: Mapping[str, Any],
    observation_space: gym.Space | None = None,
    action_space: gym.Space | None = None,
    episode_id: int | None = None,
) -> EpisodeBuffer:
    """
    Convert one episode held as numpy arrays into a Minari ``EpisodeBuffer`` (whole arrays, no per-step appends).

    :param episode: Dict with ``observations`` (T+1 entries; a dict of arrays for Dict spaces), ``actions``,
        ``rewards``, ``terminations``, ``truncations`` (T entries each), and optionally ``infos``
        (dict of arrays) and ``seed`` (int, the seed of the episode's reset)
    :param observation_space: Used to check shapes (optional)
    :param action_space: Used to check shapes (optional)
    :param episode_id: Id of the episode in the dataset (None: next free one)
    :return: The episode buffer
    """
    missing = {"observations", "actions", "rewards", "terminations", "truncations"} - set(episode.keys())
    if missing:
        raise ValueError(f"Episode is missing the keys {sorted(missing)}")
    rewards = np.asarray(episode["rewards"], dtype=np.float64).reshape(-1)
    n_steps = len(rewards)
    if n_steps == 0:
        raise ValueError("Episode has no transitions")
    terminations = np.asarray(episode["terminations"], dtype=bool).reshape(-1)
    truncations = np.asarray(episode["truncations"], dtype=bool).reshape(-1)
    if len(terminations) != n_steps or len(truncations) != n_steps:
        raise ValueError(
            f"rewards, terminations and truncations must have the same length, "
            f"got {n_steps}, {len(terminations)}, {len(truncations)}"
        )
    early = np.flatnonzero(np.logical_or(terminations[:-1], truncations[:-1]))
    if early.size:
        raise ValueError(
            f"The episode is terminated or truncated at step {early[0]} of {n_steps}, before its last step: an episode "
            "ends at its first termination or truncation, so split it into two episodes there"
        )
    observations = _as_tree(episode["observations"], observation_space, n_steps + 1, "observations")
    actions = _as_tree(episode["actions"], action_space, n_steps, "actions")
    if isinstance(action_space, gym.spaces.Box):
        _check_actions(actions, action_space)
    infos = episode.get("infos")
    if infos is not None:
        infos = _as_infos(infos, n_steps + 1)
    seed = episode.get("seed")
    return EpisodeBuffer(
        id=episode_id,
        seed=None if seed is None else int(seed),
        observations=observations,
        actions=actions,
        rewards=rewards,  # type: ignore[arg-type]
        terminations=terminations,  # type: ignore[arg-type]
        truncations=truncations,  # type: ignore[arg-type]
        infos=infos,
    )


def _episodes_to_buffers(
    episodes: Iterable[Mapping[str, Any]], observation_space: gym.Space, action_space: gym.Space
) -> list[EpisodeBuffer]:
    """``episode_to_buffer`` for every episode; an error names the episode."""
    buffers = []
    for index, episode in enumerate(episodes):
        try:
            buffers.append(episode_to_buffer(episode, observation_space, action_space))
        except ValueError as error:
            raise ValueError(f"Episode {index}: {error}") from error
    return buffers


def write_dataset(
    dataset_id: str,
    episodes: Iterable[Mapping[str, Any]],
    env_id: str | EnvSpec | gym.Env | None,
    ref_min_score: float | None = None,
    ref_max_score: float | None = None,
    *,
    observation_space: gym.Space | None = None,
    action_space: gym.Space | None = None,
    eval_env: str | EnvSpec | gym.Env | None = None,
    description: str | None = None,
    algorithm_name: str | None = None,
    author: str | None = None,
    author_email: str | None = None,
    code_permalink: str | None = None,
    collection_info: Mapping[str, Any] | None = None,
    num_episodes_average_score: int | None = None,
    jpeg_encoding: bool = True,
    data_format: str = "hdf5",
    overwrite: bool = False,
) -> minari.MinariDataset:
    """
    Write episodes held as numpy arrays into a new local Minari dataset.

    :param dataset_id: Minari dataset id, e.g. ``local/hopper/medium-v0``
    :param episodes: Episodes as dicts of numpy arrays, see ``episode_to_buffer``
    :param env_id: Environment the data comes from (id, spec or instance; an instance keeps its ``gym.make`` kwargs),
        or None, then ``observation_space`` and ``action_space`` are required
    :param ref_min_score: Reference return of a random policy, for ``minari.get_normalized_score`` (give both or none)
    :param ref_max_score: Reference return of an expert policy
    :param observation_space: Observation space (default: the environment's)
    :param action_space: Action space (default: the environment's)
    :param eval_env: Environment to evaluate on (default: ``env_id``)
    :param description: Free-text description of the dataset
    :param algorithm_name: Name of the data-collecting policy
    :param author: Author name
    :param author_email: Author email
    :param code_permalink: Link to the code that made the dataset
    :param collection_info: JSON-serialisable settings of the collection, stored in the metadata
        under ``sb3_moorl_collection``
    :param num_episodes_average_score: Number of episodes the reference scores were averaged over (metadata only)
    :param jpeg_encoding: JPEG-encode image observations (lossy); False stores raw uint8 arrays
    :param data_format: Minari storage format ("hdf5" or "arrow")
    :param overwrite: Replace an existing dataset with the same id
    :return: The new dataset
    """
    if (ref_min_score is None) != (ref_max_score is None):
        raise ValueError("Give both ref_min_score and ref_max_score, or neither")
    check_reference_scores(ref_min_score, ref_max_score, require_order=False)  # the collector's may be measured
    make_minari_store_absolute()  # Minari cannot write into a relative store
    if isinstance(env_id, str):
        ensure_env_registered(env_id)
    elif isinstance(eval_env, str):
        ensure_env_registered(eval_env)
    _check_specs(env_id=env_id, eval_env=eval_env)
    env: gym.Env | None = None
    if env_id is not None and (observation_space is None or action_space is None):
        env = env_id if isinstance(env_id, gym.Env) else gym.make(env_id)
        observation_space = observation_space or env.observation_space
        action_space = action_space or env.action_space
    if observation_space is None or action_space is None:
        raise ValueError("observation_space and action_space are required when env_id is None")

    # Convert (and check) everything before creating the dataset folder
    buffers = _episodes_to_buffers(episodes, observation_space, action_space)
    if not buffers:
        raise ValueError("No episodes to write")
    if eval_env is None and env_id is not None:
        eval_env = env_id
    kwargs: dict[str, Any] = {}
    if ref_max_score is not None:
        kwargs = dict(ref_min_score=float(ref_min_score), ref_max_score=float(ref_max_score))  # type: ignore[arg-type]
        if num_episodes_average_score is not None:
            kwargs["num_episodes_average_score"] = int(num_episodes_average_score)
    with _replacing(dataset_id, overwrite):
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=_MINARI_NONE_WARNINGS)
            if env_id is None:
                warnings.filterwarnings("ignore", message="env_spec is None")
            dataset = minari.create_dataset_from_buffers(
                dataset_id=dataset_id,
                buffer=buffers,
                env=env_id,
                eval_env=eval_env,
                algorithm_name=algorithm_name,
                author=author,
                author_email=author_email,
                code_permalink=code_permalink,
                action_space=action_space,
                observation_space=observation_space,
                description=description,
                data_format=data_format,
                jpeg_encoding=jpeg_encoding,
                **kwargs,
            )
        extra: dict[str, Any] = {}
        if ref_max_score is not None and "ref_max_score" not in dataset.storage.metadata:
            # Minari stores the reference scores only when there is an environment spec
            extra.update(kwargs)
        if collection_info is not None:
            extra[COLLECTION_METADATA_KEY] = dict(collection_info)
        if extra:
            dataset.storage.update_metadata(extra)
    if env is not None and env is not env_id:
        env.close()
    return dataset


def read_episodes(dataset: minari.MinariDataset) -> Iterable[dict[str, Any]]:
    """
    Iterate over the episodes of a dataset as dicts of numpy arrays (the input format of ``write_dataset``).

    :param dataset: Minari dataset
    :return: Generator of episode dicts
    """
    try:
        seeds = [metadata.get("seed") for metadata in dataset.storage.get_episode_metadata(dataset.episode_indices)]
    except OSError as error:  # a data file cut short
        raise unreadable_data_file(dataset, error) from error
    for episode, seed in zip(iterate_episodes(dataset), seeds, strict=True):
        out = {key: getattr(episode, key) for key in ("observations", "actions", "rewards", "terminations", "truncations")}
        if episode.infos:
            out["infos"] = episode.infos
        if seed is not None:
            out["seed"] = seed
        yield out


def _check_same_environment(first: minari.MinariDataset, other: minari.MinariDataset) -> None:
    """The same environment id, and the same ``gym.make`` arguments (dynamics, rewards, maze, time limit)."""
    env_a = first.env_spec.id if first.env_spec is not None else None
    env_b = other.env_spec.id if other.env_spec is not None else None
    if env_a != env_b:
        raise ValueError(f"Datasets {first.id!r} ({env_a}) and {other.id!r} ({env_b}) come from different environments")
    if first.env_spec is None or other.env_spec is None:
        return
    differences = spec_differences(first.env_spec, other.env_spec)
    if differences:
        details = ", ".join(differences)
        raise ValueError(
            f"Datasets {first.id!r} and {other.id!r} come from {env_a} made with other arguments ({details}): "
            "their transitions follow other dynamics or rewards."
        )


def combine_datasets(
    dataset_ids: list[str],
    dataset_id: str,
    *,
    ref_min_score: float | None = None,
    ref_max_score: float | None = None,
    description: str | None = None,
    overwrite: bool = False,
) -> minari.MinariDataset:
    """
    Concatenate datasets of the same environment into a new one (as D4RL's medium-expert = medium + expert).

    Unlike ``minari.combine_datasets``, the reference scores and the storage settings (format, JPEG encoding)
    are kept. Image observations are decoded and written again: JPEG-encoded ones take a second lossy pass. The
    episodes go through ``write_dataset``'s checks: one terminated or truncated before its last step (possible in a
    hand-made source, which training reads with a warning) is refused.

    :param dataset_ids: Ids of the local datasets to concatenate, in order
    :param dataset_id: Id of the new dataset
    :param ref_min_score: Reference random return (default: the first dataset's)
    :param ref_max_score: Reference expert return (default: the first dataset's)
    :param description: Description (default: names the combined datasets)
    :param overwrite: Replace an existing dataset with the same id
    :return: The new dataset
    """
    if len(dataset_ids) < 2:
        raise ValueError("Give at least two datasets to combine")
    if dataset_id in dataset_ids:
        raise ValueError("The combined dataset id must differ from the source ids")
    repeated = sorted({source_id for source_id in dataset_ids if dataset_ids.count(source_id) > 1})
    if repeated:
        their = "its" if len(repeated) == 1 else "their"
        raise ValueError(f"{', '.join(map(repr, repeated))} named more than once: {their} episodes would be written twice")
    # Before the sources are read
    if (ref_min_score is None) != (ref_max_score is None):
        raise ValueError("Give both ref_min_score and ref_max_score, or neither (the first dataset's)")
    check_reference_scores(ref_min_score, ref_max_score)
    for source_id in dataset_ids:
        if not dataset_exists(source_id):
            raise FileNotFoundError(f"No local Minari dataset with id {source_id!r} in {minari_store()}")
    check_dataset_id(dataset_id, overwrite=overwrite)
    sources = [load_minari_dataset(source_id) for source_id in dataset_ids]  # a damaged copy named
    first = sources[0]
    for other in sources[1:]:
        if other.observation_space != first.observation_space or other.action_space != first.action_space:
            raise ValueError(f"Datasets {first.id!r} and {other.id!r} have different observation or action spaces")
        _check_same_environment(first, other)

    metadata = first.storage.metadata
    if ref_min_score is None and ref_max_score is None:
        first_refs = read_reference_scores(first)
        ref_min_score, ref_max_score = first_refs or (None, None)
        for other in sources[1:]:
            other_refs = read_reference_scores(other)
            if other_refs != first_refs:
                warnings.warn(
                    f"Reference scores differ between {first.id!r} {first_refs} and {other.id!r} {other_refs}; "
                    "using the first dataset's"
                )
    if description is None:
        description = "Concatenation of " + " + ".join(dataset_ids) + "."
    env_spec = first.env_spec
    eval_spec = first.storage.metadata.get("eval_env_spec")
    if env_spec is not None:
        ensure_env_registered(env_spec.id)
    episodes = [episode for source in sources for episode in read_episodes(source)]
    # The sources' episodes cut by their step budget, renumbered: the summary leaves them out of the returns
    cut_episodes, offset = [], 0
    for source in sources:
        source_info = source.storage.metadata.get(COLLECTION_METADATA_KEY) or {}
        cut_episodes += [offset + int(i) for i in source_info.get("cut_episodes", [])]
        offset += source.total_episodes
    collection_info = {
        "quality": "combined",
        "combined_datasets": list(dataset_ids),
        "sources": [source.storage.metadata.get(COLLECTION_METADATA_KEY) for source in sources],
        "cut_episodes": cut_episodes,
    }
    authors = set().union(*(source.storage.metadata.get("author", set()) for source in sources))
    dataset = write_dataset(
        dataset_id,
        episodes,
        env_spec,
        ref_min_score,
        ref_max_score,
        observation_space=first.observation_space,
        action_space=first.action_space,
        eval_env=EnvSpec.from_json(eval_spec) if isinstance(eval_spec, str) else None,
        description=description,
        algorithm_name=" + ".join(str(source.storage.metadata.get("algorithm_name", "unknown")) for source in sources),
        author=", ".join(sorted(authors)) if authors else None,
        code_permalink=metadata.get("code_permalink"),
        collection_info=collection_info,
        num_episodes_average_score=metadata.get("num_episodes_average_score"),
        jpeg_encoding=bool(metadata.get("jpeg_encoding", True)),
        data_format=str(metadata.get("data_format", "hdf5")),
        overwrite=True,  # the id was checked above
    )
    dataset.storage.update_metadata({"combined_datasets": list(dataset_ids)})
    return dataset

"""
A user's own SB3 data as a Minari dataset: the transitions of a replay buffer saved with ``save_replay_buffer``
(issue #38; SB3 issues #278 and #1673, d3rlpy #177: "train with SB3, save the replay buffer and then transform it").

The dataset holds what a rollout of the same steps would have recorded (``rollouts.rollout``, ``TransitionRecorder``):

- each environment of the buffer (each column of its ``(buffer_size, n_envs, ...)`` arrays) is its own stream of
  transitions, in time order (a full buffer's oldest row is at ``pos``); the dataset holds stream 0's episodes, then
  stream 1's, ...
- an episode goes on from one transition to the next only when SB3 recorded no done at the first and the first's next
  observation is the second's observation; an episode ends at a done: a termination, or a truncation where SB3
  recorded a timeout (``TimeLimit.truncated``, kept with ``handle_timeout_termination``, SB3's default). Where the
  observations do not follow on without a done (the environment was reset in between: a second ``learn()`` with
  ``reset_num_timesteps=True``), the episode is cut there: marked truncated, and the next one starts;
- the episode in progress at a stream's end is marked truncated; with the episode that a full buffer's oldest rows
  start in the middle of, it is listed in the metadata's ``cut_episodes`` (left out of the dataset's returns);
- values are in the environment's units: SB3 stores Box actions rescaled to [-1, 1] (``_sample_action`` stores
  ``policy.scale_action(action)``), they are rescaled back (``policy.unscale_action``); observations and rewards are
  stored as the environment gave them (``_store_transition`` stores VecNormalize's original ones), images
  channel-first (``VecTransposeImage``) are put back channel-last, as the environment gives them.
"""

from __future__ import annotations

import os
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import minari
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer, RolloutBuffer
from stable_baselines3.common.preprocessing import is_image_space, is_image_space_channels_first
from stable_baselines3.common.save_util import load_from_pkl
from stable_baselines3.common.vec_env import VecTransposeImage

from sb3_moorl.datasets.collect import check_collection_settings, collection_reference_scores
from sb3_moorl.datasets.envs import make_env
from sb3_moorl.datasets.scoring import REF_SEED
from sb3_moorl.datasets.summary import summarize_dataset
from sb3_moorl.datasets.writer import check_dataset_id, write_dataset

# What a buffer that recorded no timeouts (handle_timeout_termination=False) means by its dones
DONES_AS = ("terminations", "truncations")

# Tolerance on SB3's rescaled actions: float32 round-off of [-1, 1]
_SCALED_TOLERANCE = 1e-5

Tree = Any  # an array, or a dict of arrays (Dict observation spaces)


@dataclass
class ReplayBufferEpisodes:
    """
    The episodes of a replay buffer, in the input format of ``write_dataset``.

    :param episodes: The episodes, stream after stream (environment 0's first), each in time order
    :param cut_episodes: Indices of the episodes whose return is partial: unfinished at a stream's end, cut where the
        observations do not follow on, or started before a full buffer's oldest row
    :param split_episodes: Indices of the episodes cut where the next observation is not the next transition's
        observation and SB3 recorded no done (the environment was reset in between)
    :param streams: For each environment of the buffer: ``env_index``, ``first_episode``, ``n_episodes``, ``n_steps``
    :param dropped_rows: Rows left out: with ``optimize_memory_usage``, a full buffer's oldest row per environment
        (its observation was overwritten by the newest next observation)
    """

    episodes: list[dict[str, Any]]
    cut_episodes: list[int] = field(default_factory=list)
    split_episodes: list[int] = field(default_factory=list)
    streams: list[dict[str, int]] = field(default_factory=list)
    dropped_rows: int = 0

    @property
    def n_steps(self) -> int:
        """:return: The number of transitions"""
        return sum(len(episode["rewards"]) for episode in self.episodes)


# ---------------------------------------------------------------- reading the file


def read_replay_buffer(path: str | os.PathLike[str]) -> ReplayBuffer:
    """
    Read a replay buffer saved with ``save_replay_buffer``: SB3's plain pickle, or the compact one of
    ``MOORL.save_replay_buffer`` (``sb3_moorl.checkpoints.CompactReplayBuffer``, which unpickles to SB3's buffer).
    The file is only read. Unpickling runs code named in the file: read only files you trust.

    :param path: The pickle file (SB3's loaders also try ``path + ".pkl"``)
    :return: The replay buffer
    """
    path = os.fspath(path)
    fix = "Pass a file written by model.save_replay_buffer(path) (SAC, TD3, ..., MOORL), complete."
    try:
        buffer = load_from_pkl(path)
    except FileNotFoundError as error:
        raise FileNotFoundError(f"No replay buffer file {path!r} (nor {path + '.pkl'!r})") from error
    except ImportError as error:
        raise ValueError(
            f"The replay buffer file {path!r} names a module that cannot be imported ({error}): install the package "
            "that saved it (e.g. sb3-contrib) in this environment."
        ) from error
    except OSError as error:
        raise ValueError(f"The replay buffer file {path!r} cannot be read: {error}") from error
    except Exception as error:  # what unpickling foreign bytes raises varies: UnpicklingError, EOFError, ...
        real_path = path if os.path.exists(path) else path + ".pkl"
        if zipfile.is_zipfile(real_path):
            raise ValueError(
                f"{path!r} is a zip file, as model.save() writes a model, not a replay buffer. Save the buffer with "
                "model.save_replay_buffer(path) and pass that file."
            ) from error
        raise ValueError(
            f"The replay buffer file {path!r} cannot be unpickled ({type(error).__name__}: {error}): it is truncated "
            f"or not a pickle. {fix}"
        ) from error
    if isinstance(buffer, RolloutBuffer):
        raise ValueError(f"{path!r} holds an on-policy {type(buffer).__name__} (PPO, A2C), not a replay buffer. {fix}")
    if not isinstance(buffer, ReplayBuffer):
        kind = f"{type(buffer).__module__}.{type(buffer).__name__}"
        raise ValueError(f"{path!r} holds a {kind}, not an SB3 replay buffer. {fix}")
    return buffer


# ---------------------------------------------------------------- spaces


def _space_transposes(buffer_space: spaces.Space, env_space: spaces.Space, name: str = "observation space") -> Any:
    """
    :return: Whether the buffer holds the environment's images channel-first (SB3's ``VecTransposeImage``): a bool,
        or a dict of them for Dict spaces; a ``ValueError`` when the buffer's space is not the environment's
    """
    if isinstance(buffer_space, spaces.Dict) and isinstance(env_space, spaces.Dict):
        if set(buffer_space.spaces) == set(env_space.spaces):
            return {key: _space_transposes(buffer_space[key], env_space[key], name) for key in env_space.spaces}
    elif buffer_space == env_space:
        return False
    elif (
        isinstance(env_space, spaces.Box)
        and is_image_space(env_space)
        and not is_image_space_channels_first(env_space)
        and VecTransposeImage.transpose_space(env_space) == buffer_space
    ):
        return True
    raise ValueError(f"{name}: {buffer_space} in the buffer, {env_space} in the environment")


def _check_spaces(
    buffer: ReplayBuffer, env_space: tuple[spaces.Space, spaces.Space], env_name: str = "this environment", source: str = ""
) -> Any:
    """The buffer's spaces against the environment's; :return: the observations' transposes (``_space_transposes``)"""
    problems, transposes = [], False
    try:
        transposes = _space_transposes(buffer.observation_space, env_space[0])
    except ValueError as error:
        problems.append(str(error))
    if buffer.action_space != env_space[1]:
        problems.append(f"action space: {buffer.action_space} in the buffer, {env_space[1]} in the environment")
    if problems:
        raise ValueError(
            f"The replay buffer{source} was not filled in {env_name}: its spaces differ ({'; '.join(problems)}). Pass the "
            "environment it was filled in (--env, and its gym.make arguments with --env-kwargs)."
        )
    return transposes


# ---------------------------------------------------------------- converting


def _map(function: Callable[..., np.ndarray], *trees: Tree) -> Tree:
    if isinstance(trees[0], dict):
        return {key: function(*(tree[key] for tree in trees)) for key in trees[0]}
    return function(*trees)


def _take(tree: Tree, rows: np.ndarray | slice, column: int | None = None) -> Tree:
    """:return: ``tree[rows, column]`` (``tree[rows]`` without a column), for an array or each array of a dict"""
    if isinstance(tree, dict):
        return {key: _take(values, rows, column) for key, values in tree.items()}
    return tree[rows] if column is None else tree[rows, column]


def _concatenate(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    return np.concatenate([first, second])


def _rows_equal(first: Tree, second: Tree) -> np.ndarray:
    """:return: For each row, whether ``first`` and ``second`` hold the same values (NaN equal to NaN)"""
    if isinstance(first, dict):
        return np.logical_and.reduce([_rows_equal(first[key], second[key]) for key in first])
    a, b = first.reshape(len(first), -1), second.reshape(len(second), -1)
    equal = a == b
    if a.dtype.kind == "f":
        equal |= np.isnan(a) & np.isnan(b)
    return equal.all(axis=1)


def _observations_in_env_units(values: Tree, space: spaces.Space, transposes: Any) -> Tree:
    """Buffer observations (SB3's shapes: Discrete as (n, 1), images maybe channel-first) as the environment gives them."""
    if isinstance(space, spaces.Dict):
        return {key: _observations_in_env_units(values[key], space[key], transposes[key]) for key in space.spaces}
    if transposes:
        values = np.moveaxis(values, 1, -1)  # (n, C, H, W) -> (n, H, W, C): VecTransposeImage undone
    assert space.shape is not None and space.dtype is not None
    return np.ascontiguousarray(values.reshape(len(values), *space.shape), dtype=space.dtype)


def _actions_in_env_units(actions: np.ndarray, space: spaces.Space, scaled_actions: bool) -> np.ndarray:
    """Buffer actions as the environment took them: reshaped to its space, Box ones rescaled from SB3's [-1, 1]."""
    assert space.shape is not None and space.dtype is not None
    actions = actions.reshape(len(actions), *space.shape)
    if not isinstance(space, spaces.Box) or not scaled_actions:
        return actions.astype(space.dtype)
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise ValueError(
            f"The action space {space} has infinite bounds: SB3 cannot have rescaled its actions to [-1, 1]. If the "
            "buffer holds the actions the environment took (filled by hand), pass --raw-actions (scaled_actions=False)."
        )
    values = actions.astype(np.float64)
    outside = ~(np.abs(values) <= 1.0 + _SCALED_TOLERANCE)  # NaN counts as outside
    if outside.any():
        raise ValueError(
            f"{int(outside.sum())} stored action values lie outside [-1, 1] (e.g. {values[outside][0]:g}), where SB3's "
            "off-policy algorithms store Box actions rescaled: this buffer holds other actions. If it holds the "
            "actions the environment took (a buffer filled by hand with replay_buffer.add), pass --raw-actions "
            "(scaled_actions=False)."
        )
    # policy.unscale_action, then the bounds (float32 round-off of actions at the bounds)
    unscaled = np.clip(low + 0.5 * (values + 1.0) * (high - low), low, high)
    return unscaled.astype(space.dtype)


def _stream_rows(buffer: ReplayBuffer) -> tuple[np.ndarray, int]:
    """:return: The buffer's rows holding transitions, oldest first, and the rows left out"""
    size, pos = buffer.buffer_size, buffer.pos
    if not buffer.full:
        return np.arange(pos), 0
    rows = (pos + np.arange(size)) % size  # a full buffer's oldest row is at pos
    if buffer.optimize_memory_usage:
        # observations[pos] holds the newest transition's next observation: the oldest transition lost its own
        return rows[1:], 1
    return rows, 0


def replay_buffer_episodes(
    buffer: ReplayBuffer,
    observation_space: spaces.Space,
    action_space: spaces.Space,
    *,
    scaled_actions: bool = True,
    dones_as: str | None = None,
) -> ReplayBufferEpisodes:
    """
    Split a replay buffer's transitions into episodes, in the environment's units (see the module's docstring).

    :param buffer: The replay buffer (``ReplayBuffer``, ``DictReplayBuffer`` and their subclasses; any ``n_envs``)
    :param observation_space: The environment's observation space (the buffer's, or its channel-last images)
    :param action_space: The environment's action space (the buffer's)
    :param scaled_actions: The buffer holds Box actions rescaled to [-1, 1], as SB3's off-policy algorithms store them;
        False: the actions the environment took (a buffer filled by hand with ``replay_buffer.add``)
    :param dones_as: For a buffer that recorded no timeouts (``handle_timeout_termination=False``, which
        ``optimize_memory_usage`` requires): ``"terminations"`` (default: what SB3 trained on) or ``"truncations"``
        (a task that never terminates, e.g. Pendulum)
    :return: The episodes and where they come from
    """
    if dones_as is not None and dones_as not in DONES_AS:
        raise ValueError(f"dones_as must be one of {DONES_AS}, got {dones_as!r}")
    if dones_as is not None and buffer.handle_timeout_termination:
        raise ValueError(
            "The buffer recorded its timeouts (handle_timeout_termination=True): its dones are terminations, and "
            "truncations where SB3 recorded a timeout. Leave --dones-as (dones_as) out."
        )
    transposes = _check_spaces(buffer, (observation_space, action_space), "this environment")
    rows, dropped = _stream_rows(buffer)
    if len(rows) == 0:
        raise ValueError(
            "The replay buffer holds no transitions (pos 0, not full): save it after the model has collected some."
        )
    observations: Tree = buffer.observations
    optimized = bool(buffer.optimize_memory_usage)
    next_observations: Tree = buffer.observations if optimized else buffer.next_observations
    next_rows = (rows + 1) % buffer.buffer_size if optimized else rows
    timeouts = buffer.timeouts if buffer.handle_timeout_termination else np.zeros_like(buffer.dones)

    result = ReplayBufferEpisodes(episodes=[], dropped_rows=dropped * buffer.n_envs)
    for env_index in range(buffer.n_envs):
        obs = _take(observations, rows, env_index)
        next_obs = _take(next_observations, next_rows, env_index)
        dones = buffer.dones[rows, env_index].astype(bool)
        truncated = dones & timeouts[rows, env_index].astype(bool)
        if dones_as == "truncations":
            truncated = dones.copy()
        terminated = dones & ~truncated
        if optimized and dones[:-1].any():
            first = int(np.flatnonzero(dones[:-1])[0])
            raise ValueError(
                f"The replay buffer was filled with optimize_memory_usage=True, where SB3 keeps observations and next "
                f"observations in one array: the last observation of each episode that ended in it "
                f"({int(dones[:-1].sum())} in environment {env_index}, the first at row {int(rows[first])}) was "
                "overwritten by the next episode's first one, and cannot be recovered. Only buffers without an episode "
                "end (but at their newest row) can be converted: fill the buffer with optimize_memory_usage=False (the "
                "default), or collect the dataset with `python -m sb3_moorl.datasets collect`."
            )
        # An episode goes on only without a done, and where the next observation is the next transition's observation
        follows = np.zeros(len(rows), dtype=bool)
        follows[:-1] = ~dones[:-1] & _rows_equal(_take(next_obs, slice(0, -1)), _take(obs, slice(1, None)))
        split = ~dones & ~follows
        split[-1] = False  # the stream's end is not a split
        ends = np.flatnonzero(~follows)
        obs = _observations_in_env_units(obs, observation_space, transposes)
        next_obs = _observations_in_env_units(next_obs, observation_space, transposes)
        actions = _actions_in_env_units(buffer.actions[rows, env_index], action_space, scaled_actions)
        rewards = buffer.rewards[rows, env_index].astype(np.float64)
        first_episode, start = len(result.episodes), 0
        for end in ends.tolist():
            index = len(result.episodes)
            steps, last = slice(start, end + 1), slice(end, end + 1)
            truncations = truncated[steps].copy()
            truncations[-1] |= not dones[end]  # unfinished at the stream's end, or split
            result.episodes.append(
                {
                    "observations": _map(_concatenate, _take(obs, steps), _take(next_obs, last)),
                    "actions": actions[steps],
                    "rewards": rewards[steps],
                    "terminations": terminated[steps],
                    "truncations": truncations,
                }
            )
            if not dones[end] or (start == 0 and buffer.full):
                result.cut_episodes.append(index)
            if split[end]:
                result.split_episodes.append(index)
            start = end + 1
        result.streams.append(
            {
                "env_index": env_index,
                "first_episode": first_episode,
                "n_episodes": len(result.episodes) - first_episode,
                "n_steps": len(rows),
            }
        )
    return result


# ---------------------------------------------------------------- the dataset


def dataset_from_replay_buffer(
    buffer: str | os.PathLike[str] | ReplayBuffer,
    env_id: str,
    dataset_id: str,
    *,
    env_kwargs: dict[str, Any] | None = None,
    scaled_actions: bool = True,
    dones_as: str | None = None,
    ref_min_score: float | None = None,
    ref_max_score: float | None = None,
    ref_random_episodes: int = 100,
    ref_seed: int = REF_SEED,
    description: str | None = None,
    author: str | None = None,
    code_permalink: str | None = None,
    jpeg_encoding: bool = False,
    overwrite: bool = False,
    verbose: int = 1,
) -> minari.MinariDataset:
    """
    Write the transitions of an SB3 replay buffer as a local Minari dataset (HDF5), all or nothing: on any error
    (spaces that differ from the environment's, a file that is not a replay buffer, ...) nothing is written.
    The buffer (or its file) is only read.

    :param buffer: A file written by ``save_replay_buffer`` (SB3's pickle or MOORL's compact one), or a replay buffer
        (``model.replay_buffer``)
    :param env_id: The environment the buffer was filled in (gymnasium id), recorded in the dataset
    :param dataset_id: Minari dataset id, e.g. ``local/pendulum/sac-replay-v0``
    :param env_kwargs: Keyword arguments of ``gym.make`` (e.g. ``{"max_episode_steps": 200}``), recorded too
    :param scaled_actions: The buffer holds Box actions rescaled to [-1, 1], as SB3's off-policy algorithms store them;
        False: the actions the environment took (a buffer filled by hand with ``replay_buffer.add``)
    :param dones_as: For a buffer that recorded no timeouts (``handle_timeout_termination=False``): its dones are
        ``"terminations"`` (default) or ``"truncations"``
    :param ref_min_score: Reference random return (default: measured over ``ref_random_episodes`` when
        ``ref_max_score`` is given)
    :param ref_max_score: Reference expert return (default: none, and no normalised score)
    :param ref_random_episodes: Episodes to measure the random reference return
    :param ref_seed: Seed of that measurement
    :param description: Text prepended to the generated description
    :param author: Author stored in the metadata
    :param code_permalink: Code link stored in the metadata
    :param jpeg_encoding: JPEG-encode image observations (lossy, Minari's default for new data); by default they are
        stored exact, since a conversion must not change the user's data
    :param overwrite: Replace an existing dataset with the same id
    :param verbose: 0: silent, 1: print the summary
    :return: The new dataset
    """
    if ref_min_score is not None and ref_max_score is None:
        raise ValueError("Give ref_max_score (--ref-max-score) too: a replay buffer has no expert to measure it")
    check_collection_settings(
        counts=dict(ref_random_episodes=ref_random_episodes), non_negative={}, ref_scores=(ref_min_score, ref_max_score)
    )
    check_dataset_id(dataset_id, overwrite)  # fail early; an existing dataset is replaced only when writing
    start = time.perf_counter()
    path = None if isinstance(buffer, ReplayBuffer) else os.fspath(buffer)
    replay_buffer = buffer if isinstance(buffer, ReplayBuffer) else read_replay_buffer(buffer)
    env = make_env(env_id, env_kwargs)
    try:
        # Named here: the file, and the environment
        _check_spaces(replay_buffer, (env.observation_space, env.action_space), env_id, "" if path is None else f" {path!r}")
        try:
            converted = replay_buffer_episodes(
                replay_buffer, env.observation_space, env.action_space, scaled_actions=scaled_actions, dones_as=dones_as
            )
        except ValueError as error:
            if path is None:
                raise
            raise ValueError(f"{path!r}: {error}") from error
        if ref_max_score is not None:  # the random return measured when not given, as `collect` measures it
            ref_min_score, ref_max_score, _ = collection_reference_scores(
                env, None, ref_min_score, ref_max_score, 1, ref_random_episodes, ref_seed, lambda message: None
            )
        info: dict[str, Any] = {
            "quality": "replay-buffer",
            "env_id": env_id,
            "env_kwargs": env_kwargs or {},
            "n_steps": converted.n_steps,
            "replay_buffer": {
                "path": path,
                "class": type(replay_buffer).__name__,
                "buffer_size": int(replay_buffer.buffer_size),
                "n_envs": int(replay_buffer.n_envs),
                "full": bool(replay_buffer.full),
                "pos": int(replay_buffer.pos),
                "optimize_memory_usage": bool(replay_buffer.optimize_memory_usage),
                "handle_timeout_termination": bool(replay_buffer.handle_timeout_termination),
                "scaled_actions": scaled_actions,
                "dones_as": dones_as,
                "dropped_rows": converted.dropped_rows,
            },
            "streams": converted.streams,
            "cut_episodes": converted.cut_episodes,
            "split_episodes": converted.split_episodes,
            "ref_random_episodes": ref_random_episodes if ref_max_score is not None else None,
            "ref_seed": ref_seed if ref_max_score is not None else None,
        }
        text = (
            f"Transitions of an SB3 {type(replay_buffer).__name__} ({converted.n_steps} steps, "
            f"{replay_buffer.n_envs} environment(s)) on {env_id}, split into episodes where SB3 recorded a done."
        )
        if ref_max_score is not None:
            text += f" Reference scores: random {ref_min_score:.2f}, expert {ref_max_score:.2f}."
        text += " Made with sb3_moorl.datasets from-replay-buffer."
        dataset = write_dataset(
            dataset_id,
            converted.episodes,
            env,
            ref_min_score,
            ref_max_score,
            description=f"{description} {text}" if description else text,
            algorithm_name=f"SB3 replay buffer ({type(replay_buffer).__name__})",
            author=author,
            code_permalink=code_permalink,
            collection_info={**info, "collection_time_s": round(time.perf_counter() - start, 1)},
            jpeg_encoding=jpeg_encoding,
            overwrite=overwrite,
        )
    finally:
        env.close()
    if verbose >= 1:
        print(summarize_dataset(dataset))
    return dataset

"""
Resumable long runs: a folder of checkpoints, written so that an interruption at any moment leaves the last complete
one readable (issue #18: the learning benchmark's cells; issue #16: medium-replay training runs).

Layout: ``<folder>/step_<N>/`` holds what the run saves (an SB3 model, its replay buffer, ...) and ``state.json``;
``<folder>/latest`` names the newest complete checkpoint. It is replaced atomically once that checkpoint is
written, and the older checkpoints are removed after it.

A replay buffer is pickled with its filled rows only, and a next observation that is the next row's observation only
once (``CompactReplayBuffer``): SB3 pickles the whole preallocated buffer, 294 MiB for a 1M-transition Walker2d
buffer however few transitions it holds (2.9 MiB with the filled rows alone at 10K; 1.73 MB instead of 3.08 MB for a
10K-step HalfCheetah buffer with its next observations shared).
``CompactReplayBufferMixin`` gives an algorithm both ways: it saves compact buffers, and refuses to load a file that
cannot be read or was filled by another environment or model (the model keeps its own buffer).
"""

from __future__ import annotations

import io
import json
import os
import pathlib
import pickle
import shutil
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.save_util import save_to_pkl

from sb3_moorl.offline.buffer import n_step_settings

if TYPE_CHECKING:
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    _Algorithm = OffPolicyAlgorithm  # what the mixin is mixed into, for mypy
else:
    _Algorithm = object

LATEST = "latest"
STATE = "state.json"


def _latest_name(folder: str) -> str | None:
    pointer = os.path.join(folder, LATEST)
    if not os.path.exists(pointer):
        return None
    with open(pointer) as file:
        return file.read().strip()


def read_checkpoint(folder: str) -> dict[str, Any] | None:
    """
    Read the latest complete checkpoint of a folder.

    :param folder: The checkpoint folder
    :return: Its ``state.json``, with ``path`` (the checkpoint's own folder) added; None if there is none
    """
    name = _latest_name(folder)
    if name is None:
        return None
    path = os.path.join(folder, name)
    if not os.path.isfile(os.path.join(path, STATE)):
        # A run writing beside the reader (a report of running cells) may have replaced `latest` and removed this one
        newer = _latest_name(folder)
        if newer is not None and newer != name:
            name, path = newer, os.path.join(folder, newer)
    if not os.path.isfile(os.path.join(path, STATE)):
        raise FileNotFoundError(
            f"Checkpoint folder {folder}: {LATEST!r} names {name}, which has no {STATE} (removed or moved by hand?). "
            f"Put {name} back, or remove the folder to start the run again."
        )
    with open(os.path.join(path, STATE)) as file:
        state = json.load(file)
    state["path"] = path
    return state


def write_checkpoint(folder: str, num_timesteps: int, save: Callable[[str], None], state: dict[str, Any]) -> str:
    """
    Write a checkpoint: ``save`` fills its folder, ``state.json`` follows, then ``latest`` points to it and the
    older checkpoints are removed.

    :param folder: The checkpoint folder
    :param num_timesteps: The run's step count, which names the checkpoint (``step_<N>``, or ``step_<N>.1`` where
        ``step_<N>`` is the latest)
    :param save: Writes the run's files into the folder it is given
    :param state: JSON-serialisable state (``num_timesteps`` is added)
    :return: The new checkpoint's folder
    """
    num_timesteps = int(num_timesteps)  # SB3's count may be a numpy integer
    try:  # before save(): a state that JSON cannot hold fails now, not after minutes of saving
        state_json = json.dumps({**state, "num_timesteps": num_timesteps})
    except TypeError as error:
        raise TypeError(f"Checkpoint state must be JSON-serialisable (plain numbers, str, lists, dicts): {error}") from error
    name = f"step_{num_timesteps}"
    if name == _latest_name(folder):
        # Another checkpoint at the same step (a resumed run that saves again at once): never written over the
        # complete one that `latest` names, which an interruption would break
        name += ".1"
    path = os.path.join(folder, name)
    shutil.rmtree(path, ignore_errors=True)  # what an interrupted write left, never the latest
    os.makedirs(path)
    save(path)
    with open(os.path.join(path, STATE), "w") as file:
        file.write(state_json)
    with open(os.path.join(folder, LATEST + ".tmp"), "w") as file:
        file.write(name)
    os.replace(os.path.join(folder, LATEST + ".tmp"), os.path.join(folder, LATEST))  # now the checkpoint is complete
    for other in os.listdir(folder):
        if other.startswith("step_") and other != name:
            shutil.rmtree(os.path.join(folder, other), ignore_errors=True)
    return path


def remove_checkpoints(folder: str) -> None:
    """
    Remove what ``write_checkpoint`` wrote into a folder (``step_*``, ``latest``), then the folder if nothing else
    is left in it: a folder the user named may hold other files.

    :param folder: The checkpoint folder
    """
    if not os.path.isdir(folder):
        return
    for name in os.listdir(folder):
        path = os.path.join(folder, name)
        if name.startswith("step_") and os.path.isdir(path):
            shutil.rmtree(path, ignore_errors=True)
        elif name in (LATEST, LATEST + ".tmp"):
            os.remove(path)
    if not os.listdir(folder):
        os.rmdir(folder)


class CompactReplayBuffer:
    """
    Pickles a replay buffer without its unfilled rows; unpickling gives back the buffer itself, every array at its
    full size, so that SB3's ``load_replay_buffer`` (or ``pickle.load``) reads the file as one of SB3's own, wherever
    sb3_moorl can be imported (unpickling calls ``restore_replay_buffer``).

    The rows cut are those from ``pos + 1`` on (``optimize_memory_usage`` writes row ``pos``, the last next
    observation) of every numeric array whose first axis is the buffer's (``observations``, ``actions``, ...,
    ``HerReplayBuffer``'s ``ep_start``...), and only where they are all zeros: unwritten, as SB3 allocates them.
    Any other array (``HerReplayBuffer``'s ``infos``, of empty dicts) is pickled whole.

    A next observation that is, bit for bit, the observation of the row after it (every step of an episode but its
    last, for one environment's column) is not pickled twice: the file keeps a mask of those rows and the next
    observations of the others: 44 % less for a Box buffer (issue #35: the learning cells' checkpoints are committed;
    a 10K-step HalfCheetah buffer, float64 observations, is 1.73 MB instead of 3.08 MB).

    :param buffer: The replay buffer to pickle
    """

    def __init__(self, buffer: ReplayBuffer) -> None:
        self.buffer = buffer

    def __reduce__(self) -> tuple[Any, ...]:
        buffer = self.buffer
        size = buffer.buffer_size
        n_rows = size if buffer.full else buffer.pos + 1  # a full buffer keeps all its rows (next observations shared)
        getstate = getattr(buffer, "__getstate__", None)  # HerReplayBuffer's leaves out its env; object's is 3.11+
        state: dict[str, Any] = dict(getstate() if getstate is not None else vars(buffer))

        def can_cut(value: Any) -> bool:
            is_rows = isinstance(value, np.ndarray) and value.ndim > 0 and value.shape[0] == size
            return is_rows and n_rows < size and not value.dtype.hasobject and not value[n_rows:].any()

        cut: list[tuple[str, str | None]] = []
        for name, value in list(state.items()):
            if can_cut(value):
                state[name] = value[:n_rows]
                cut.append((name, None))
            elif isinstance(value, dict) and (keys := [key for key, item in value.items() if can_cut(item)]):
                state[name] = {key: item[:n_rows] if key in keys else item for key, item in value.items()}
                cut.extend((name, key) for key in keys)  # DictReplayBuffer's observations
        shared = _share_next_observations(state)
        return restore_replay_buffer, (type(buffer), state, size, cut, shared)


def _successor_mask(observations: np.ndarray, next_observations: np.ndarray) -> np.ndarray:
    """Rows x environments where the next observation is, bit for bit, the observation of the next row."""
    n_rows, n_envs = observations.shape[:2]
    mask = np.zeros((n_rows, n_envs), dtype=bool)
    if n_rows > 1:
        # Bits, not values: 0.0 == -0.0 and NaN != NaN, and the restored row must be the same bytes
        now = np.ascontiguousarray(next_observations[:-1]).view(np.uint8).reshape(n_rows - 1, n_envs, -1)
        later = np.ascontiguousarray(observations[1:]).view(np.uint8).reshape(n_rows - 1, n_envs, -1)
        mask[:-1] = (now == later).all(axis=-1)
    return mask


def _share_next_observations(state: dict[str, Any]) -> list[tuple[str | None, np.ndarray]]:
    """Keep only the next observations that are not the next row's observation (``state`` changed in place)."""
    observations, next_observations = state.get("observations"), state.get("next_observations")
    if isinstance(observations, np.ndarray) and isinstance(next_observations, np.ndarray):
        pairs: list[tuple[str | None, np.ndarray, np.ndarray]] = [(None, observations, next_observations)]
    elif (
        isinstance(observations, dict)
        and isinstance(next_observations, dict)
        and observations.keys() == next_observations.keys()
    ):
        pairs = [(key, observations[key], next_observations[key]) for key in observations]
    else:
        return []  # optimize_memory_usage: no next observations are stored
    shared: list[tuple[str | None, np.ndarray]] = []
    for key, now, following in pairs:
        if not (isinstance(now, np.ndarray) and isinstance(following, np.ndarray)):
            continue
        if now.ndim < 2 or now.shape != following.shape or now.dtype != following.dtype or now.dtype.hasobject:
            continue
        mask = _successor_mask(now, following)
        if not mask.any():
            continue
        if key is None:
            state["next_observations"] = following[~mask]
        else:
            state["next_observations"] = {**state["next_observations"], key: following[~mask]}
        shared.append((key, mask))
    return shared


def restore_replay_buffer(
    buffer_class: type[ReplayBuffer],
    state: dict[str, Any],
    buffer_size: int,
    cut: list[tuple[str, str | None]],
    shared: Sequence[tuple[str | None, np.ndarray]] = (),
) -> ReplayBuffer:
    """
    Rebuild a replay buffer pickled by ``CompactReplayBuffer``: the cut arrays get their unfilled rows back, as zeros,
    and the next observations the file shares with the next row's observation are copied back from it. Saved files
    name this function: it must stay importable as ``sb3_moorl.checkpoints.restore_replay_buffer`` (files written
    before issue #35 call it without ``shared``).

    :param buffer_class: The buffer's class
    :param state: Its pickled state, with the cut arrays holding their filled rows only
    :param buffer_size: The buffer's capacity
    :param cut: The cut arrays, as ``(attribute, key)``; ``key`` is None for an array, a key for a dict of arrays
    :param shared: The next observations left out, as ``(key, mask)``: ``key`` as in ``cut`` (of
        ``next_observations``), ``mask`` the rows x environments whose next observation is the next row's observation
    :return: The replay buffer
    """
    for key, mask in shared:
        observations = state["observations"] if key is None else state["observations"][key]
        stored = state["next_observations"] if key is None else state["next_observations"][key]
        next_observations = np.empty_like(observations)
        next_observations[:-1][mask[:-1]] = observations[1:][mask[:-1]]
        next_observations[~mask] = stored
        if key is None:
            state["next_observations"] = next_observations
        else:
            state["next_observations"][key] = next_observations
    for name, key in cut:  # the state is the unpickled copy: filled in place
        rows = state[name] if key is None else state[name][key]
        full = np.zeros((buffer_size, *rows.shape[1:]), dtype=rows.dtype)
        full[: len(rows)] = rows
        if key is None:
            state[name] = full
        else:
            state[name][key] = full
    buffer = buffer_class.__new__(buffer_class)
    if hasattr(buffer, "__setstate__"):
        buffer.__setstate__(state)
    else:
        buffer.__dict__.update(state)
    return buffer


class CompactReplayBufferMixin(_Algorithm):
    """
    An off-policy algorithm's replay buffer files: saved with their filled rows only (``CompactReplayBuffer``), and
    loaded only where they fit the model. It goes before ``OffPolicyAlgorithm`` in the algorithm's bases.
    """

    def save_replay_buffer(self, path: str | pathlib.Path | io.BufferedIOBase) -> None:
        """
        Save the online replay buffer as a pickle file, its filled rows only: SB3 pickles the whole preallocated
        buffer (294 MiB for a 1M-transition Walker2d buffer, whatever it holds). ``load_replay_buffer`` (SB3's, in MOORL
        or any other algorithm) reads it back at full size.

        :param path: Path to the file where the replay buffer should be saved (created if necessary)
        """
        assert self.replay_buffer is not None, "The replay buffer is not defined"
        save_to_pkl(path, CompactReplayBuffer(self.replay_buffer), self.verbose)

    def _replay_buffer_replaced(self) -> None:
        """Called after a buffer is loaded into a model that had none to compare its n-step returns with."""

    def load_replay_buffer(self, path: str | pathlib.Path | io.BufferedIOBase, truncate_last_traj: bool = True) -> None:
        """
        Load a replay buffer from a pickle file (see ``OffPolicyAlgorithm.load_replay_buffer``), refusing one that
        cannot be read or was filled by another environment or model (observation or action space, number of
        environments, n-step returns): SB3 would store the next transitions in it, broadcast to its shapes, fail at
        the first batch, or change the returns. On any error the model keeps its own buffer.

        :param path: Path to the pickled replay buffer
        :param truncate_last_traj: With ``HerReplayBuffer``, whether the last episode in the buffer is taken as
            finished (it is then truncated), rather than continued by the next steps
        """
        # SB3 loads a buffer into a model that has none (`del model.replay_buffer`, as its HER tests do): the n-step
        # returns are then compared with none (issue #36), the spaces and the number of environments still are
        had_buffer = "replay_buffer" in self.__dict__
        own_buffer: ReplayBuffer | None = self.__dict__.get("replay_buffer")
        own_n_step = None if own_buffer is None else n_step_settings(own_buffer, self.gamma)
        try:
            super().load_replay_buffer(path, truncate_last_traj)
            assert self.replay_buffer is not None
            checks: list[tuple[str, Any, Any]] = [
                ("observation space", self.replay_buffer.observation_space, self.observation_space),
                ("action space", self.replay_buffer.action_space, self.action_space),
                ("number of environments", self.replay_buffer.n_envs, self.n_envs),
            ]
            if own_n_step is not None:
                # the offline returns follow the online buffer's (issue #15)
                checks.append(("n-step returns (n_steps, gamma)", n_step_settings(self.replay_buffer, self.gamma), own_n_step))
            mismatches = [
                f"{what} {found} where the model has {expected}" for what, found, expected in checks if found != expected
            ]
            if mismatches:
                raise ValueError(
                    f"The replay buffer in {path} was filled by another environment or model: its "
                    f"{'; its '.join(mismatches)}. Load it into a model of the environment (number of environments, "
                    "n_steps) that filled it."
                )
            if own_n_step is None:
                self._replay_buffer_replaced()
        except BaseException as error:
            # SB3 sets the buffer before its own checks: the model keeps its own, or stays without one
            if had_buffer:
                self.replay_buffer = own_buffer
            else:
                self.__dict__.pop("replay_buffer", None)
            if isinstance(error, (pickle.UnpicklingError, EOFError)):
                raise ValueError(
                    f"The replay buffer file {path} cannot be read ({type(error).__name__}: {error}): it is truncated "
                    "or not a pickle. Load a complete file written by save_replay_buffer()."
                ) from error
            raise

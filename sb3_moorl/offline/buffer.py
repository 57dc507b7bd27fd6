"""The offline buffer: a Minari dataset held as tensors on the training device."""

import warnings
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from minari import MinariDataset
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.preprocessing import get_action_dim, get_obs_shape
from stable_baselines3.common.type_aliases import DictReplayBufferSamples, ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from sb3_moorl.offline.batches import Samples, TensorOrDict
from sb3_moorl.offline.loading import check_action_space, check_observation_space, damaged_copy_fix, dataset_id_of
from sb3_moorl.offline.loading import iterate_episodes

# Tolerance on action bounds: float32 round-off of actions stored at the bounds
ACTION_BOUND_TOLERANCE = 1e-5


def actions_outside_bounds(values: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """
    :return: Where ``values`` lie outside ``[low, high]`` beyond float32 round-off: the actions the offline buffer
        refuses, and the dataset writer and collection with it (NaN is not caught here: check finiteness first)
    """
    return (values < low - ACTION_BOUND_TOLERANCE) | (values > high + ACTION_BOUND_TOLERANCE)


def n_step_settings(replay_buffer: ReplayBuffer | None, gamma: float) -> tuple[int, float]:
    """
    :return: ``n_steps`` and gamma of the returns an online replay buffer computes (SB3 ignores a model's ``n_steps``
        beside a custom ``replay_buffer_class``), which the offline buffer's follow (issue #15)
    """
    if isinstance(replay_buffer, NStepReplayBuffer):
        return replay_buffer.n_steps, replay_buffer.gamma
    return 1, gamma


def _inconsistent_files(dataset_id: str) -> str:
    """The fix for a dataset whose episodes and metadata disagree on its step count."""
    return "Its files disagree. " + damaged_copy_fix(dataset_id)


def _storage_dtype(space: spaces.Space) -> np.dtype:
    # Float observations are held as float32 (issue #2); integer ones (uint8 images, Discrete, MultiDiscrete,
    # MultiBinary) keep their dtype, as SB3's replay buffers store them (its policies one-hot / cast them)
    assert space.dtype is not None
    return np.dtype(np.float32) if np.issubdtype(space.dtype, np.floating) else np.dtype(space.dtype)


def _outside_space(space: spaces.Space, values: np.ndarray) -> int:
    """Number of values of a Discrete, MultiDiscrete or MultiBinary observation outside ``space`` (0 for Box)."""
    if isinstance(space, spaces.Discrete):
        start, end = int(space.start), int(space.start) + int(space.n)
        return int(np.count_nonzero((values < start) | (values >= end)))
    if isinstance(space, spaces.MultiDiscrete):
        return int(np.count_nonzero((values < space.start) | (values >= space.start + space.nvec)))
    if isinstance(space, spaces.MultiBinary):
        return int(np.count_nonzero((values != 0) & (values != 1)))
    return 0


class _DatasetChecker:
    """Collects the problems found while reading a dataset, to report them all in one error."""

    def __init__(self, dataset_id: str, max_reported: int = 5) -> None:
        self.dataset_id = dataset_id
        self.max_reported = max_reported
        self.problems: list[str] = []
        self.early_ends: list[tuple[int, int, int]] = []  # (episode, first step flagged, length)

    def float_values(self, name: str, values: np.ndarray, episode_id: int) -> None:
        """Flag NaN / inf, and finite values that would become inf when stored as float32 (float64 beyond 3.4e38)."""
        if np.issubdtype(values.dtype, np.floating):
            finite = np.isfinite(values)
            n_bad = int(np.size(values) - np.count_nonzero(finite))
            if n_bad:
                self.problems.append(f"episode {episode_id}: {n_bad} non-finite (NaN/inf) values in {name}")
            float32_max = float(np.finfo(np.float32).max)
            if np.finfo(values.dtype).max > float32_max:
                n_over = int(np.count_nonzero(np.abs(values[finite]) > float32_max))
                if n_over:
                    self.problems.append(
                        f"episode {episode_id}: {n_over} values in {name} beyond float32's range "
                        f"(|x| > {float32_max:.2e}), which would become inf when stored as float32"
                    )

    def integer_values(self, name: str, values: np.ndarray, storage: np.dtype, episode_id: int) -> None:
        """Flag integers that the storage dtype cannot hold (uint16 data in a uint8 space): numpy would wrap them."""
        if not (np.issubdtype(values.dtype, np.integer) and np.issubdtype(storage, np.integer)):
            return
        if np.can_cast(values.dtype, storage):
            return
        info = np.iinfo(storage)
        n_outside = int(np.count_nonzero((values < info.min) | (values > info.max)))
        if n_outside:
            self.problems.append(
                f"episode {episode_id}: {n_outside} values in {name} outside {storage}'s range [{info.min}, {info.max}] "
                f"(the environment's dtype), which would wrap around when stored as {storage}"
            )

    def step_arrays(self, episode: Any, length: int, action_dim: int) -> np.ndarray | None:
        """
        The episode's actions as ``(length, action_dim)`` float64, or None (and a problem) when a per-step array
        has another length or shape (a hand-made dataset): named here, not a numpy broadcast error later. Flags
        that are not 0 or 1 are problems too.
        """
        flags = {"terminations": episode.terminations, "truncations": episode.truncations}
        not_flat = {
            name: np.shape(values) for name, values in {"rewards": episode.rewards, **flags}.items() if np.ndim(values) != 1
        }
        if not_flat:
            found = ", ".join(f"{name} of shape {shape}" for name, shape in not_flat.items())
            self.add(f"episode {episode.id}: {found}; Minari stores one value a step, of shape ({length},)")
            return None
        wrong = {name: len(values) for name, values in {"actions": episode.actions, **flags}.items() if len(values) != length}
        actions = np.asarray(episode.actions, dtype=np.float64)
        if not wrong and actions.size != length * action_dim:
            wrong["action values"] = actions.size
        if wrong:
            found = ", ".join(f"{count} {name}" for name, count in wrong.items())
            self.add(f"episode {episode.id}: {found} for {length} rewards (actions of size {action_dim} each)")
            return None
        self._flag_values(episode.id, flags)
        return actions.reshape(length, action_dim)

    def actions_in_bounds(self, actions: np.ndarray, low: np.ndarray, high: np.ndarray, episode_id: int) -> None:
        out_of_bounds = actions_outside_bounds(actions, low, high)
        if out_of_bounds.any():
            self.add(
                f"episode {episode_id}: {int(out_of_bounds.sum())} action values outside the action space bounds "
                f"[{low.min()}, {high.max()}]"
            )

    def _flag_values(self, episode_id: int, flags: dict[str, Any]) -> None:
        """Flag terminations and truncations other than 0 and 1 (NaN, 0.5): a done must be a boolean."""
        for name, values in flags.items():
            values = np.asarray(values)
            if values.dtype == np.bool_:
                continue
            not_binary = values[(values != 0) & (values != 1)]  # NaN included
            if not_binary.size:
                self.add(
                    f"episode {episode_id}: {not_binary.size} {name} other than 0 and 1 (first: {not_binary[0]}); "
                    "they are booleans, one a step"
                )

    def early_end(self, episode: Any, length: int) -> None:
        """Note a termination or truncation before the episode's last step (a hand-made dataset)."""
        early = np.flatnonzero(np.logical_or(episode.terminations[:-1], episode.truncations[:-1]))
        if early.size:
            self.early_ends.append((episode.id, int(early[0]), length))

    def warn_early_ends(self) -> None:
        # Valid transitions, so a warning, not an error: the flags are used as written (see OfflineBuffer)
        if not self.early_ends:
            return
        episode_id, step, length = self.early_ends[0]
        count = "1 episode is" if len(self.early_ends) == 1 else f"{len(self.early_ends)} episodes are"
        warnings.warn(
            f"Offline dataset '{self.dataset_id}': {count} terminated or truncated before the last step (first: "
            f"episode {episode_id}, step {step} of {length}). Those flags are used as "
            "written: a termination stops bootstrapping there, a truncation stops n-step returns, and the episode's "
            "later steps are kept. If the flags are wrong, write a corrected dataset.",
            UserWarning,
            stacklevel=3,
        )

    def add(self, problem: str) -> None:
        self.problems.append(problem)

    def raise_if_any(self) -> None:
        if not self.problems:
            return
        shown = "\n  ".join(self.problems[: self.max_reported])
        more = len(self.problems) - self.max_reported
        raise ValueError(
            f"Offline dataset '{self.dataset_id}' cannot be used as it is:\n  {shown}"
            + (f"\n  ... and {more} more problems" if more > 0 else "")
            + "\nsb3_moorl never changes a dataset: clean it into a new dataset "
            "(e.g. with `minari.create_dataset_from_buffers`) and train from that one."
        )


class OfflineBuffer:
    """
    Transitions of an offline dataset, held as tensors on the training device and sampled there.

    Observations are stored once per episode (``T + 1`` of them for ``T`` steps) and indexed twice, so the
    buffer holds about one copy of the data: transition ``i`` is
    ``(obs[obs_index[i]], actions[i], rewards[i], obs[obs_index[i] + 1], dones[i])``.
    Terminations are the dones; truncations are not terminal (bootstrapping continues through them),
    as in SB3's replay buffer with ``handle_timeout_termination``.
    Actions are rescaled to [-1, 1] as SB3 stores them for squashed policies (``policy.scale_action``) and
    flattened to ``(n, action_dim)`` as SB3's replay buffer stores them. Discrete, MultiDiscrete and MultiBinary
    observations keep their integer values, shaped as SB3's buffers shape them (``get_obs_shape``: Discrete is
    ``(n, 1)``); the policy one-hot encodes or casts them, as for online samples.

    With ``n_steps > 1`` samples are n-step transitions with the semantics of SB3's ``NStepReplayBuffer``: the
    discounted sum of up to ``n_steps`` rewards, stopped at the first termination, truncation or episode end
    (never across episodes), the observation and termination at that step, and ``discounts = gamma ** m`` for
    the ``m`` rewards summed (issue #15).

    :param observations: all observations of all episodes, episode after episode (a dict for Dict spaces)
    :param obs_index: index in ``observations`` of each transition's observation
    :param actions: actions, rescaled to [-1, 1]
    :param rewards: rewards, shape (n, 1)
    :param dones: terminations as 0/1 floats, shape (n, 1)
    :param dataset_id: id of the dataset it was read from
    :param ends: for each transition, whether an n-step return stops there (termination, truncation or the last
        step of its episode), shape (n,); needed when ``n_steps > 1``
    :param n_steps: number of steps of the returns (1: one-step transitions, no ``discounts`` in the samples)
    :param gamma: discount factor of the n-step returns
    """

    def __init__(
        self,
        observations: TensorOrDict,
        obs_index: th.Tensor,
        actions: th.Tensor,
        rewards: th.Tensor,
        dones: th.Tensor,
        dataset_id: str = "",
        ends: th.Tensor | None = None,
        n_steps: int = 1,
        gamma: float = 0.99,
    ) -> None:
        if n_steps < 1:
            raise ValueError(f"n_steps must be at least 1, got {n_steps}.")
        if n_steps > 1 and ends is None:
            raise ValueError("n-step returns (n_steps > 1) need the episode ends of the transitions (`ends`).")
        self.observations = observations
        self.obs_index = obs_index
        self.actions = actions
        self.rewards = rewards
        self.dones = dones
        self.dataset_id = dataset_id
        self.ends = ends
        self.n_steps = n_steps
        self.gamma = gamma
        self.device = actions.device

    @property
    def size(self) -> int:
        """Number of transitions."""
        return int(self.actions.shape[0])

    def __len__(self) -> int:
        return self.size

    @classmethod
    def from_minari(
        cls,
        dataset: MinariDataset,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        device: th.device | str = "cpu",
        n_steps: int = 1,
        gamma: float = 0.99,
    ) -> "OfflineBuffer":
        """
        Read a Minari dataset into an offline buffer, after checking it against the model's spaces.

        :param dataset: the Minari dataset (only read, never modified)
        :param observation_space: the model's observation space (channel-first for images, as SB3 transposes them)
        :param action_space: the model's action space
        :param device: where the tensors live
        :param n_steps: number of steps of the returns in the samples (SB3's ``NStepReplayBuffer`` when > 1)
        :param gamma: discount factor of the n-step returns
        :return: the offline buffer
        """
        dataset_id = dataset_id_of(dataset)
        transpose = check_observation_space(dataset.observation_space, observation_space, dataset_id)
        check_action_space(dataset.action_space, action_space, dataset_id)
        checker = _DatasetChecker(dataset_id)

        n_transitions, n_episodes = int(dataset.total_steps), int(dataset.total_episodes)
        if n_transitions == 0:
            raise ValueError(
                f"Offline dataset '{dataset_id}' has no transitions ({n_episodes} episodes). Pass a dataset with at "
                "least one step; for a subset (`dataset.filter_episodes`, `minari.split_dataset`), check that it "
                "keeps some episodes."
            )
        n_obs = n_transitions + n_episodes
        is_dict = isinstance(observation_space, spaces.Dict)
        # Box observations are handled as a Dict with one key, ""
        obs_spaces: dict[str, Any] = dict(observation_space.spaces) if is_dict else {"": observation_space}  # type: ignore[attr-defined]
        transposes = transpose if isinstance(transpose, dict) else {"": transpose}
        # Shapes as SB3's replay buffers store them: Discrete (1,), MultiDiscrete (len(nvec),)
        obs_shapes: dict[str, tuple[int, ...]] = {key: get_obs_shape(space) for key, space in obs_spaces.items()}  # type: ignore[misc]
        observations = {
            key: np.empty((n_obs, *obs_shapes[key]), dtype=_storage_dtype(space)) for key, space in obs_spaces.items()
        }
        obs_index = np.empty(n_transitions, dtype=np.int64)
        # Actions flattened to (n, action_dim), as SB3's ReplayBuffer stores them (issue #15: Box of shape (2, 2))
        action_dim = get_action_dim(action_space)
        actions = np.empty((n_transitions, action_dim), dtype=np.float32)
        rewards = np.empty((n_transitions, 1), dtype=np.float32)
        dones = np.empty((n_transitions, 1), dtype=np.float32)
        ends = np.empty(n_transitions, dtype=bool)
        low = action_space.low.astype(np.float64).reshape(-1)
        high = action_space.high.astype(np.float64).reshape(-1)

        obs_pos, step_pos = 0, 0
        for episode in iterate_episodes(dataset):
            length = len(episode.rewards)
            episode_obs: dict[str, Any] = episode.observations if is_dict else {"": episode.observations}
            if step_pos + length > n_transitions or obs_pos + length + 1 > n_obs:
                raise ValueError(
                    f"Offline dataset '{dataset_id}' holds more steps than its metadata says ({n_transitions}). "
                    + _inconsistent_files(dataset_id)
                )
            for key, values in episode_obs.items():
                if len(values) != length + 1:
                    checker.add(f"episode {episode.id}: {len(values)} observations for {length} steps (Minari stores T + 1)")
                    continue
                name = f"observations{'[' + key + ']' if key else ''}"
                checker.float_values(name, values, episode.id)
                checker.integer_values(name, values, observations[key].dtype, episode.id)
                if transposes[key]:
                    values = np.moveaxis(values, -1, 1)  # (T+1, H, W, C) -> (T+1, C, H, W), as VecTransposeImage
                elif not isinstance(obs_spaces[key], spaces.Box):
                    n_outside = _outside_space(obs_spaces[key], values)
                    if n_outside:
                        checker.add(f"episode {episode.id}: {n_outside} values of {name} outside {obs_spaces[key]}")
                    values = np.asarray(values).reshape(length + 1, *obs_shapes[key])
                with np.errstate(over="ignore"):  # values beyond float32's range are reported by the checker
                    observations[key][obs_pos : obs_pos + length + 1] = values
            episode_actions = checker.step_arrays(episode, length, action_dim)
            if episode_actions is None:
                obs_pos += length + 1
                step_pos += length
                continue
            checker.early_end(episode, length)
            checker.float_values("actions", episode_actions, episode.id)
            checker.float_values("rewards", np.asarray(episode.rewards), episode.id)
            checker.actions_in_bounds(episode_actions, low, high, episode.id)
            # Same rescaling as `policy.scale_action` in SB3's off-policy rollout collection
            with np.errstate(over="ignore"):  # as for observations
                actions[step_pos : step_pos + length] = 2.0 * (episode_actions - low) / (high - low) - 1.0
            with np.errstate(over="ignore"):  # as for observations
                rewards[step_pos : step_pos + length, 0] = episode.rewards
            dones[step_pos : step_pos + length, 0] = episode.terminations
            # n-step returns stop at terminations, truncations and the episode's end (SB3's NStepReplayBuffer)
            ends[step_pos : step_pos + length] = np.logical_or(episode.terminations, episode.truncations)
            if length:
                ends[step_pos + length - 1] = True
            obs_index[step_pos : step_pos + length] = np.arange(obs_pos, obs_pos + length)
            obs_pos += length + 1
            step_pos += length
        checker.raise_if_any()
        checker.warn_early_ends()
        if step_pos != n_transitions:
            raise ValueError(
                f"Offline dataset '{dataset_id}' holds {step_pos} steps, its metadata says {n_transitions}. "
                + _inconsistent_files(dataset_id)
            )

        def to_tensor(array: np.ndarray) -> th.Tensor:
            # as_tensor shares memory with numpy on the CPU: no second copy
            return th.as_tensor(array, device=device)

        obs_tensors = {key: to_tensor(values[:obs_pos]) for key, values in observations.items()}
        return cls(
            observations=obs_tensors if is_dict else obs_tensors[""],
            obs_index=to_tensor(obs_index),
            actions=to_tensor(actions),
            rewards=to_tensor(rewards),
            dones=to_tensor(dones),
            dataset_id=dataset_id,
            ends=to_tensor(ends),
            n_steps=n_steps,
            gamma=gamma,
        )

    def _gather_observations(self, index: th.Tensor) -> TensorOrDict:
        if isinstance(self.observations, dict):
            return {key: values[index] for key, values in self.observations.items()}
        return self.observations[index]

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> Samples:
        """
        Sample transitions uniformly, with replacement, on the buffer's device.

        :param batch_size: number of transitions
        :param env: the VecNormalize wrapper of the online environment, if any: its statistics
            normalize offline samples as they normalize online ones
        :return: replay samples, as SB3's replay buffers return them (with ``discounts`` when ``n_steps > 1``)
        """
        index = th.randint(self.size, (batch_size,), device=self.device)
        return self._get_samples(index, env)

    def _get_samples(self, index: th.Tensor, env: VecNormalize | None = None) -> Samples:
        """
        The samples of the transitions ``index`` (one-step, or n-step when ``n_steps > 1``).

        :param index: indices of the transitions, shape (batch,)
        :param env: the VecNormalize wrapper of the online environment, if any
        :return: replay samples
        """
        if self.n_steps > 1:
            return self._get_n_step_samples(index, env)
        rewards = self.rewards[index]
        if env is not None:
            rewards = self._normalize_reward(rewards, env)
        return self._make_samples(index, index, rewards, env)

    def _make_samples(
        self, index: th.Tensor, last: th.Tensor, rewards: th.Tensor, env: VecNormalize | None, **discounts: th.Tensor
    ) -> Samples:
        """Samples of the transitions ``index`` whose next observation is that of transition ``last`` (n-step)."""
        observations = self._gather_observations(self.obs_index[index])
        next_observations = self._gather_observations(self.obs_index[last] + 1)
        if env is not None:
            observations = self._normalize_obs(observations, env)
            next_observations = self._normalize_obs(next_observations, env)
        samples_class = DictReplayBufferSamples if isinstance(observations, dict) else ReplayBufferSamples
        return samples_class(
            observations=observations,  # type: ignore[arg-type]
            actions=self.actions[index],
            next_observations=next_observations,  # type: ignore[arg-type]
            dones=self.dones[last],  # terminations only: a truncation is bootstrapped
            rewards=rewards,
            **discounts,
        )

    def _get_n_step_samples(self, index: th.Tensor, env: VecNormalize | None = None) -> Samples:
        """N-step samples, as SB3's ``NStepReplayBuffer._get_samples`` computes them."""
        assert self.ends is not None
        steps = th.arange(self.n_steps, device=self.device)
        # Every episode's last transition is an end, so clamping at the buffer's end never crosses an episode
        sequence = (index[:, None] + steps).clamp_(max=self.size - 1)  # (batch, n_steps)
        ends = self.ends[sequence]
        ends[:, -1] = True  # no end within n steps: the full sequence
        end_step = ends.to(th.uint8).argmax(dim=1)  # the first end (inclusive)
        mask = steps[None, :] <= end_step[:, None]
        rewards = self.rewards[sequence, 0]
        if env is not None:
            rewards = self._normalize_reward(rewards, env)
        step_discounts = self.gamma ** steps.to(th.float32)
        n_step_returns = (rewards * step_discounts * mask).sum(dim=1, keepdim=True)
        # gamma ** m for the m rewards summed: the discount of the bootstrapped value
        discounts = self.gamma ** mask.sum(dim=1, keepdim=True).to(th.float32)
        return self._make_samples(index, index + end_step, n_step_returns, env, discounts=discounts)

    def _normalize_obs(self, obs: TensorOrDict, env: VecNormalize) -> TensorOrDict:
        """Torch version of ``VecNormalize.normalize_obs`` (statistics are not updated)."""
        if not env.norm_obs:
            return obs

        def normalize(values: th.Tensor, rms: Any) -> th.Tensor:
            mean = th.as_tensor(rms.mean, dtype=th.float32, device=self.device)
            std = th.sqrt(th.as_tensor(rms.var, dtype=th.float32, device=self.device) + env.epsilon)
            return th.clamp((values.float() - mean) / std, -env.clip_obs, env.clip_obs)

        if isinstance(obs, dict):
            assert isinstance(env.obs_rms, dict) and env.norm_obs_keys is not None
            return {
                key: normalize(value, env.obs_rms[key]) if key in env.norm_obs_keys else value for key, value in obs.items()
            }
        return normalize(obs, env.obs_rms)

    def _normalize_reward(self, rewards: th.Tensor, env: VecNormalize) -> th.Tensor:
        """Torch version of ``VecNormalize.normalize_reward``."""
        if not env.norm_reward:
            return rewards
        scale = float(np.sqrt(env.ret_rms.var + env.epsilon))
        return th.clamp(rewards / scale, -env.clip_reward, env.clip_reward)

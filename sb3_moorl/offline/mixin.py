"""
The offline side of MOORL: the dataset it is given (resolved, attached, checked, read into the offline buffer) and
the batches it draws from the offline and the online buffers.

``OfflineDatasetMixin`` goes before ``OffPolicyAlgorithm`` in the algorithm's bases; it sets and reads attributes of
the model itself (``offline_dataset_id`` and ``offline_dataset_episodes`` are saved with it; the dataset handle and
``offline_buffer`` never are, they are read again at the next ``learn()``), so that models saved before the mixin
existed load unchanged.
"""

import warnings
from typing import TYPE_CHECKING

from minari import MinariDataset
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback

from sb3_moorl.offline.batches import Samples, interleave_samples, split_samples
from sb3_moorl.offline.buffer import OfflineBuffer, n_step_settings
from sb3_moorl.offline.loading import (
    check_action_space,
    check_dataset_id_form,
    check_observation_space,
    dataset_episodes_of,
    dataset_id_of,
    is_in_store,
    load_minari_dataset,
)

if TYPE_CHECKING:
    _Algorithm = OffPolicyAlgorithm  # what the mixin is mixed into, for mypy
else:
    _Algorithm = object

N_STEP_SHIFT_ERROR = (
    "reward_shift with n-step returns (n_steps > 1) needs gamma < 1: the shift of each reward summed in a return is "
    "recovered from the return's discount gamma^m. Use gamma < 1 or n_steps=1."
)


class OfflineDatasetMixin(_Algorithm):
    """
    Dataset handling and sampling for an off-policy algorithm that also learns from a Minari dataset.

    The dataset is read lazily (issue #2): ``_setup_offline_buffer`` reads it when a ``learn()`` call sets up (or at
    the algorithm's ``train()``), never at ``load()``. ``_sample_batches`` draws batches in the ``sampling_mode``.
    """

    # Set by the algorithm
    sampling_mode: str
    offline_ratio: float
    inner_steps: int
    reward_scale: float
    reward_shift: float

    def _check_arguments(self) -> None:
        """Check the algorithm's arguments (the algorithm defines the checks)."""

    # --------------------------------------------------------- offline dataset

    def _init_offline_dataset(
        self, offline_dataset: str | MinariDataset | None, download_dataset: bool, env: GymEnv | str | None, recover_env: bool
    ) -> GymEnv | str | None:
        """
        Set the dataset's attributes, before SB3's constructor runs.

        :return: ``env``; where it is None and ``recover_env``, the dataset's evaluation environment
        """
        self._offline_dataset: MinariDataset | None = None
        self.offline_buffer: OfflineBuffer | None = None
        # The episodes of `offline_dataset_id` the model trains on, when a subset (issue #15); None: all of them
        self.offline_dataset_episodes: list[int] | None = None
        self.download_dataset = download_dataset
        self.offline_dataset_id: str | None = self._resolve_dataset(offline_dataset, stacklevel=4)
        if env is None and recover_env:
            if self.offline_dataset_id is None:
                raise ValueError("MOORL needs an environment: pass `env`, or an `offline_dataset` that can recover it.")
            # The dataset's evaluation environment (metadata only, no transitions read): the task its reference scores
            # are for, the collection one when it has none, as RL Zoo's command line picks it (D4RL AntMaze: the
            # fixed-goal task)
            dataset = self._get_offline_dataset()
            if dataset.env_spec is None and dataset.storage.metadata.get("eval_env_spec") is None:
                raise ValueError(
                    f"Offline dataset '{self.offline_dataset_id}' records no environment to recover (it was written "
                    "without one): pass `env`, the environment its data was collected in."
                )
            env = dataset.recover_environment(eval_env=True)
        return env

    def _resolve_dataset(self, offline_dataset: str | MinariDataset | None, stacklevel: int = 3) -> str | None:
        if offline_dataset is None:
            return None
        if isinstance(offline_dataset, str):
            check_dataset_id_form(offline_dataset)  # a malformed id now, not at the first learn()
            return offline_dataset
        if isinstance(offline_dataset, MinariDataset):
            self._offline_dataset = offline_dataset
            dataset_id = dataset_id_of(offline_dataset)
            # A subset (`minari.split_dataset`, `filter_episodes`) is recorded as its episodes of the stored dataset,
            # so that learning after load() reads the same episodes, not the whole dataset (issue #15)
            self.offline_dataset_episodes = dataset_episodes_of(offline_dataset)
            if not is_in_store(offline_dataset):
                warnings.warn(
                    f"Offline dataset '{dataset_id}' is read from {offline_dataset.spec.data_path}, not from the "
                    "local Minari store (MINARI_DATASETS_PATH): the model records its id, and learning after "
                    f"`MOORL.load()` would read the store's '{dataset_id}'. Re-attach this dataset after loading: "
                    "`MOORL.load(path, offline_dataset=dataset)` or `model.set_offline_dataset(dataset)`.",
                    stacklevel=stacklevel,
                )
            return dataset_id
        raise TypeError(
            "offline_dataset must be a Minari dataset id (str), a MinariDataset or None, "
            f"not {type(offline_dataset).__name__}. It is MOORL's third positional argument, where SAC has "
            "learning_rate: pass SAC's arguments by keyword (learning_rate=...)."
        )

    def _get_offline_dataset(self) -> MinariDataset:
        if self._offline_dataset is None:
            assert self.offline_dataset_id is not None
            self._offline_dataset = load_minari_dataset(
                self.offline_dataset_id, download=self.download_dataset, episode_indices=self.offline_dataset_episodes
            )
        return self._offline_dataset

    def set_offline_dataset(self, offline_dataset: str | MinariDataset | None) -> None:
        """
        Attach (or replace, or with None remove) the offline dataset. It is read at the next ``learn()``.

        :param offline_dataset: a Minari dataset id, a ``MinariDataset``, or None. One refused here (a malformed id,
            a dataset of other spaces) leaves the model with the dataset it had; an id's spaces are checked when it is
            read, at ``learn()``.
        """
        attached = (self._offline_dataset, self.offline_buffer, self.offline_dataset_episodes, self.offline_dataset_id)
        self._offline_dataset = None
        self.offline_buffer = None
        self.offline_dataset_episodes = None
        try:
            self.offline_dataset_id = self._resolve_dataset(offline_dataset)
            self._check_arguments()
            if self._offline_dataset is not None:
                self._check_dataset_spaces(self._offline_dataset)
        except Exception:
            self._offline_dataset, self.offline_buffer, self.offline_dataset_episodes, self.offline_dataset_id = attached
            raise

    def _check_dataset_spaces(self, dataset: MinariDataset) -> None:
        """Check the dataset's spaces (metadata only) against the model's; raise a clear error on a mismatch."""
        check_observation_space(dataset.observation_space, self.observation_space, dataset_id_of(dataset))
        check_action_space(dataset.action_space, self.action_space, dataset_id_of(dataset))

    def _replay_buffer_replaced(self) -> None:
        # A buffer loaded into a model that had none (issue #36): the offline buffer's n-step returns follow the online
        # buffer's (issue #15), so one built for other returns is read again, at the next learn()
        offline = self.offline_buffer
        if offline is not None and (offline.n_steps, offline.gamma) != self._n_step_settings():
            self.offline_buffer = None

    def _setup_offline_buffer(self) -> None:
        """Read the offline dataset into the offline buffer, once (issue #2: lazily, never at ``load()``)."""
        if self.offline_buffer is not None or self.offline_dataset_id is None:
            return
        n_steps, gamma = self._n_step_settings()
        self.offline_buffer = OfflineBuffer.from_minari(
            self._get_offline_dataset(),
            self.observation_space,
            self.action_space,  # type: ignore[arg-type]
            device=self.device,
            n_steps=n_steps,
            gamma=gamma,
        )
        if self.verbose >= 1:
            print(f"Offline buffer: {self.offline_buffer.size} transitions from '{self.offline_dataset_id}'")

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, BaseCallback]:
        if self.env is None:  # SB3 asserts "You must set the environment before calling _setup_learn()"
            recover = (
                f" (the dataset's: minari.load_dataset({self.offline_dataset_id!r}).recover_environment(eval_env=True))"
                if self.offline_dataset_id is not None
                else ""
            )
            raise ValueError(
                f"{type(self).__name__} has no environment to learn in: it was loaded without one. Pass env=... to "
                f"load(), or call set_env(env) before learn(){recover}."
            )
        self._setup_offline_buffer()
        return super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)

    def _n_step_settings(self) -> tuple[int, float]:
        """``n_steps`` and gamma of the online buffer's returns, which the offline buffer's follow (issue #15)."""
        return n_step_settings(self.replay_buffer, self.gamma)

    # ----------------------------------------------------------------- batches

    def _check_online_buffer_filled(self, batch_size: int) -> None:
        """
        Before a ``train()`` takes any step: refuse one that would draw from an empty online buffer (a loaded model
        without its replay buffer), where numpy's "high <= 0" came, on the draws that picked it.
        """
        assert self.replay_buffer is not None
        if self.offline_buffer is None:
            draws_online = True
        elif self.sampling_mode == "pick_buffer":
            draws_online = self.offline_ratio < 1
        else:
            draws_online = self._offline_share(batch_size) < 1
        if draws_online and self.replay_buffer.size() == 0:
            raise ValueError(
                "The online replay buffer is empty, and train() draws from it: on a loaded model, load its replay "
                "buffer first (model.load_replay_buffer(path)), or train with learn()."
            )

    def _sample(self, n_samples: int, offline: bool) -> Samples:
        """``n_samples`` transitions from one buffer (``offline``: the offline one)."""
        assert self.replay_buffer is not None
        if offline and self.offline_buffer is not None:
            return self.offline_buffer.sample(n_samples, env=self._vec_normalize_env)
        return self.replay_buffer.sample(n_samples, env=self._vec_normalize_env)

    def _sample_mixed(self, n_batches: int, n_offline: int, n_online: int) -> Samples:
        """``n_batches`` batches of ``n_offline`` offline then ``n_online`` online samples, in one draw per buffer."""
        if n_offline == 0 or n_online == 0:
            return self._sample(n_batches * (n_offline + n_online), offline=n_offline > 0)
        offline_samples = self._sample(n_batches * n_offline, offline=True)
        online_samples = self._sample(n_batches * n_online, offline=False)
        return interleave_samples(offline_samples, online_samples, n_batches)

    def _offline_share(self, batch_size: int) -> float:
        """The offline share of every batch ("symmetric") or meta-iteration ("offline_then_online"), as rounded."""
        if self.sampling_mode == "symmetric":
            return round(batch_size * self.offline_ratio) / batch_size
        n_samples = self.inner_steps * batch_size
        return round(n_samples * self.offline_ratio) / n_samples

    def _sample_batches(self, n_batches: int, batch_size: int, offline: bool) -> list[Samples]:
        # One draw per buffer for all K inner batches: one host-to-device copy instead of K
        if self.offline_buffer is None or self.sampling_mode == "pick_buffer":
            samples = self._sample(n_batches * batch_size, offline)
        elif self.sampling_mode == "symmetric":
            # Every batch mixes both buffers (issue #14: not K/2 pure batches of each)
            n_offline = round(batch_size * self.offline_ratio)
            samples = self._sample_mixed(n_batches, n_offline, batch_size - n_offline)
        else:  # "offline_then_online": the iteration's offline share first, then its online share
            n_offline = round(n_batches * batch_size * self.offline_ratio)
            samples = self._sample_mixed(1, n_offline, n_batches * batch_size - n_offline)
        if self.reward_scale != 1.0 or self.reward_shift != 0.0:
            samples = self._transform_rewards(samples)
        return split_samples(samples, n_batches)

    def _transform_rewards(self, samples: Samples) -> Samples:
        """``reward_scale * r + reward_shift`` for every reward, also inside n-step returns."""
        if samples.discounts is None:
            return samples._replace(rewards=self.reward_scale * samples.rewards + self.reward_shift)
        # An n-step return sums m rewards, sum_{k<m} gamma^k (s r_k + b) = s R + b (1 - gamma^m) / (1 - gamma),
        # and the samples' discounts are gamma^m (SB3's NStepReplayBuffer)
        _, gamma = self._n_step_settings()
        if self.reward_shift != 0.0 and gamma == 1.0:
            raise ValueError(N_STEP_SHIFT_ERROR)
        shift = 0.0 if self.reward_shift == 0.0 else self.reward_shift * (1.0 - samples.discounts) / (1.0 - gamma)
        return samples._replace(rewards=self.reward_scale * samples.rewards + shift)

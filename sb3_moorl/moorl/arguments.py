"""MOORL's constructor arguments: the values they take, their checks, and the string options turned into numbers."""

import warnings
from typing import Any, Literal, TypeGuard

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer

from sb3_moorl.offline.mixin import N_STEP_SHIFT_ERROR

SamplingMode = Literal["pick_buffer", "symmetric", "offline_then_online"]
SAMPLING_MODES = ("pick_buffer", "symmetric", "offline_then_online")
TargetUpdateSource = Literal["inner", "meta"]
MetaUpdateNetworks = Literal["actor_critic", "critic", "actor"]
# MOORL.__init__'s defaults, which the checks compare with (tests/test_updates.py pins them to the signature)
DEFAULT_SAMPLING_MODE: SamplingMode = "pick_buffer"
DEFAULT_OFFLINE_RATIO = 0.5


class NStepDictObservationError(ValueError, AssertionError):
    """
    n-step returns asked for with Dict observations. A ``ValueError`` that names the fix, and an ``AssertionError``
    too, so that code written against SB3's assertion for the same case still catches it (issue #36).
    """


# The arguments check_arguments reads from a model, besides its online buffer's n-step settings
CHECKED_ARGUMENTS = (
    "inner_steps",
    "sampling_mode",
    "meta_update_networks",
    "meta_horizon",
    "target_update_source",
    "offline_ratio",
    "reward_shift",
    "meta_optimizer_kwargs",
    "meta_optimizer_class",
    "meta_learning_rate",
    "ent_coef",
    "ent_coef_learning_rate",
    "offline_dataset_id",
)


def check_arguments(
    *,
    inner_steps: int,
    sampling_mode: str,
    meta_update_networks: str,
    meta_horizon: int | None,
    target_update_source: str,
    offline_ratio: float,
    n_step_settings: tuple[int, float],
    reward_shift: float,
    meta_optimizer_kwargs: dict[str, Any],
    meta_optimizer_class: Any,
    meta_learning_rate: Any,
    ent_coef: str | float,
    ent_coef_learning_rate: Any,
    offline_dataset_id: str | None,
) -> None:
    """
    Raise a ``ValueError`` (a ``TypeError`` for a wrong type) that names the accepted values for an argument outside
    them, and warn of an argument that the other arguments make ineffective.

    :param n_step_settings: ``n_steps`` and gamma of the returns the online buffer computes (SB3 ignores ``n_steps``
        beside a custom ``replay_buffer_class``)
    """
    if inner_steps < 1:
        raise ValueError(f"inner_steps must be at least 1, got {inner_steps}.")
    if sampling_mode not in SAMPLING_MODES:
        raise ValueError(f"sampling_mode must be one of {SAMPLING_MODES}, got {sampling_mode!r}.")
    if meta_update_networks not in ("actor_critic", "critic", "actor"):
        raise ValueError(f"meta_update_networks must be 'actor_critic', 'critic' or 'actor', got {meta_update_networks!r}.")
    if meta_horizon is not None and not (_is_number(meta_horizon) and meta_horizon >= 1):  # NaN included
        yaml = " (YAML reads 3e5 as a string: write 300000 or !!float 3e5)" if isinstance(meta_horizon, str) else ""
        raise ValueError(f"meta_horizon must be a positive number of environment steps or None, got {meta_horizon!r}{yaml}.")
    if target_update_source not in ("inner", "meta"):
        raise ValueError(f"target_update_source must be 'inner' or 'meta', got {target_update_source!r}.")
    if not 0.0 <= offline_ratio <= 1.0:
        raise ValueError(f"offline_ratio must be in [0, 1], got {offline_ratio}.")
    n_steps, gamma = n_step_settings
    if n_steps > 1 and reward_shift != 0.0 and gamma == 1.0:
        raise ValueError(N_STEP_SHIFT_ERROR)
    if not (isinstance(meta_optimizer_class, type) and issubclass(meta_optimizer_class, th.optim.Optimizer)):
        # The YAML's string form (`meta_optimizer_class: torch.optim.Adam`) is turned into the class by the zoo only
        raise TypeError(
            f"meta_optimizer_class must be a torch optimizer class, e.g. th.optim.Adam, got {meta_optimizer_class!r}. "
            "The string form ('torch.optim.Adam') is for RL Zoo's YAML files."
        )
    if not (_is_number(meta_learning_rate) or callable(meta_learning_rate)):
        # The YAML's `lin_<start>` is turned into LinearSchedule(start, 0, 1) by the zoo only
        raise TypeError(
            f"meta_learning_rate must be a number or a schedule (a function of the progress remaining, e.g. "
            f"LinearSchedule(1.0, 0.0, 1.0) for the default anneal), got {meta_learning_rate!r}. The string form "
            "('lin_1.0') is for RL Zoo's YAML files."
        )
    if _is_number(meta_learning_rate) and not 0 <= meta_learning_rate < float("inf"):  # NaN included
        raise ValueError(f"meta_learning_rate must be a finite number >= 0 (the meta step size), got {meta_learning_rate}.")
    if "lr" in meta_optimizer_kwargs:
        raise ValueError(
            "meta_optimizer_kwargs must not set 'lr': the meta step size is `meta_learning_rate` (a number or a "
            "schedule of the run's progress)."
        )
    if ent_coef_learning_rate is not None and not learns_temperature(ent_coef):
        warnings.warn(
            f"ent_coef_learning_rate={ent_coef_learning_rate!r} has no effect with a fixed ent_coef={ent_coef!r}: "
            "only a learned temperature (ent_coef='auto' or 'auto_<initial value>') has an optimizer.",
            UserWarning,
            stacklevel=5,  # the caller of MOORL(...) or MOORL.load(...)
        )
    if offline_dataset_id is None and (sampling_mode != DEFAULT_SAMPLING_MODE or offline_ratio != DEFAULT_OFFLINE_RATIO):
        # Without a dataset every batch is online (OfflineDatasetMixin._sample_batches): SAC's sampling
        warnings.warn(
            f"sampling_mode={sampling_mode!r} and offline_ratio={offline_ratio} have no effect while the model has "
            "no offline dataset: every batch comes from the online buffer. Pass offline_dataset=... (or attach one "
            "with set_offline_dataset) to mix offline and online data.",
            UserWarning,
            stacklevel=5,  # the caller of MOORL(...) or MOORL.load(...)
        )


def check_n_step_observations(
    n_steps: int, replay_buffer_class: type[ReplayBuffer] | None, observation_space: spaces.Space
) -> None:
    """Raise ``NStepDictObservationError`` for n-step returns on Dict observations (SB3 asserts it, no way out named)."""
    if n_steps > 1 and replay_buffer_class is None and isinstance(observation_space, spaces.Dict):
        raise NStepDictObservationError(
            f"n-step returns (n_steps={n_steps}) need Box observations: SB3's NStepReplayBuffer does not "
            "support Dict observation spaces. Use n_steps=1 with MultiInputPolicy."
        )


def is_configured_n_step_buffer(
    n_steps: int, gamma: float, replay_buffer_class: type[ReplayBuffer] | None, replay_buffer_kwargs: dict[str, Any]
) -> bool:
    """Whether the online buffer is an n-step buffer set up with the model's ``n_steps`` and ``gamma``."""
    return (
        n_steps > 1
        and replay_buffer_class is not None
        and issubclass(replay_buffer_class, NStepReplayBuffer)
        and replay_buffer_kwargs.get("n_steps") == n_steps
        and replay_buffer_kwargs.get("gamma") == gamma
    )


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def learns_temperature(ent_coef: Any) -> TypeGuard[str]:
    """Whether ``ent_coef`` asks for a learned entropy temperature (``'auto'`` or ``'auto_<initial value>'``), as SAC's."""
    return isinstance(ent_coef, str) and ent_coef.startswith("auto")


def initial_temperature(ent_coef: str) -> float:
    """
    :param ent_coef: 'auto' or 'auto_<initial temperature>'
    :return: the initial entropy temperature: the written one, or the paper's 1.0
    """
    init_value = 1.0
    if "_" in ent_coef:
        written = ent_coef.split("_", 1)[1]
        try:
            init_value = float(written)
        except ValueError:
            init_value = float("nan")
        if not (np.isfinite(init_value) and init_value > 0.0):
            raise ValueError(
                f"ent_coef={ent_coef!r}: 'auto_<initial temperature>' needs a finite number above 0 "
                "(e.g. 'auto_0.1'); 'auto' starts at the paper's 1.0."
            )
    return init_value


def target_entropy_of(target_entropy: str | float, action_space: spaces.Space) -> float:
    """:return: ``target_entropy``; for 'auto', the paper's ``-dim(A) / 2`` (SAC uses ``-dim(A)``)"""
    if target_entropy == "auto":
        assert action_space.shape is not None
        return float(-np.prod(action_space.shape) / 2)
    return float(target_entropy)

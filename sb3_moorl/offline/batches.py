"""Small helpers on SB3 replay samples: apply a function to every tensor, split, concatenate, interleave."""

from collections.abc import Callable
from typing import Any

import torch as th
from stable_baselines3.common.type_aliases import DictReplayBufferSamples, ReplayBufferSamples

Samples = ReplayBufferSamples | DictReplayBufferSamples
TensorOrDict = th.Tensor | dict[str, th.Tensor]


def map_observations(fn: Callable[[th.Tensor], th.Tensor], obs: TensorOrDict) -> TensorOrDict:
    """Apply ``fn`` to an observation tensor, or to each tensor of a dict observation."""
    if isinstance(obs, dict):
        return {key: fn(value) for key, value in obs.items()}
    return fn(obs)


def map_samples(fn: Callable[[th.Tensor], th.Tensor], samples: Samples) -> Samples:
    """Apply ``fn`` to every tensor of a batch of replay samples (observations may be dicts)."""
    replace: Any = samples._replace
    return replace(
        observations=map_observations(fn, samples.observations),
        actions=fn(samples.actions),
        next_observations=map_observations(fn, samples.next_observations),
        dones=fn(samples.dones),
        rewards=fn(samples.rewards),
        discounts=None if samples.discounts is None else fn(samples.discounts),
    )


def split_samples(samples: Samples, n_batches: int) -> list[Samples]:
    """Split one batch of ``n_batches * batch_size`` samples into ``n_batches`` views (no copy)."""
    batch_size = samples.actions.shape[0] // n_batches

    def part(index: int) -> Samples:
        start = index * batch_size
        return map_samples(lambda tensor: tensor[start : start + batch_size], samples)

    return [part(index) for index in range(n_batches)]


def concat_samples(first: Samples, second: Samples) -> Samples:
    """
    Concatenate two batches along the batch dimension: ``interleave_samples`` into one batch.

    The second batch is cast to the first one's dtypes: SB3's replay buffer keeps the environment's
    observation dtype (float64 for MuJoCo), the offline buffer holds float32.
    """
    return interleave_samples(first, second, 1)


def _interleave(first: th.Tensor, second: th.Tensor, n_batches: int) -> th.Tensor:
    second = second.to(first.dtype)
    blocks = (first.reshape(n_batches, -1, *first.shape[1:]), second.reshape(n_batches, -1, *second.shape[1:]))
    return th.cat(blocks, dim=1).reshape(-1, *first.shape[1:])


def interleave_samples(first: Samples, second: Samples, n_batches: int) -> Samples:
    """
    Merge two batches into ``n_batches`` consecutive batches that each hold a share of both (issue #14).

    With ``first`` of ``n_batches * a`` samples and ``second`` of ``n_batches * b``, batch ``k`` of the result
    (rows ``k * (a + b)`` to ``(k + 1) * (a + b)``, as ``split_samples`` cuts them) is ``a`` samples of ``first``
    followed by ``b`` of ``second``, in one copy. The second batch is cast to the first's dtypes.
    """
    if (first.discounts is None) != (second.discounts is None):
        raise ValueError("Cannot mix n-step samples (with discounts) and one-step samples in one batch.")
    if first.actions.shape[0] % n_batches or second.actions.shape[0] % n_batches:
        raise ValueError(
            f"Cannot interleave {first.actions.shape[0]} and {second.actions.shape[0]} samples into {n_batches} batches."
        )

    def merge(a: TensorOrDict, b: TensorOrDict) -> TensorOrDict:
        if isinstance(a, dict):
            assert isinstance(b, dict)
            return {key: _interleave(a[key], b[key], n_batches) for key in a}
        assert isinstance(b, th.Tensor)
        return _interleave(a, b, n_batches)

    replace: Any = first._replace
    return replace(
        observations=merge(first.observations, second.observations),
        actions=_interleave(first.actions, second.actions, n_batches),
        next_observations=merge(first.next_observations, second.next_observations),
        dones=_interleave(first.dones, second.dones, n_batches),
        rewards=_interleave(first.rewards, second.rewards, n_batches),
        discounts=None
        if first.discounts is None or second.discounts is None
        else _interleave(first.discounts, second.discounts, n_batches),
    )

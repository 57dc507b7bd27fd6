"""BatchNorm running statistics go wherever the weights go: meta <-> inner, and to the target as in SB3 (issue #15)."""

import gymnasium as gym
import pytest
import torch as th
from stable_baselines3.common.preprocessing import get_flattened_obs_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from sb3_moorl import MOORL


class FlattenBatchNormExtractor(BaseFeaturesExtractor):
    """Flatten and batch-normalise the observations (as SB3's tests/test_train_eval_mode.py)."""

    def __init__(self, observation_space: gym.Space) -> None:
        super().__init__(observation_space, get_flattened_obs_dim(observation_space))
        self.flatten = nn.Flatten()
        self.batch_norm = nn.BatchNorm1d(self._features_dim)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return self.batch_norm(self.flatten(observations))


def _model(dataset, **kwargs) -> MOORL:
    return MOORL(
        "MlpPolicy",
        "Pendulum-v1",
        offline_dataset=dataset,
        batch_size=16,
        learning_starts=20,
        policy_kwargs=dict(net_arch=[16], features_extractor_class=FlattenBatchNormExtractor),
        meta_horizon=1000,
        seed=0,
        **kwargs,
    )


def _stats(module: nn.Module) -> list[th.Tensor]:
    return [buffer.clone() for buffer in module.buffers()]


@pytest.mark.parametrize("options", [{}, {"meta_update": False}, {"sampling_mode": "symmetric"}])
def test_meta_networks_keep_running_statistics(pendulum_dataset, options):
    model = _model(pendulum_dataset, **options)
    initial = _stats(model.actor) + _stats(model.critic)
    model.learn(40)
    # the meta networks (those that act and are saved) carry the statistics of the batches the inner steps saw
    for meta, inner in ((model.actor, model.inner_actor), (model.critic, model.inner_critic)):
        for meta_stat, inner_stat in zip(_stats(meta), _stats(inner), strict=True):
            assert th.equal(meta_stat, inner_stat)
    assert all(
        not th.equal(before, after) for before, after in zip(initial, _stats(model.actor) + _stats(model.critic), strict=True)
    )
    # each meta-iteration starts the inner networks from the meta statistics
    model.actor.features_extractor.batch_norm.running_mean.fill_(3.0)
    model.inner_actor.features_extractor.batch_norm.running_mean.fill_(-100.0)
    model.train(gradient_steps=1, batch_size=16)
    running_mean = model.inner_actor.features_extractor.batch_norm.running_mean
    # K = 4 updates with momentum 0.1 from 3.0, by batch means of Pendulum observations (|obs| <= 8)
    decay = 0.9**model.inner_steps
    assert th.all((running_mean - decay * 3.0).abs() <= (1.0 - decay) * 8.0)
    assert th.equal(model.actor.features_extractor.batch_norm.running_mean, running_mean)


@pytest.mark.parametrize("target_update_source", ["inner", "meta"])
def test_target_copies_running_statistics_with_tau_zero(pendulum_dataset, target_update_source):
    """As SB3's SAC: the target's weights follow with tau, its running statistics are copied (GH issue #996)."""
    model = _model(pendulum_dataset, tau=0.0, target_update_source=target_update_source)
    target_weights = [param.clone() for param in model.critic_target.parameters()]
    model.learn(40)
    source = model.inner_critic if target_update_source == "inner" else model.critic
    target_bn = model.critic_target.features_extractor.batch_norm
    source_bn = source.features_extractor.batch_norm
    assert not th.equal(target_bn.running_mean, th.zeros_like(target_bn.running_mean))
    assert th.equal(target_bn.running_mean, source_bn.running_mean)
    assert th.equal(target_bn.running_var, source_bn.running_var)
    assert all(th.equal(before, after) for before, after in zip(target_weights, model.critic_target.parameters(), strict=True))

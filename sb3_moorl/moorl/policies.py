"""MOORL policies: SB3's SAC policies plus a second, "inner" copy of the actor and critic."""

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, CombinedExtractor, NatureCNN
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.sac.policies import Actor, SACPolicy
from torch import nn


def fast_optimizer_kwargs(
    device: th.device | str,
    optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
    user_kwargs: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """
    The keyword arguments of ``optimizer_class``: ``user_kwargs``, with the fastest implementation torch offers on
    ``device`` (issue #5) unless the user chose one (``fused`` or ``foreach``; torch refuses both at once).

    Same update; torch's default on the CPU is a Python loop over the tensors (0.63 ms per Adam step of a
    2 x 256 critic here, against 0.10 ms fused).
    """
    user_kwargs = {} if user_kwargs is None else user_kwargs
    if "fused" in user_kwargs or "foreach" in user_kwargs:
        return dict(user_kwargs)
    device_type = th.device(device).type
    # Fused Adam on the CPU came with torch 2.4. Policies are built on the CPU and moved afterwards: no fused
    # kernels where the target may be MPS.
    fused_cpu = tuple(int(part) for part in th.__version__.split(".")[:2]) >= (2, 4)
    fused_ok = (device_type == "cuda" or (device_type == "cpu" and fused_cpu)) and not th.backends.mps.is_available()
    if optimizer_class in (th.optim.Adam, th.optim.AdamW) and fused_ok:
        return {"fused": True, **user_kwargs}
    if optimizer_class in (th.optim.Adam, th.optim.AdamW, th.optim.SGD):
        return {"foreach": True, **user_kwargs}
    return dict(user_kwargs)


class MOORLPolicy(SACPolicy):
    """
    Policy for MOORL: the networks of SAC's policy, twice.

    - ``actor``, ``critic``: the *meta* parameters (phi_meta, theta_meta). They act (``predict``), are
      saved, and are moved by the Reptile meta-update only; a network that MOORL's ``meta_update_networks``
      leaves out (or both, with ``meta_update=False``) takes the adapted weights instead.
    - ``inner_actor``, ``inner_critic``: the *inner* (fast) parameters. Each meta-iteration copies the meta
      weights into them and takes K SAC gradient steps with their optimizers (``inner_actor.optimizer``,
      ``inner_critic.optimizer``, Adam at the SAC learning rate). ``actor.optimizer`` and ``critic.optimizer``
      are the same two optimizers, where SB3 code looks for SAC's (issue #15): setting their learning rate
      changes the gradient steps, as in SAC; they hold the inner parameters, not ``actor.parameters()``.
    - ``critic_target``: the EMA target critic used by the inner SAC steps.

    With ``share_features_extractor=True`` (as the paper does for pixels) the actor and critic of each pair
    share one features extractor, trained by the actor loss as in SB3's SAC.

    All constructor arguments are those of :class:`stable_baselines3.sac.policies.SACPolicy`.
    """

    inner_actor: Actor
    inner_critic: ContinuousCritic

    def _make_actor_critic(self) -> tuple[Actor, ContinuousCritic]:
        actor = self.make_actor()
        features_extractor = actor.features_extractor if self.share_features_extractor else None
        return actor, self.make_critic(features_extractor=features_extractor)

    def _inner_optimizer_kwargs(self) -> dict[str, Any]:
        return fast_optimizer_kwargs(self.device, self.optimizer_class, self.optimizer_kwargs)

    def _build(self, lr_schedule: Schedule) -> None:
        # Meta networks
        self.actor, self.critic = self._make_actor_critic()
        # Inner networks, reset to the meta weights at the start of every meta-iteration
        self.inner_actor, self.inner_critic = self._make_actor_critic()
        self.inner_actor.load_state_dict(self.actor.state_dict())
        self.inner_critic.load_state_dict(self.critic.state_dict())
        self.inner_actor.optimizer = self.optimizer_class(
            self.inner_actor.parameters(),
            lr=lr_schedule(1),  # type: ignore[call-arg]
            **self._inner_optimizer_kwargs(),
        )
        self.inner_critic.optimizer = self.optimizer_class(
            self.inner_critic_parameters(),
            lr=lr_schedule(1),  # type: ignore[call-arg]
            **self._inner_optimizer_kwargs(),
        )
        # SB3 code reaches for `actor.optimizer` / `critic.optimizer`: the optimizers that take the gradient steps
        self.actor.optimizer = self.inner_actor.optimizer
        self.critic.optimizer = self.inner_critic.optimizer
        # The target critic never shares the features extractor
        self.critic_target = self.make_critic(features_extractor=None)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.set_training_mode(False)

    def inner_critic_parameters(self) -> list[th.Tensor]:
        """Parameters trained by the critic loss (a shared features extractor is trained by the actor, as in SAC)."""
        return [
            param
            for name, param in self.inner_critic.named_parameters()
            if not (self.share_features_extractor and name.startswith("features_extractor"))
        ]

    def meta_parameters(self, networks: str = "actor_critic") -> list[th.Tensor]:
        """
        Meta parameters of actor and critic, each once (a shared features extractor appears once).

        :param networks: "actor_critic" (all of them), "actor" (with a shared features extractor, which the actor
            loss trains) or "critic" (without it)
        """
        return self._select_parameters(self.actor, self.critic, networks)

    def inner_parameters(self, networks: str = "actor_critic") -> list[th.Tensor]:
        """Inner parameters, in the same order as :meth:`meta_parameters`."""
        return self._select_parameters(self.inner_actor, self.inner_critic, networks)

    def _select_parameters(self, actor: Actor, critic: ContinuousCritic, networks: str) -> list[th.Tensor]:
        actor_params, all_params = list(actor.parameters()), _unique(list(actor.parameters()) + list(critic.parameters()))
        if networks == "actor_critic":
            return all_params
        actor_ids = {id(param) for param in actor_params}
        if networks == "actor":
            return [param for param in all_params if id(param) in actor_ids]
        if networks == "critic":
            return [param for param in all_params if id(param) not in actor_ids]
        raise ValueError(f"networks must be 'actor_critic', 'actor' or 'critic', got {networks!r}")

    def meta_buffers(self) -> list[th.Tensor]:
        """Buffers (BatchNorm running statistics) of the meta actor and critic, each once."""
        return _unique(list(self.actor.buffers()) + list(self.critic.buffers()))

    def inner_buffers(self) -> list[th.Tensor]:
        """Buffers of the inner actor and critic, in the same order as :meth:`meta_buffers`."""
        return _unique(list(self.inner_actor.buffers()) + list(self.inner_critic.buffers()))

    def set_training_mode(self, mode: bool) -> None:
        super().set_training_mode(mode)
        self.inner_actor.set_training_mode(mode)
        self.inner_critic.set_training_mode(mode)


def _unique(params: list[nn.Parameter] | list[th.Tensor]) -> list[th.Tensor]:
    seen: set[int] = set()
    unique: list[th.Tensor] = []
    for param in params:
        if id(param) not in seen:
            seen.add(id(param))
            unique.append(param)
    return unique


MlpPolicy = MOORLPolicy


class CnnPolicy(MOORLPolicy):
    """MOORL policy for image observations (NatureCNN features extractor). Arguments as :class:`MOORLPolicy`."""

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        features_extractor_class: type[BaseFeaturesExtractor] = NatureCNN,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            observation_space, action_space, lr_schedule, features_extractor_class=features_extractor_class, **kwargs
        )


class MultiInputPolicy(MOORLPolicy):
    """MOORL policy for Dict observations (CombinedExtractor). Arguments as :class:`MOORLPolicy`."""

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        features_extractor_class: type[BaseFeaturesExtractor] = CombinedExtractor,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            observation_space, action_space, lr_schedule, features_extractor_class=features_extractor_class, **kwargs
        )

"""
The meta step's schedule, which belongs to the run and not to a ``learn()`` call (issues #14, #36): its horizon, the
progress along it, the step size of each ``train()`` call, and the warning where that step has reached 0 unnoticed.
"""

import warnings
from typing import TYPE_CHECKING, TypeVar

import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.type_aliases import MaybeCallback, Schedule
from stable_baselines3.common.utils import update_learning_rate

if TYPE_CHECKING:
    _Algorithm = OffPolicyAlgorithm  # what the mixin is mixed into, for mypy
else:
    _Algorithm = object

SelfMetaSchedule = TypeVar("SelfMetaSchedule", bound="MetaScheduleMixin")

_UNCHANGED = {
    "actor_critic": "the actor and critic",
    "critic": "the critic (the actor still takes the adapted weights)",
    "actor": "the actor (the critic still takes the adapted weights)",
}


class MetaScheduleMixin(_Algorithm):
    """
    The meta step size follows ``num_timesteps`` over one horizon: ``meta_horizon``, else the run's length (the first
    ``learn()`` call's total, lengthened by a continuation that ends beyond it), saved with the model, so that chunked
    ``learn()`` calls, ``load()`` and resumption take the steps one call would. It goes before ``OffPolicyAlgorithm``
    in the algorithm's bases.
    """

    # Set by the algorithm
    meta_update: bool
    meta_horizon: int | None
    meta_update_networks: str
    meta_lr_schedule: Schedule
    meta_optimizer: th.optim.Optimizer | None
    _run_horizon: int | None
    _in_learn: bool
    _warned_zero_meta_step: bool

    @property
    def meta_step_horizon(self) -> int | None:
        """
        The horizon of the meta step's schedule: ``meta_horizon``, else the run's length (the first ``learn()``'s
        total, or the end of a later ``learn(..., reset_num_timesteps=False)`` that goes beyond it; None before any).
        """
        return self.meta_horizon if self.meta_horizon is not None else self._run_horizon

    def _meta_progress_remaining(self) -> float:
        """
        Progress remaining of the meta step's schedule: ``1 - num_timesteps / horizon``, in [0, 1] (issue #14).

        It follows ``num_timesteps`` over the horizon (``meta_horizon``, or the run's length), not the
        current ``learn()`` call as SB3's ``_current_progress_remaining`` does. Before any ``learn()`` it is 1.
        """
        horizon = self.meta_step_horizon
        if horizon is None:
            return 1.0
        return min(max(1.0 - float(self.num_timesteps) / float(horizon), 0.0), 1.0)

    def _update_meta_learning_rate(self) -> float:
        """
        Set the meta optimizer's step size for a ``train()`` call, warn where it is 0 unnoticed, and return it.

        The last ``train()`` of the horizon runs at the anneal's end value, 0 by default: that is the schedule. The
        warning is for a zero step that would go unnoticed: ``train()`` outside ``learn()``, or a ``learn()`` call
        that runs past a stated ``meta_horizon`` (the default horizon follows the run: issue #36). Once per
        ``learn()`` call, not once per ``train()``.
        """
        assert self.meta_optimizer is not None
        meta_lr = self.meta_lr_schedule(self._meta_progress_remaining())
        update_learning_rate(self.meta_optimizer, meta_lr)
        if not self.meta_update or meta_lr != 0.0 or self._warned_zero_meta_step:
            return meta_lr
        horizon = self.meta_step_horizon
        # Inside a learn() call that ends at the horizon, a last rollout may overshoot it (train_freq in episodes)
        if self._in_learn and horizon is not None and self._total_timesteps <= horizon:
            return meta_lr
        when = "per learn() call" if self._in_learn else "until the next learn() call"
        warnings.warn(
            f"MOORL's meta step size is 0 (num_timesteps={self.num_timesteps}, meta step horizon={horizon}): "
            f"train() leaves {_UNCHANGED[self.meta_update_networks]} unchanged. To train on, set a longer horizon "
            "(`model.meta_horizon = <total environment steps of the run>`; RL Zoo: `-params meta_horizon:N`) "
            f"or a constant `meta_learning_rate`. Warned once {when}.",
            stacklevel=3,  # the caller of train()
        )
        self._warned_zero_meta_step = True
        return meta_lr

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, BaseCallback]:
        self._warned_zero_meta_step = False
        total_timesteps, callback = super()._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        # SB3 has made `total_timesteps` the step at which this call ends
        if reset_num_timesteps or self._run_horizon is None:
            # A new run: its first learn() call sets the default horizon
            self._run_horizon = total_timesteps
        elif total_timesteps > self._run_horizon:
            # A continuation past the horizon makes the run longer (issue #36): the anneal goes on over the new end,
            # instead of spending every step beyond the old one at step size 0. One that ends at or before the
            # horizon (a resumed checkpoint, a chunked run) keeps it, and so takes the same steps as one call would
            self._run_horizon = total_timesteps
        return total_timesteps, callback

    def learn(
        self: SelfMetaSchedule,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "MOORL",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfMetaSchedule:
        self._in_learn = True  # for the warning of a zero meta step
        try:
            return super().learn(
                total_timesteps=total_timesteps,
                callback=callback,
                log_interval=log_interval,
                tb_log_name=tb_log_name,
                reset_num_timesteps=reset_num_timesteps,
                progress_bar=progress_bar,
            )
        finally:
            self._in_learn = False

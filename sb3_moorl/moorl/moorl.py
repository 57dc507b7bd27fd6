import io
import pathlib
import warnings
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from minari import MinariDataset
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy, ContinuousCritic
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.common.utils import FloatSchedule, LinearSchedule, get_parameters_by_name, update_learning_rate
from stable_baselines3.sac.policies import Actor
from torch.nn import functional as F

from sb3_moorl.checkpoints import CompactReplayBufferMixin
from sb3_moorl.moorl.arguments import MetaUpdateNetworks, NStepDictObservationError, SamplingMode, TargetUpdateSource
from sb3_moorl.moorl.arguments import CHECKED_ARGUMENTS, check_arguments, check_n_step_observations, initial_temperature
from sb3_moorl.moorl.arguments import is_configured_n_step_buffer, learns_temperature, target_entropy_of
from sb3_moorl.moorl.model_file import check_model_file, check_weights_are_finite, torch_save_params
from sb3_moorl.moorl.model_file import upgrade_saved_attributes
from sb3_moorl.moorl.policies import CnnPolicy, MlpPolicy, MOORLPolicy, MultiInputPolicy, fast_optimizer_kwargs
from sb3_moorl.moorl.schedule import MetaScheduleMixin
from sb3_moorl.moorl.updates import copy_parameters, reptile_update, soft_bellman_target, soft_update, squashed_gaussian_sample
from sb3_moorl.offline.batches import Samples
from sb3_moorl.offline.mixin import OfflineDatasetMixin

SelfMOORL = TypeVar("SelfMOORL", bound="MOORL")

# Never pickled: network aliases, parameter lists, the dataset handle, the offline buffer (the dataset id is), flags
_EXCLUDED_SAVE_PARAMS = (
    "actor critic critic_target inner_actor inner_critic offline_buffer _offline_dataset _meta_params _inner_params "
    "_reptile_meta_params _reptile_inner_params _copied_meta_params _copied_inner_params _inner_critic_params "
    "_target_params _target_source_params batch_norm_stats batch_norm_stats_target _meta_buffers _inner_buffers "
    "_in_learn _warned_zero_meta_step"
).split()

__all__ = ["MOORL", "NStepDictObservationError"]


class MOORL(OfflineDatasetMixin, MetaScheduleMixin, CompactReplayBufferMixin, OffPolicyAlgorithm):
    """
    Meta Offline-Online Reinforcement Learning (MOORL)

    Paper: "MOORL: A Framework for Integrating Offline-Online Reinforcement Learning"
    (G. Chaudhary, W. U. Mondal, L. Behera, 2025)

    MOORL learns from an offline dataset and online interaction with SAC (https://arxiv.org/abs/1801.01290)
    as the base learner and Reptile (https://arxiv.org/abs/1803.02999) as the meta-learner. Each meta-iteration
    (Algorithm 1 of the paper) picks the offline or the online buffer at random, copies the meta actor and critic
    into the inner ones, takes ``inner_steps`` (K) SAC gradient steps on batches from the picked buffer, then makes
    the Reptile meta-update (``meta - adapted`` as the gradient of the meta parameters, a step annealed over the
    run). The choices the paper leaves open, the counters and the ablations: docs/moorl.md, "Design".

    :param policy: The policy model to use (MlpPolicy, CnnPolicy, MultiInputPolicy)
    :param env: The environment to learn from (if registered in Gym, can be str); None: ``offline_dataset``'s eval env
    :param offline_dataset: a Minari dataset id (local store) or ``MinariDataset``, read at ``learn()``, not saved (its id is)
    :param learning_rate: learning rate of the inner Adam optimizers, or a function of the progress remaining (1 -> 0)
    :param buffer_size: size of the online replay buffer
    :param learning_starts: how many steps of the model to collect transitions for before learning starts
    :param batch_size: Minibatch size for each inner gradient step
    :param tau: the soft update coefficient of the target critic ("Polyak update", the paper's rho)
    :param gamma: the discount factor
    :param train_freq: Update the model every ``train_freq`` steps, or a tuple like ``(5, "step")``, ``(2, "episode")``
    :param gradient_steps: meta-iterations (K SAC steps and a meta-update each) after each rollout; -1: one per env step
    :param action_noise: the action noise type (None by default), this can help for hard exploration problem
    :param replay_buffer_class: Online replay buffer class to use (for instance ``HerReplayBuffer``); None: automatic
    :param replay_buffer_kwargs: Keyword arguments to pass to the online replay buffer on creation.
    :param optimize_memory_usage: Enable a memory efficient variant of the online replay buffer at a cost of more
        complexity. See https://github.com/DLR-RM/stable-baselines3/issues/37#issuecomment-637501195
    :param n_steps: n-step returns when above 1, on both buffers (SB3's ``NStepReplayBuffer`` semantics)
    :param ent_coef: Entropy temperature (the paper's alpha); 'auto' learns it from the paper's 1.0, 'auto_0.1' from 0.1
    :param ent_coef_learning_rate: learning rate of the temperature's optimizer (a float or a schedule of the progress
        remaining); None: ``learning_rate``, as in SAC (issue #18)
    :param target_update_interval: update the target every that many inner steps (meta-iterations with source "meta")
    :param target_entropy: target entropy when learning ``ent_coef``; 'auto' is the paper's ``-dim(A) / 2``
    :param use_sde: Whether to use generalized State Dependent Exploration (gSDE) instead of action noise exploration
    :param sde_sample_freq: Sample a new noise matrix every n steps when using gSDE (-1: only at the rollout's start)
    :param use_sde_at_warmup: Whether to use gSDE instead of uniform sampling during the warm up phase
    :param inner_steps: K, the number of SAC gradient steps of the inner-loop adaptation (paper: 4)
    :param meta_update: Make the Reptile meta-update. False: the adapted weights become the meta weights (an ablation)
    :param meta_learning_rate: step size of the meta optimizer, a float or a schedule of the meta progress remaining
        ``1 - num_timesteps / horizon``. Default: linear from 1 to 0 (Reptile)
    :param meta_horizon: environment steps the ``meta_learning_rate`` schedule spans. None: the run's length (the
        first ``learn()``'s total, lengthened by a continuation beyond it; docs/moorl.md, "Design")
    :param meta_update_networks: networks the meta-update moves: "actor_critic" (Algorithm 1), "critic" or "actor"
    :param meta_optimizer_class: optimizer that receives the pseudo-gradient ``meta - adapted``: ``th.optim.SGD``
        (Reptile's interpolation, the default) or ``th.optim.Adam`` (the paper's form)
    :param meta_optimizer_kwargs: extra arguments of the meta optimizer (excluding the learning rate)
    :param sampling_mode: "pick_buffer" (one buffer per meta-iteration, MOORL), "symmetric" (every batch mixes both,
        as RLPD) or "offline_then_online" (the iteration's offline share first)
    :param offline_ratio: chance of the offline buffer ("pick_buffer"), or offline share of a batch or meta-iteration
    :param clipped_double_q: target is the minimum over critics (SAC; the paper's default); False: their mean
    :param entropy_backup: subtract the entropy term in the critic's target (SAC; the paper's default)
    :param target_update_source: the critic the target tracks: "inner" (after each inner step) or "meta" (each meta-update)
    :param reward_scale: training rewards of both buffers are ``reward_scale * r + reward_shift`` (not logged returns)
    :param reward_shift: see ``reward_scale`` (AntMaze: -1, as IQL and RLPD)
    :param download_dataset: download ``offline_dataset`` from Minari's remote when it is not stored locally
    :param stats_window_size: Window size for the rollout logging, in episodes
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param policy_kwargs: additional arguments to be passed to the policy on creation
    :param verbose: Verbosity level: 0 for no output, 1 for info messages, 2 for debug messages
    :param seed: Seed for the pseudo random generators
    :param device: Device (cpu, cuda, ...) on which the code should be run; auto: the GPU if possible
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }
    policy: MOORLPolicy
    actor: Actor
    critic: ContinuousCritic
    critic_target: ContinuousCritic
    inner_actor: Actor
    inner_critic: ContinuousCritic

    def __init__(
        self,
        policy: str | type[MOORLPolicy],
        env: GymEnv | str | None,
        offline_dataset: str | MinariDataset | None = None,
        learning_rate: float | Schedule = 3e-4,
        buffer_size: int = 1_000_000,  # 1e6
        learning_starts: int = 100,
        batch_size: int = 256,
        tau: float = 0.005,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 1,
        ent_coef: str | float = "auto",
        ent_coef_learning_rate: float | Schedule | None = None,
        target_update_interval: int = 1,
        target_entropy: str | float = "auto",
        use_sde: bool = False,
        sde_sample_freq: int = -1,
        use_sde_at_warmup: bool = False,
        inner_steps: int = 4,
        meta_update: bool = True,
        meta_learning_rate: float | Schedule | None = None,
        meta_horizon: int | None = None,
        meta_update_networks: MetaUpdateNetworks = "actor_critic",
        meta_optimizer_class: type[th.optim.Optimizer] = th.optim.SGD,
        meta_optimizer_kwargs: dict[str, Any] | None = None,
        sampling_mode: SamplingMode = "pick_buffer",
        offline_ratio: float = 0.5,
        clipped_double_q: bool = True,
        entropy_backup: bool = True,
        target_update_source: TargetUpdateSource = "inner",
        reward_scale: float = 1.0,
        reward_shift: float = 0.0,
        download_dataset: bool = False,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        env = self._init_offline_dataset(offline_dataset, download_dataset, env, recover_env=_init_setup_model)

        super().__init__(
            policy,
            env,  # type: ignore[arg-type]
            learning_rate,
            buffer_size,
            learning_starts,
            batch_size,
            tau,
            gamma,
            train_freq,
            gradient_steps,
            action_noise,
            replay_buffer_class=replay_buffer_class,
            # Copies: SB3 adds keys to these dicts in place (`use_sde`; `n_steps` and `gamma` for n-step returns),
            # which would change a dict the caller passes on to another model
            replay_buffer_kwargs=None if replay_buffer_kwargs is None else dict(replay_buffer_kwargs),
            optimize_memory_usage=optimize_memory_usage,
            n_steps=n_steps,
            policy_kwargs=None if policy_kwargs is None else dict(policy_kwargs),
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
            use_sde=use_sde,
            sde_sample_freq=sde_sample_freq,
            use_sde_at_warmup=use_sde_at_warmup,
            supported_action_spaces=(spaces.Box,),
            support_multi_env=True,
        )

        self.target_entropy = target_entropy
        self.log_ent_coef: th.Tensor | None = None
        self.ent_coef = ent_coef
        self.ent_coef_learning_rate = ent_coef_learning_rate
        self.target_update_interval = target_update_interval
        self.ent_coef_optimizer: th.optim.Adam | None = None

        self.inner_steps = inner_steps
        self.meta_update = meta_update
        # Reptile's schedule: the meta step size goes linearly from 1 to 0 with the fraction of training done
        self.meta_learning_rate = LinearSchedule(1.0, 0.0, 1.0) if meta_learning_rate is None else meta_learning_rate
        self.meta_horizon = meta_horizon
        self.meta_update_networks = meta_update_networks
        self._run_horizon: int | None = None  # the default horizon, the run's length (issues #14, #36)
        self._in_learn = False
        self._warned_zero_meta_step = False  # once per learn() call, not once per train()
        self.meta_optimizer_class = meta_optimizer_class
        self.meta_optimizer_kwargs = {} if meta_optimizer_kwargs is None else meta_optimizer_kwargs
        self.meta_optimizer: th.optim.Optimizer | None = None
        self.sampling_mode = sampling_mode
        self.offline_ratio = offline_ratio
        self.clipped_double_q = clipped_double_q
        self.entropy_backup = entropy_backup
        self.target_update_source = target_update_source
        self.reward_scale = reward_scale
        self.reward_shift = reward_shift
        # Inner SAC steps; `_n_updates` counts meta-iterations, as SAC counts gradient steps (issue #15)
        self._n_inner_updates = 0

        if _init_setup_model:
            self._setup_model()
            if self._offline_dataset is not None:
                # The handle is at hand (a MinariDataset, or the env was recovered from it): check its spaces now
                self._check_dataset_spaces(self._offline_dataset)

    # ------------------------------------------------------------------ set-up

    def _check_arguments(self) -> None:
        # The arguments as the model holds them (also after load()), and the returns its online buffer computes
        check_arguments(**{name: getattr(self, name) for name in CHECKED_ARGUMENTS}, n_step_settings=self._n_step_settings())

    def _setup_model(self) -> None:
        check_n_step_observations(self.n_steps, self.replay_buffer_class, self.observation_space)
        with warnings.catch_warnings():
            if is_configured_n_step_buffer(self.n_steps, self.gamma, self.replay_buffer_class, self.replay_buffer_kwargs):
                # SB3 2.9.2 warns that `n_steps` is ignored whenever `replay_buffer_class` is set, and the class is
                # saved: every load of an n-step model warned. Here the buffer's kwargs carry n_steps, so it is not.
                warnings.filterwarnings("ignore", message=r"`n_steps=\d+` is ignored because a custom `replay_buffer_class`")
            super()._setup_model()
        if not isinstance(self.policy, MOORLPolicy):
            raise TypeError(
                f"MOORL needs a MOORLPolicy (MlpPolicy, CnnPolicy, MultiInputPolicy of sb3_moorl), got "
                f"{type(self.policy).__name__}. A model saved by another algorithm (e.g. SAC) loads with that algorithm."
            )
        self._check_arguments()
        self._create_aliases()
        # Running mean and running var of the target's source critic, copied at every target update as in SAC
        source_critic = self.inner_critic if self.target_update_source == "inner" else self.critic
        self.batch_norm_stats = get_parameters_by_name(source_critic, ["running_"])
        self.batch_norm_stats_target = get_parameters_by_name(self.critic_target, ["running_"])
        # All buffers (BatchNorm statistics) of the meta and inner networks, copied with the weights (issue #15)
        self._meta_buffers = self.policy.meta_buffers()
        self._inner_buffers = self.policy.inner_buffers()
        self.target_entropy = target_entropy_of(self.target_entropy, self.action_space)  # 'auto': the paper's -dim(A) / 2
        if learns_temperature(self.ent_coef):
            init_value = initial_temperature(self.ent_coef)  # 'auto': the paper's 1.0
            # Optimize the log of the entropy coeff, see https://github.com/rail-berkeley/softlearning/issues/37
            self.log_ent_coef = th.log(th.ones(1, device=self.device) * init_value).requires_grad_(True)
            self.ent_coef_lr_schedule = (
                self.lr_schedule if self.ent_coef_learning_rate is None else FloatSchedule(self.ent_coef_learning_rate)
            )
            self.ent_coef_optimizer = th.optim.Adam(
                [self.log_ent_coef], lr=self.ent_coef_lr_schedule(1), **fast_optimizer_kwargs(self.device)
            )
        else:
            self.ent_coef_tensor = th.tensor(float(self.ent_coef), device=self.device)

        self.meta_lr_schedule = FloatSchedule(self.meta_learning_rate)
        self._meta_params = self.policy.meta_parameters()
        self._inner_params = self.policy.inner_parameters()
        self._inner_critic_params = self.policy.inner_critic_parameters()
        self._target_params: list[th.Tensor] = list(self.critic_target.parameters())
        self._target_source_params: list[th.Tensor] = list(
            (self.inner_critic if self.target_update_source == "inner" else self.critic).parameters()
        )
        # The parameters the Reptile step moves, and those that take the adapted weights (meta_update_networks)
        other = {"actor_critic": None, "critic": "actor", "actor": "critic"}[self.meta_update_networks]
        self._reptile_meta_params = self.policy.meta_parameters(self.meta_update_networks)
        self._reptile_inner_params = self.policy.inner_parameters(self.meta_update_networks)
        self._copied_meta_params = [] if other is None else self.policy.meta_parameters(other)
        self._copied_inner_params = [] if other is None else self.policy.inner_parameters(other)
        self.meta_optimizer = self.meta_optimizer_class(
            self._reptile_meta_params,
            lr=self.meta_lr_schedule(1),  # type: ignore[call-arg]
            **fast_optimizer_kwargs(self.device, self.meta_optimizer_class, self.meta_optimizer_kwargs),
        )

    def _create_aliases(self) -> None:
        self.actor = self.policy.actor
        self.critic = self.policy.critic
        self.critic_target = self.policy.critic_target
        self.inner_actor = self.policy.inner_actor
        self.inner_critic = self.policy.inner_critic

    # ---------------------------------------------------------------- training

    def _action_log_prob(self, actor: Actor, observations: Any) -> tuple[th.Tensor, th.Tensor]:
        """``actor.action_log_prob``, with a direct formula for the squashed Gaussian (gSDE keeps SB3's path)."""
        if self.use_sde:
            return actor.action_log_prob(observations)
        mean_actions, log_std, _ = actor.get_action_dist_params(observations)
        return squashed_gaussian_sample(mean_actions, log_std)

    def _inner_step(self, batch: Samples, stats: dict[str, th.Tensor]) -> None:
        """One SAC gradient step on the inner actor and critic (SB3 SAC's ``train()`` body)."""
        actor, critic = self.inner_actor, self.inner_critic
        discounts = batch.discounts if batch.discounts is not None else self.gamma
        # We need to sample because `log_std` may have changed between two gradient steps
        if self.use_sde:
            actor.reset_noise()
        actions_pi, log_prob = self._action_log_prob(actor, batch.observations)
        log_prob = log_prob.reshape(-1, 1)

        if self.ent_coef_optimizer is not None and self.log_ent_coef is not None:
            # Detach the temperature from the other losses, see https://github.com/rail-berkeley/softlearning/issues/60
            ent_coef = th.exp(self.log_ent_coef.detach())
            assert isinstance(self.target_entropy, float)
            ent_coef_loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
            self.ent_coef_optimizer.zero_grad()
            ent_coef_loss.backward()
            self.ent_coef_optimizer.step()
            stats["ent_coef_loss"] += ent_coef_loss.detach()
        else:
            ent_coef = self.ent_coef_tensor
        stats["ent_coef"] += ent_coef.detach().squeeze()

        with th.no_grad():
            next_actions, next_log_prob = self._action_log_prob(actor, batch.next_observations)
            next_q_values = th.cat(self.critic_target(batch.next_observations, next_actions), dim=1)
            target_q_values = soft_bellman_target(
                batch.rewards,
                batch.dones,
                discounts,
                next_q_values,
                next_log_prob.reshape(-1, 1),
                ent_coef,
                clipped_double_q=self.clipped_double_q,
                entropy_backup=self.entropy_backup,
            )

        current_q_values = critic(batch.observations, batch.actions)
        critic_loss = 0.5 * sum(F.mse_loss(current_q, target_q_values) for current_q in current_q_values)
        assert isinstance(critic_loss, th.Tensor)
        critic.optimizer.zero_grad()
        critic_loss.backward()
        critic.optimizer.step()
        stats["critic_loss"] += critic_loss.detach()
        stats["q_value"] += current_q_values[0].detach().mean()

        # Actor loss (eq. 17): no gradient is needed for the critic's own weights
        for param in self._inner_critic_params:
            param.requires_grad_(False)
        q_values_pi = th.cat(critic(batch.observations, actions_pi), dim=1)
        for param in self._inner_critic_params:
            param.requires_grad_(True)
        if self.clipped_double_q:
            q_pi = q_values_pi.min(dim=1, keepdim=True).values
        else:
            q_pi = q_values_pi.mean(dim=1, keepdim=True)
        actor_loss = (ent_coef * log_prob - q_pi).mean()
        actor.optimizer.zero_grad()
        actor_loss.backward()
        actor.optimizer.step()
        stats["actor_loss"] += actor_loss.detach()

    def _update_target(self) -> None:
        soft_update(self._target_params, self._target_source_params, self.tau)
        # Copy running stats, see GH issue #996
        if self.batch_norm_stats:
            soft_update(self.batch_norm_stats_target, self.batch_norm_stats, 1.0)

    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        """
        Run ``gradient_steps`` meta-iterations, each ``inner_steps`` SAC steps and one meta-update. Outside ``learn()``
        too: the meta step of the model's ``num_timesteps`` (warned where it is 0), the offline dataset read first if
        it is not yet, and a logger that writes nothing if the model has none (after ``load()``).

        :param gradient_steps: number of meta-iterations
        :param batch_size: batch size of each inner SAC step
        """
        assert self.meta_optimizer is not None
        # Outside learn() (a loaded model's train()), the dataset is read here: never a silent online-only step
        self._setup_offline_buffer()
        self._check_online_buffer_filled(batch_size)
        if not hasattr(self, "_logger"):
            # SB3 makes its logger in learn(). Not through set_logger(): the next learn() still makes its own
            self._logger = Logger(folder=None, output_formats=[])
        self.policy.set_training_mode(True)
        inner_optimizers = [self.inner_actor.optimizer, self.inner_critic.optimizer]
        if self.ent_coef_optimizer is not None and self.ent_coef_learning_rate is None:
            inner_optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(inner_optimizers)
        if self.ent_coef_optimizer is not None and self.ent_coef_learning_rate is not None:
            ent_coef_lr = self.ent_coef_lr_schedule(self._current_progress_remaining)
            update_learning_rate(self.ent_coef_optimizer, ent_coef_lr)
            self.logger.record("train/ent_coef_learning_rate", ent_coef_lr)
        meta_lr = self._update_meta_learning_rate()  # the run's schedule; a warning where it is 0 unnoticed

        zero = th.zeros((), device=self.device)
        stats = {name: zero.clone() for name in ("critic_loss", "actor_loss", "ent_coef", "ent_coef_loss", "q_value")}
        n_offline_iterations = 0
        for _ in range(gradient_steps):
            offline = self.offline_buffer is not None and np.random.random() < self.offline_ratio
            n_offline_iterations += int(offline and self.sampling_mode == "pick_buffer")
            batches = self._sample_batches(self.inner_steps, batch_size, offline)
            # Inner loop: start from the meta weights (the inner Adam moments carry over: docs/moorl.md, Design)
            copy_parameters(self._inner_params, self._meta_params)
            if self._meta_buffers:
                copy_parameters(self._inner_buffers, self._meta_buffers)  # BatchNorm statistics (issue #15)
            for batch in batches:
                self._inner_step(batch, stats)
                self._n_inner_updates += 1
                if self.target_update_source == "inner" and self._n_inner_updates % self.target_update_interval == 0:
                    self._update_target()
            # Outer loop: the Reptile meta-update
            if self.meta_update:
                reptile_update(self._reptile_meta_params, self._reptile_inner_params, self.meta_optimizer)
                if self._copied_meta_params:
                    copy_parameters(self._copied_meta_params, self._copied_inner_params)
            else:
                copy_parameters(self._meta_params, self._inner_params)
            if self._meta_buffers:
                # Running statistics average the batches seen: the meta networks take the adapted ones (issue #15)
                copy_parameters(self._meta_buffers, self._inner_buffers)
            self._n_updates += 1
            if self.target_update_source == "meta" and self._n_updates % self.target_update_interval == 0:
                self._update_target()

        n_inner = max(gradient_steps * self.inner_steps, 1)
        means = {name: float((value / n_inner).item()) for name, value in stats.items()}  # one sync per train() call
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/n_inner_updates", self._n_inner_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", means["ent_coef"])
        self.logger.record("train/actor_loss", means["actor_loss"])
        self.logger.record("train/critic_loss", means["critic_loss"])
        self.logger.record("train/q_value", means["q_value"])
        if self.ent_coef_optimizer is not None:
            self.logger.record("train/ent_coef_loss", means["ent_coef_loss"])
        self.logger.record("train/meta_lr", meta_lr)
        if self.offline_buffer is not None:
            # Share of the data that came from the offline buffer in this call
            if self.sampling_mode == "pick_buffer":
                share = n_offline_iterations / max(gradient_steps, 1)
            else:
                share = self._offline_share(batch_size)
            self.logger.record("train/offline_share", share)

    # ------------------------------------------------------------ save / load

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfMOORL],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        offline_dataset: str | MinariDataset | None = None,
        **kwargs: Any,
    ) -> SelfMOORL:
        """
        Load a model from a zip-file (see ``BaseAlgorithm.load``); its dataset (the saved id) is read at ``learn()``.

        :param offline_dataset: attach this dataset instead of the one the model was trained with
        """
        if cls._get_torch_save_params is MOORL._get_torch_save_params:  # a subclass may save other parts
            check_model_file(path, {**(custom_objects or {}), **kwargs})  # before SB3, which restores whichever parts it holds
        model = super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)
        if "ent_coef" in kwargs and not learns_temperature(kwargs["ent_coef"]):  # SB3 restores the saved tensor over it
            model.ent_coef_tensor = th.tensor(float(kwargs["ent_coef"]), device=model.device)
        check_weights_are_finite(model, path)
        upgrade_saved_attributes(model.__dict__)
        if offline_dataset is not None:
            model.set_offline_dataset(offline_dataset)
        return model

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), *_EXCLUDED_SAVE_PARAMS]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return torch_save_params(learns_ent_coef=self.ent_coef_optimizer is not None)

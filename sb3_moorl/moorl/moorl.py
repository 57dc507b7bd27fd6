import io
import pathlib
import pickle
import warnings
from typing import Any, ClassVar, Literal, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from minari import MinariDataset
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy, ContinuousCritic
from stable_baselines3.common.save_util import save_to_pkl
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import FloatSchedule, LinearSchedule, get_parameters_by_name, update_learning_rate
from stable_baselines3.sac.policies import Actor
from torch.nn import functional as F

from sb3_moorl.checkpoints import CompactReplayBuffer
from sb3_moorl.moorl.policies import CnnPolicy, MlpPolicy, MOORLPolicy, MultiInputPolicy, fast_optimizer_kwargs
from sb3_moorl.moorl.updates import (
    copy_parameters,
    reptile_update,
    soft_bellman_target,
    soft_update,
    squashed_gaussian_sample,
)
from sb3_moorl.offline import OfflineBuffer, interleave_samples, load_minari_dataset, split_samples
from sb3_moorl.offline.batches import Samples
from sb3_moorl.offline.loading import (
    check_action_space,
    check_observation_space,
    dataset_episodes_of,
    dataset_id_of,
    is_in_store,
)

SelfMOORL = TypeVar("SelfMOORL", bound="MOORL")

SamplingMode = Literal["pick_buffer", "symmetric", "offline_then_online"]
SAMPLING_MODES = ("pick_buffer", "symmetric", "offline_then_online")
TargetUpdateSource = Literal["inner", "meta"]
MetaUpdateNetworks = Literal["actor_critic", "critic", "actor"]

_N_STEP_SHIFT_ERROR = (
    "reward_shift with n-step returns (n_steps > 1) needs gamma < 1: the shift of each reward summed in a return is "
    "recovered from the return's discount gamma^m. Use gamma < 1 or n_steps=1."
)


class NStepDictObservationError(ValueError, AssertionError):
    """
    n-step returns asked for with Dict observations. A ``ValueError`` that names the fix, and an ``AssertionError``
    too, so that code written against SB3's assertion for the same case still catches it (issue #36).
    """


class MOORL(OffPolicyAlgorithm):
    """
    Meta Offline-Online Reinforcement Learning (MOORL)

    Paper: "MOORL: A Framework for Integrating Offline-Online Reinforcement Learning"
    (G. Chaudhary, W. U. Mondal, L. Behera, 2025)

    MOORL learns from an offline dataset and online interaction with SAC (https://arxiv.org/abs/1801.01290)
    as the base learner and Reptile (https://arxiv.org/abs/1803.02999) as the meta-learner. Each meta-iteration
    (Algorithm 1 of the paper):

    1. picks the offline or the online buffer at random (``offline_ratio`` is the chance of offline);
    2. copies the meta actor and critic into the inner ones and takes ``inner_steps`` (K) SAC gradient steps
       on batches from the picked buffer;
    3. makes the Reptile meta-update: ``meta - adapted`` is the gradient of the meta parameters, stepped by the
       meta optimizer, with a step size annealed over training.

    Choices the paper leaves open, and what this implementation does (each one is an argument):

    - Meta step: the default is Reptile's own interpolation ``meta += eps * (adapted - meta)`` (SGD on the
      pseudo-gradient) with ``eps`` annealed linearly from 1 to 0 over training, as Reptile's reference scripts
      do. "Over training" is ``meta_horizon`` environment steps, by default the run's length (the first ``learn()``
      call's total, lengthened by a continuation that ends beyond it: issue #36), and the anneal follows
      ``num_timesteps`` across chunked ``learn()`` calls and ``load()`` (issue #14); the
      paper anneals over its 300K-step run, so ``meta_horizon=300_000`` is its regime at any budget. The paper's
      literal form, the pseudo-gradient fed to Adam, is
      ``meta_optimizer_class=th.optim.Adam, meta_learning_rate=LinearSchedule(3e-4, 0, 1)``: Adam normalises the
      pseudo-gradient, so its learning rate rather than K sets how far the meta weights move, and at 3e-4 they move
      about K times slower than plain SAC's (docs/moorl.md, Notes: -1191 vs -100 return on Pendulum at 2K steps).
    - The inner Adam optimizers keep their moments from one meta-iteration to the next; only the weights are reset
      to the meta weights. Reptile's reference code keeps them too, but with ``beta1=0``, so that no first moment
      crosses a reset; SB3's default ``betas=(0.9, 0.999)`` carries momentum from earlier iterations (often the
      other buffer's) into each inner loop. Reptile's setting is
      ``policy_kwargs=dict(optimizer_kwargs=dict(betas=(0.0, 0.999)))`` (issue #18 screens it).
    - Each inner step draws its own mini-batch (K fresh batches per meta-iteration, as Reptile's inner loop does),
      so one meta-iteration consumes K x ``batch_size`` samples, like K SAC steps.
    - The target critic is an EMA of the inner critic, updated after every inner step as in SAC
      (``target_update_source="inner"``), or of the meta critic after each meta-update (``"meta"``).
    - The entropy temperature is not meta-learned: Algorithm 1 meta-updates only actor and critic; the inner steps
      tune it as SAC does, and it carries over between meta-iterations.
    - BatchNorm running statistics are averages of the batches seen, not learned weights: they are copied into the
      inner networks with the meta weights, and the meta networks take the adapted ones after each meta-iteration
      (not the Reptile step). The target critic copies its source critic's statistics at every target update, as
      SB3's SAC does (issue #15).

    Where MOORL's counters and optimizers differ from SAC's (issue #15): ``_n_updates`` (``train/n_updates``) counts
    meta-iterations, the units of ``gradient_steps``, as SAC counts its gradient steps; the inner SAC steps are
    ``_n_inner_updates`` (``train/n_inner_updates``), ``inner_steps`` times more. ``actor.optimizer`` and
    ``critic.optimizer`` are the inner optimizers (``inner_actor.optimizer``, ``inner_critic.optimizer``): they take
    the gradient steps and hold the inner parameters. The meta parameters move with ``meta_optimizer``.

    Ablations with the same code and speed: ``meta_update=False`` (the adapted weights replace the meta ones:
    plain SAC with K gradient steps per iteration) and ``sampling_mode="symmetric"`` (every batch half offline,
    half online, as RLPD; with ``meta_update=False`` it is "SAC with symmetric sampling"). "SAC online only" is
    ``offline_dataset=None, meta_update=False``.

    :param policy: The policy model to use (MlpPolicy, CnnPolicy, MultiInputPolicy)
    :param env: The environment to learn from (if registered in Gym, can be str). May be None when
        ``offline_dataset`` is given: the dataset's evaluation environment is recovered
        (``dataset.recover_environment(eval_env=True)``, the collection environment when the dataset has none)
    :param offline_dataset: The offline dataset: a Minari dataset id, read from the local Minari store
        (``MINARI_DATASETS_PATH``), or a ``MinariDataset``. It is read lazily, at the first ``learn()``, and never
        saved with the model (its id is). None: the meta-learning runs on online data alone
    :param learning_rate: learning rate of the inner Adam optimizers (actor, critic, entropy temperature),
        it can be a function of the current progress remaining (from 1 to 0)
    :param buffer_size: size of the online replay buffer
    :param learning_starts: how many steps of the model to collect transitions for before learning starts
    :param batch_size: Minibatch size for each inner gradient step
    :param tau: the soft update coefficient of the target critic ("Polyak update", the paper's rho)
    :param gamma: the discount factor
    :param train_freq: Update the model every ``train_freq`` steps. Alternatively pass a tuple of frequency and unit
        like ``(5, "step")`` or ``(2, "episode")``.
    :param gradient_steps: How many meta-iterations (each ``inner_steps`` SAC steps and one meta-update) to do after
        each rollout (see ``train_freq``). Set to ``-1`` means to do as many as steps done in the environment
        during the rollout.
    :param action_noise: the action noise type (None by default), this can help
        for hard exploration problem. Cf common.noise for the different action noise type.
    :param replay_buffer_class: Online replay buffer class to use (for instance ``HerReplayBuffer``).
        If ``None``, it will be automatically selected.
    :param replay_buffer_kwargs: Keyword arguments to pass to the online replay buffer on creation.
    :param optimize_memory_usage: Enable a memory efficient variant of the online replay buffer
        at a cost of more complexity.
        See https://github.com/DLR-RM/stable-baselines3/issues/37#issuecomment-637501195
    :param n_steps: When n_step > 1, uses n-step returns: SB3's NStepReplayBuffer for online data, and the same
        n-step returns (stopped at terminations, truncations and episode ends) on the offline buffer
    :param ent_coef: Entropy regularization coefficient (the paper's alpha). Set it to 'auto' to learn it
        automatically (initial value 1.0, the paper's) and 'auto_0.1' for using 0.1 as initial value
    :param ent_coef_learning_rate: learning rate of the entropy temperature's optimizer, a float or a schedule of
        the progress remaining; None: ``learning_rate``, as in SAC (issue #18: a faster inner learning rate without
        a faster temperature)
    :param target_update_interval: update the target network every ``target_update_interval`` inner gradient steps
        (``_n_inner_updates``; meta-iterations, ``_n_updates``, when ``target_update_source="meta"``)
    :param target_entropy: target entropy when learning ``ent_coef``; 'auto' is the paper's ``-dim(A) / 2``
    :param use_sde: Whether to use generalized State Dependent Exploration (gSDE)
        instead of action noise exploration (default: False)
    :param sde_sample_freq: Sample a new noise matrix every n steps when using gSDE
        Default: -1 (only sample at the beginning of the rollout)
    :param use_sde_at_warmup: Whether to use gSDE instead of uniform sampling
        during the warm up phase (before learning starts)
    :param inner_steps: K, the number of SAC gradient steps of the inner-loop adaptation (paper: 4)
    :param meta_update: Make the Reptile meta-update. False: the adapted weights become the meta weights
        (plain SAC updates on the picked buffer, an ablation)
    :param meta_learning_rate: step size of the meta optimizer, a float or a schedule of the meta progress
        remaining, ``1 - num_timesteps / meta_horizon`` (1 -> 0, clipped at 0). Default: annealed linearly from 1
        to 0 over ``meta_horizon`` steps (Reptile)
    :param meta_horizon: number of environment steps the ``meta_learning_rate`` schedule spans. None: the run's
        length, saved with the model: the ``total_timesteps`` of the first ``learn()`` call (re-set by a ``learn()``
        with ``reset_num_timesteps=True``), and the end of a ``learn(N, reset_num_timesteps=False)`` that goes beyond
        it (the anneal goes on from ``1 - num_timesteps / new_horizon``). Chunks that end within the horizon follow
        one schedule; state it when the run is longer than its first ``learn()`` (e.g. 300_000, the paper's run, in
        a 30K-step budget). A stated horizon is never changed: past it the step stays at the schedule's final value
        (0 by default: a warning says so). The inner optimizers' ``learning_rate`` schedule keeps SB3's meaning (the
        progress of the current ``learn()``)
    :param meta_update_networks: the networks the Reptile meta-update moves: "actor_critic" (Algorithm 1),
        "critic" or "actor"; the other one takes the adapted weights, as with ``meta_update=False`` (issue #18:
        the paper's stability claim is about the meta Q-function). A shared features extractor goes with the actor
    :param meta_optimizer_class: optimizer that receives the pseudo-gradient ``meta - adapted``: ``th.optim.SGD``
        (Reptile's interpolation, the default) or ``th.optim.Adam`` (the paper's form)
    :param meta_optimizer_kwargs: extra arguments of the meta optimizer (excluding the learning rate)
    :param sampling_mode: "pick_buffer": each meta-iteration trains on one buffer, picked at random (MOORL);
        "symmetric": every batch mixes both buffers, ``round(offline_ratio * batch_size)`` of it offline (RLPD's
        50/50); "offline_then_online": each meta-iteration's ``inner_steps * batch_size`` samples are
        ``offline_ratio`` offline then the rest online, in that order, cut into the K batches (with K = 4 and
        0.5: 2 pure offline batches, then 2 pure online ones; what "symmetric" did before issue #14)
    :param offline_ratio: chance of picking the offline buffer ("pick_buffer"), or the offline share of every
        batch ("symmetric") or of every meta-iteration ("offline_then_online")
    :param clipped_double_q: target is the minimum over critics (SAC; the paper's default); False: their mean
        (the paper's AntMaze setting)
    :param entropy_backup: subtract the entropy term in the critic's target (SAC; the paper's default);
        False for AntMaze in the paper
    :param target_update_source: "inner": the target critic tracks the inner critic after each inner step;
        "meta": it tracks the meta critic after each meta-update
    :param reward_scale: rewards of both buffers are used as ``reward_scale * r + reward_shift`` in training
        (AntMaze: ``reward_shift=-1``, as IQL and RLPD). Logged episode returns stay untransformed
    :param reward_shift: see ``reward_scale``
    :param download_dataset: download ``offline_dataset`` from Minari's remote when it is not stored locally
    :param stats_window_size: Window size for the rollout logging, specifying the number of episodes to average
        the reported success rate, mean episode length, and mean reward over
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param policy_kwargs: additional arguments to be passed to the policy on creation
    :param verbose: Verbosity level: 0 for no output, 1 for info messages (such as device or wrappers used), 2 for
        debug messages
    :param seed: Seed for the pseudo random generators
    :param device: Device (cpu, cuda, ...) on which the code should be run.
        Setting it to auto, the code will be run on the GPU if possible.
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
        self._offline_dataset: MinariDataset | None = None
        self.offline_buffer: OfflineBuffer | None = None
        # The episodes of `offline_dataset_id` the model trains on, when a subset (issue #15); None: all of them
        self.offline_dataset_episodes: list[int] | None = None
        self.download_dataset = download_dataset
        self.offline_dataset_id: str | None = self._resolve_dataset(offline_dataset)
        if env is None and _init_setup_model:
            if self.offline_dataset_id is None:
                raise ValueError("MOORL needs an environment: pass `env`, or an `offline_dataset` that can recover it.")
            # The dataset's evaluation environment (metadata only, no transitions read): the task its reference scores
            # are for, the collection one when it has none, as RL Zoo's command line picks it (D4RL AntMaze: the
            # fixed-goal task)
            env = self._get_offline_dataset().recover_environment(eval_env=True)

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
        # The run's length, the horizon when meta_horizon is None: the first learn() call's total, lengthened by a
        # continuation that ends beyond it (issues #14, #36)
        self._run_horizon: int | None = None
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

    def _n_step_buffer_configured(self) -> bool:
        """Whether the online buffer is an n-step buffer set up with this model's ``n_steps`` and ``gamma``."""
        return (
            self.n_steps > 1
            and self.replay_buffer_class is not None
            and issubclass(self.replay_buffer_class, NStepReplayBuffer)
            and self.replay_buffer_kwargs.get("n_steps") == self.n_steps
            and self.replay_buffer_kwargs.get("gamma") == self.gamma
        )

    def _check_arguments(self) -> None:
        if self.inner_steps < 1:
            raise ValueError(f"inner_steps must be at least 1, got {self.inner_steps}.")
        if self.sampling_mode not in SAMPLING_MODES:
            raise ValueError(f"sampling_mode must be one of {SAMPLING_MODES}, got {self.sampling_mode!r}.")
        if self.meta_update_networks not in ("actor_critic", "critic", "actor"):
            raise ValueError(
                f"meta_update_networks must be 'actor_critic', 'critic' or 'actor', got {self.meta_update_networks!r}."
            )
        if self.meta_horizon is not None and self.meta_horizon < 1:
            raise ValueError(f"meta_horizon must be a positive number of environment steps or None, got {self.meta_horizon}.")
        if self.target_update_source not in ("inner", "meta"):
            raise ValueError(f"target_update_source must be 'inner' or 'meta', got {self.target_update_source!r}.")
        if not 0.0 <= self.offline_ratio <= 1.0:
            raise ValueError(f"offline_ratio must be in [0, 1], got {self.offline_ratio}.")
        # The returns the online buffer computes (SB3 ignores `n_steps` beside a custom replay_buffer_class)
        n_steps, gamma = self._n_step_settings()
        if n_steps > 1 and self.reward_shift != 0.0 and gamma == 1.0:
            raise ValueError(_N_STEP_SHIFT_ERROR)
        if "lr" in self.meta_optimizer_kwargs:
            raise ValueError(
                "meta_optimizer_kwargs must not set 'lr': the meta step size is `meta_learning_rate` (a number or a "
                "schedule of the run's progress)."
            )

    def _setup_model(self) -> None:
        if self.n_steps > 1 and self.replay_buffer_class is None and isinstance(self.observation_space, spaces.Dict):
            # SB3 asserts it in _setup_model, with no way out named
            raise NStepDictObservationError(
                f"n-step returns (n_steps={self.n_steps}) need Box observations: SB3's NStepReplayBuffer does not "
                "support Dict observation spaces. Use n_steps=1 with MultiInputPolicy."
            )
        with warnings.catch_warnings():
            if self._n_step_buffer_configured():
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
        if self.target_entropy == "auto":
            # The paper's target entropy: -dim(A) / 2 (SAC uses -dim(A))
            assert self.action_space.shape is not None
            self.target_entropy = float(-np.prod(self.action_space.shape) / 2)
        else:
            self.target_entropy = float(self.target_entropy)

        if isinstance(self.ent_coef, str) and self.ent_coef.startswith("auto"):
            # The paper's initial entropy temperature: 1.0
            init_value = 1.0
            if "_" in self.ent_coef:
                written = self.ent_coef.split("_", 1)[1]
                try:
                    init_value = float(written)
                except ValueError:
                    init_value = float("nan")
                if not (np.isfinite(init_value) and init_value > 0.0):
                    raise ValueError(
                        f"ent_coef={self.ent_coef!r}: 'auto_<initial temperature>' needs a finite number above 0 "
                        "(e.g. 'auto_0.1'); 'auto' starts at the paper's 1.0."
                    )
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

    # --------------------------------------------------------- offline dataset

    def _resolve_dataset(self, offline_dataset: str | MinariDataset | None) -> str | None:
        if offline_dataset is None:
            return None
        if isinstance(offline_dataset, str):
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
                    stacklevel=3,
                )
            return dataset_id
        raise TypeError(
            "offline_dataset must be a Minari dataset id (str), a MinariDataset or None, "
            f"not {type(offline_dataset).__name__}."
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

        :param offline_dataset: a Minari dataset id, a ``MinariDataset``, or None
        """
        self._offline_dataset = None
        self.offline_buffer = None
        self.offline_dataset_episodes = None
        self.offline_dataset_id = self._resolve_dataset(offline_dataset)
        self._check_arguments()
        if self._offline_dataset is not None:
            self._check_dataset_spaces(self._offline_dataset)

    def _check_dataset_spaces(self, dataset: MinariDataset) -> None:
        """Check the dataset's spaces (metadata only) against the model's; raise a clear error on a mismatch."""
        check_observation_space(dataset.observation_space, self.observation_space, dataset_id_of(dataset))
        check_action_space(dataset.action_space, self.action_space, dataset_id_of(dataset))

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
        self._setup_offline_buffer()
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

    def _n_step_settings(self) -> tuple[int, float]:
        """``n_steps`` and gamma of the online buffer's returns, which the offline buffer's follow (issue #15)."""
        if isinstance(self.replay_buffer, NStepReplayBuffer):
            return self.replay_buffer.n_steps, self.replay_buffer.gamma
        return 1, self.gamma

    # ---------------------------------------------------------------- training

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
            raise ValueError(_N_STEP_SHIFT_ERROR)
        shift = 0.0 if self.reward_shift == 0.0 else self.reward_shift * (1.0 - samples.discounts) / (1.0 - gamma)
        return samples._replace(rewards=self.reward_scale * samples.rewards + shift)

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

    def _warn_if_meta_step_is_zero(self, meta_lr: float) -> None:
        # The last train() of the horizon runs at the anneal's end value, 0 by default: that is the schedule. Warn
        # where a zero step would go unnoticed: train() outside learn(), or a learn() call that runs past a stated
        # meta_horizon (the default horizon follows the run: issue #36).
        if not self.meta_update or meta_lr != 0.0 or self._warned_zero_meta_step:
            return
        horizon = self.meta_step_horizon
        # Inside a learn() call that ends at the horizon, a last rollout may overshoot it (train_freq in episodes)
        if self._in_learn and horizon is not None and self._total_timesteps <= horizon:
            return
        unchanged = {
            "actor_critic": "the actor and critic",
            "critic": "the critic (the actor still takes the adapted weights)",
            "actor": "the actor (the critic still takes the adapted weights)",
        }[self.meta_update_networks]
        when = "per learn() call" if self._in_learn else "until the next learn() call"
        warnings.warn(
            f"MOORL's meta step size is 0 (num_timesteps={self.num_timesteps}, meta step horizon={horizon}): "
            f"train() leaves {unchanged} unchanged. To train on, set a longer horizon "
            "(`model.meta_horizon = <total environment steps of the run>`; RL Zoo: `-params meta_horizon:N`) "
            f"or a constant `meta_learning_rate`. Warned once {when}.",
            stacklevel=3,
        )
        self._warned_zero_meta_step = True

    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        """
        Run ``gradient_steps`` meta-iterations, each ``inner_steps`` SAC steps and one meta-update.

        The meta step size is ``meta_learning_rate`` at the meta progress ``1 - num_timesteps / horizon``, also when
        ``train()`` is called outside ``learn()`` (the step of the model's current ``num_timesteps``; 1 before any
        ``learn()``). Where that step is 0, the meta weights do not move, and a warning says so. A model that has
        an offline dataset but has not read it yet (after ``load()``) reads it first, as ``learn()`` would; one
        that has no logger yet (after ``load()``, before any ``learn()``) records into one that writes nothing,
        unless ``set_logger()`` gave it one.

        :param gradient_steps: number of meta-iterations
        :param batch_size: batch size of each inner SAC step
        """
        assert self.meta_optimizer is not None
        # Outside learn() (a loaded model's train()), the dataset is read here: never a silent online-only step
        self._setup_offline_buffer()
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
        meta_lr = self.meta_lr_schedule(self._meta_progress_remaining())
        update_learning_rate(self.meta_optimizer, meta_lr)
        self._warn_if_meta_step_is_zero(meta_lr)

        zero = th.zeros((), device=self.device)
        stats = {name: zero.clone() for name in ("critic_loss", "actor_loss", "ent_coef", "ent_coef_loss", "q_value")}
        n_offline_iterations = 0
        for _ in range(gradient_steps):
            offline = self.offline_buffer is not None and np.random.random() < self.offline_ratio
            n_offline_iterations += int(offline and self.sampling_mode == "pick_buffer")
            batches = self._sample_batches(self.inner_steps, batch_size, offline)
            # Inner loop: start from the meta weights (the inner Adam moments carry over; see the class docstring)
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

    def learn(
        self: SelfMOORL,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "MOORL",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfMOORL:
        self._in_learn = True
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

    # ------------------------------------------------------------ save / load

    def save_replay_buffer(self, path: str | pathlib.Path | io.BufferedIOBase) -> None:
        """
        Save the online replay buffer as a pickle file, its filled rows only: SB3 pickles the whole preallocated
        buffer (294 MiB for a 1M-transition Walker2d buffer, whatever it holds). ``load_replay_buffer`` (SB3's, in MOORL
        or any other algorithm) reads it back at full size.

        :param path: Path to the file where the replay buffer should be saved (created if necessary)
        """
        assert self.replay_buffer is not None, "The replay buffer is not defined"
        save_to_pkl(path, CompactReplayBuffer(self.replay_buffer), self.verbose)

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
        own_n_step = None if own_buffer is None else self._n_step_settings()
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
                checks.append(("n-step returns (n_steps, gamma)", self._n_step_settings(), own_n_step))
            mismatches = [
                f"{what} {found} where the model has {expected}" for what, found, expected in checks if found != expected
            ]
            if mismatches:
                raise ValueError(
                    f"The replay buffer in {path} was filled by another environment or model: its "
                    f"{'; its '.join(mismatches)}. Load it into a model of the environment (number of environments, "
                    "n_steps) that filled it."
                )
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
        Load a model from a zip-file (see ``BaseAlgorithm.load``). The offline dataset is not read here: the saved
        dataset id (or ``offline_dataset``, to attach another one) is read at the next ``learn()``.

        :param offline_dataset: attach this dataset instead of the one the model was trained with
        """
        model = super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)
        if "_first_learn_total" in model.__dict__:
            # Saved before issue #36, under the name of what the default horizon was then
            model._run_horizon = model.__dict__.pop("_first_learn_total")
        if "_n_meta_updates" in model.__dict__:
            # Saved before issue #15: `_n_updates` counted inner steps, `_n_meta_updates` meta-iterations
            model._n_inner_updates = model._n_updates
            model._n_updates = model.__dict__.pop("_n_meta_updates")
        if offline_dataset is not None:
            model.set_offline_dataset(offline_dataset)
        return model

    def _excluded_save_params(self) -> list[str]:
        # Network aliases, the dataset handle and the offline buffer are never pickled (the dataset id is)
        return [
            *super()._excluded_save_params(),
            "actor",
            "critic",
            "critic_target",
            "inner_actor",
            "inner_critic",
            "offline_buffer",
            "_offline_dataset",
            "_meta_params",
            "_inner_params",
            "_reptile_meta_params",
            "_reptile_inner_params",
            "_copied_meta_params",
            "_copied_inner_params",
            "_inner_critic_params",
            "_target_params",
            "_target_source_params",
            "batch_norm_stats",
            "batch_norm_stats_target",
            "_meta_buffers",
            "_inner_buffers",
            "_in_learn",
            "_warned_zero_meta_step",
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts = ["policy", "inner_actor.optimizer", "inner_critic.optimizer", "meta_optimizer"]
        if self.ent_coef_optimizer is not None:
            saved_pytorch_variables = ["log_ent_coef"]
            state_dicts.append("ent_coef_optimizer")
        else:
            saved_pytorch_variables = ["ent_coef_tensor"]
        return state_dicts, saved_pytorch_variables

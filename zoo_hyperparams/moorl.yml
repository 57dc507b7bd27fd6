# MOORL hyperparameters for the RL Zoo entry points (python -m sb3_moorl.train, see docs/zoo.md).
#
# An experiment is an (environment, dataset) pair: `--dataset ID` picks the entry keyed by the dataset id,
# else the one keyed by the environment id, else `default`. A dataset entry names its environment (`env:`,
# used when the dataset is not stored locally; otherwise the environment is read from the dataset) and its
# dataset (`offline_dataset:`, the key itself). An environment entry serves any dataset of that environment,
# e.g. `--dataset local/hopper/medium-v0` uses `Hopper-v5`'s. `env` is ours; every other key is RL Zoo's
# (n_timesteps, policy, normalize, env_kwargs, n_envs, callback, ...) or an argument of MOORL.__init__.
# Values MOORL takes as objects can be written as strings: `meta_learning_rate: lin_1.0` (Reptile's linear
# anneal from 1.0 to 0) and `meta_optimizer_class: torch.optim.Adam`.
#
# Unless a comment says otherwise, values are the paper's (Chaudhary et al. 2025, "Implementation Details"
# table): batch 256, gamma 0.99, Adam lr 3e-4, tau (rho) 0.005, K = 4 inner SAC steps, 2 x 256 networks,
# initial temperature 1.0 (ent_coef: auto) and target entropy -dim(A)/2 (target_entropy: auto, MOORL's
# default), 300K environment steps. One meta-iteration (K SAC steps + 1 meta-update) per environment step
# (train_freq 1, gradient_steps 1: the paper's 1.5M gradient steps over 300K timesteps). Nothing is tuned yet.
#
# Datasets: Minari ids where Minari hosts the data: D4RL/antmaze/*-v1, D4RL/{pen,door,hammer}/expert-v2, and
# for the v5 locomotion environments mujoco/<env>/{medium,expert}-v0 (Minari's re-collection in the v5
# environments, not D4RL's v2 data; its `simple` level is not D4RL's random). D4RL's random, medium-replay
# and medium-expert have no v5 port on Minari: their ids are those of the project's collector
# (python -m sb3_moorl.datasets / scripts/build_datasets.sh, see docs/datasets.md), local/<env>/<level>-v0.

default: &moorl-defaults
  n_timesteps: !!float 3e5
  policy: MlpPolicy
  learning_rate: !!float 3e-4
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  inner_steps: 4
  ent_coef: auto
  target_entropy: auto
  train_freq: 1
  gradient_steps: 1
  # Not in the paper: uniform random actions seed the online buffer first (RL Zoo's SAC MuJoCo value)
  learning_starts: 10000
  policy_kwargs:
    net_arch: [256, 256]
  # The paper's literal meta-update (the pseudo-gradient fed to Adam) instead of Reptile's interpolation:
  # meta_optimizer_class: torch.optim.Adam
  # meta_learning_rate: lin_3e-4

# ---------------------------------------------------------------- D4RL locomotion (15 tasks)
# Shared block of the locomotion environments (the paper uses one setting for all of them)
HalfCheetah-v5: &mujoco-defaults
  <<: *moorl-defaults
Hopper-v5:
  <<: *mujoco-defaults
Walker2d-v5:
  <<: *mujoco-defaults

local/halfcheetah/random-v0:
  <<: *mujoco-defaults
  env: HalfCheetah-v5
  offline_dataset: local/halfcheetah/random-v0
mujoco/halfcheetah/medium-v0:
  <<: *mujoco-defaults
  env: HalfCheetah-v5
  offline_dataset: mujoco/halfcheetah/medium-v0
local/halfcheetah/medium-replay-v0:
  <<: *mujoco-defaults
  env: HalfCheetah-v5
  offline_dataset: local/halfcheetah/medium-replay-v0
local/halfcheetah/medium-expert-v0:
  <<: *mujoco-defaults
  env: HalfCheetah-v5
  offline_dataset: local/halfcheetah/medium-expert-v0
mujoco/halfcheetah/expert-v0:
  <<: *mujoco-defaults
  env: HalfCheetah-v5
  offline_dataset: mujoco/halfcheetah/expert-v0

local/hopper/random-v0:
  <<: *mujoco-defaults
  env: Hopper-v5
  offline_dataset: local/hopper/random-v0
mujoco/hopper/medium-v0:
  <<: *mujoco-defaults
  env: Hopper-v5
  offline_dataset: mujoco/hopper/medium-v0
local/hopper/medium-replay-v0:
  <<: *mujoco-defaults
  env: Hopper-v5
  offline_dataset: local/hopper/medium-replay-v0
local/hopper/medium-expert-v0:
  <<: *mujoco-defaults
  env: Hopper-v5
  offline_dataset: local/hopper/medium-expert-v0
mujoco/hopper/expert-v0:
  <<: *mujoco-defaults
  env: Hopper-v5
  offline_dataset: mujoco/hopper/expert-v0

local/walker2d/random-v0:
  <<: *mujoco-defaults
  env: Walker2d-v5
  offline_dataset: local/walker2d/random-v0
mujoco/walker2d/medium-v0:
  <<: *mujoco-defaults
  env: Walker2d-v5
  offline_dataset: mujoco/walker2d/medium-v0
local/walker2d/medium-replay-v0:
  <<: *mujoco-defaults
  env: Walker2d-v5
  offline_dataset: local/walker2d/medium-replay-v0
local/walker2d/medium-expert-v0:
  <<: *mujoco-defaults
  env: Walker2d-v5
  offline_dataset: local/walker2d/medium-expert-v0
mujoco/walker2d/expert-v0:
  <<: *mujoco-defaults
  env: Walker2d-v5
  offline_dataset: mujoco/walker2d/expert-v0

# ---------------------------------------------------------------- D4RL AntMaze (6 tasks)
# Minari's D4RL AntMaze datasets were collected in the v4 environments (27-d proprioception; v5 adds contact
# forces). Their metadata holds the maze and goal of the evaluation task, which the agent then acts in.
# The paper's AntMaze setting: no clipped double Q (mean of the critics), no entropy term in the target,
# rewards shifted by -1 (as IQL and RLPD); Dict observations (observation, achieved_goal, desired_goal).
AntMaze_UMaze-v4: &antmaze-defaults
  <<: *moorl-defaults
  policy: MultiInputPolicy
  clipped_double_q: false
  entropy_backup: false
  reward_shift: -1.0
AntMaze_Medium-v4:
  <<: *antmaze-defaults
AntMaze_Medium_Diverse_GR-v4:
  <<: *antmaze-defaults
AntMaze_Large-v4:
  <<: *antmaze-defaults
AntMaze_Large_Diverse_GR-v4:
  <<: *antmaze-defaults

D4RL/antmaze/umaze-v1:
  <<: *antmaze-defaults
  env: AntMaze_UMaze-v4
  offline_dataset: D4RL/antmaze/umaze-v1
D4RL/antmaze/umaze-diverse-v1:
  <<: *antmaze-defaults
  env: AntMaze_UMaze-v4
  offline_dataset: D4RL/antmaze/umaze-diverse-v1
D4RL/antmaze/medium-play-v1:
  <<: *antmaze-defaults
  env: AntMaze_Medium-v4
  offline_dataset: D4RL/antmaze/medium-play-v1
D4RL/antmaze/medium-diverse-v1:
  <<: *antmaze-defaults
  env: AntMaze_Medium_Diverse_GR-v4
  offline_dataset: D4RL/antmaze/medium-diverse-v1
D4RL/antmaze/large-play-v1:
  <<: *antmaze-defaults
  env: AntMaze_Large-v4
  offline_dataset: D4RL/antmaze/large-play-v1
D4RL/antmaze/large-diverse-v1:
  <<: *antmaze-defaults
  env: AntMaze_Large_Diverse_GR-v4
  offline_dataset: D4RL/antmaze/large-diverse-v1

# ---------------------------------------------------------------- D4RL Adroit (3 tasks)
# The expert split: the paper runs Adroit "with offline data consisting of expert-level trajectories", and
# its BC / ReBRAC columns are the published pen-, door- and hammer-expert scores (its task appendix says
# "human demonstrations": D4RL/<task>/human-v2 is the human split, if that is wanted instead).
AdroitHandPen-v1: &adroit-defaults
  <<: *moorl-defaults
AdroitHandDoor-v1:
  <<: *adroit-defaults
AdroitHandHammer-v1:
  <<: *adroit-defaults

D4RL/pen/expert-v2:
  <<: *adroit-defaults
  env: AdroitHandPen-v1
  offline_dataset: D4RL/pen/expert-v2
D4RL/door/expert-v2:
  <<: *adroit-defaults
  env: AdroitHandDoor-v1
  offline_dataset: D4RL/door/expert-v2
D4RL/hammer/expert-v2:
  <<: *adroit-defaults
  env: AdroitHandHammer-v1
  offline_dataset: D4RL/hammer/expert-v2

# ---------------------------------------------------------------- small local datasets (not in the paper)
# Built by scripts/build_datasets.sh; budgets sized for quick checks, not tuned.
# Any Pendulum-v1 dataset (e.g. the demo's local/pendulum/scripted-expert-v0)
Pendulum-v1: &pendulum-defaults
  <<: *moorl-defaults
  n_timesteps: 20000
  learning_starts: 1000
  learning_rate: !!float 1e-3  # RL Zoo's SAC value for Pendulum-v1
local/pendulum/expert-v0:
  <<: *pendulum-defaults
  env: Pendulum-v1
  offline_dataset: local/pendulum/expert-v0
# Any MountainCarContinuous-v0 dataset
MountainCarContinuous-v0: &mountaincar-defaults
  <<: *moorl-defaults
  n_timesteps: 50000
  learning_starts: 1000
local/mountaincar/expert-v0:
  <<: *mountaincar-defaults
  env: MountainCarContinuous-v0
  offline_dataset: local/mountaincar/expert-v0
# Any PointMaze_UMaze-v3 dataset (Dict observations: MultiInputPolicy; issue #15)
PointMaze_UMaze-v3: &pointmaze-defaults
  <<: *moorl-defaults
  policy: MultiInputPolicy
  n_timesteps: !!float 1e5
  learning_starts: 1000
local/pointmaze/umaze-v0:
  <<: *pointmaze-defaults
  env: PointMaze_UMaze-v3
  offline_dataset: local/pointmaze/umaze-v0

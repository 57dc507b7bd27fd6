"""Smoke runs: every option SB3 users rely on, with and without an offline dataset."""

import gymnasium as gym
import gymnasium_robotics
import minari
import numpy as np
import pytest
import torch as th
from conftest import CounterEnv, GoalEnv, ImageEnv, rollout_episodes, write_episodes
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.utils import LinearSchedule
from stable_baselines3.common.vec_env import VecNormalize

from sb3_moorl import MOORL

gym.register_envs(gymnasium_robotics)

SMALL = dict(batch_size=16, learning_starts=20, buffer_size=1000, policy_kwargs=dict(net_arch=[32, 32]), seed=0)


@pytest.mark.parametrize(
    "options",
    [
        {},
        {"sampling_mode": "symmetric"},
        {"meta_update": False},
        {"meta_update": False, "sampling_mode": "symmetric"},
        {"meta_optimizer_class": th.optim.Adam, "meta_learning_rate": LinearSchedule(3e-4, 0.0, 1.0)},
        {"clipped_double_q": False, "entropy_backup": False, "reward_shift": -1.0},
        {"target_update_source": "meta", "target_update_interval": 2},
        {"ent_coef": "auto_0.1", "target_entropy": -0.5},
        {"ent_coef": 0.2},
        {"use_sde": True, "sde_sample_freq": 4},
        {"action_noise": NormalActionNoise(np.zeros(1), 0.1 * np.ones(1))},
        {"train_freq": (1, "episode"), "gradient_steps": -1},
        {"train_freq": 4, "gradient_steps": 2, "inner_steps": 2},
        {"optimize_memory_usage": True, "replay_buffer_kwargs": {"handle_timeout_termination": False}},
        {"n_critics": 3},
        {"learning_rate": LinearSchedule(1e-3, 1e-4, 1.0)},
    ],
)
def test_options_with_dataset(pendulum_dataset, options):
    policy_kwargs = dict(SMALL["policy_kwargs"])
    if "n_critics" in options:
        policy_kwargs["n_critics"] = options.pop("n_critics")
    kwargs = {**SMALL, "policy_kwargs": policy_kwargs, **options}
    model = MOORL("MlpPolicy", "Pendulum-v1", offline_dataset=pendulum_dataset, **kwargs)
    model.learn(150)
    assert model.offline_buffer is not None and model.offline_buffer.size == 600
    logged = model.logger.name_to_value
    assert np.isfinite(logged["train/critic_loss"]) and np.isfinite(logged["train/actor_loss"])
    assert "train/offline_share" in logged and "train/meta_lr" in logged


def test_offline_share_logged(pendulum_dataset):
    model = MOORL("MlpPolicy", "Pendulum-v1", offline_dataset=pendulum_dataset, offline_ratio=1.0, **SMALL)
    model.learn(60)
    assert model.logger.name_to_value["train/offline_share"] == 1.0


def test_without_dataset_trains_online_only():
    """MOORL without a dataset: every iteration on the online buffer (the baselines' SAC steps: test_updates.py)."""
    model = MOORL("MlpPolicy", "Pendulum-v1", **SMALL)
    model.learn(60)
    assert model.offline_buffer is None
    # as SAC: one update per environment step after learning_starts (train_freq=1, gradient_steps=1)
    assert model._n_updates == 60 - 20
    assert model._n_inner_updates == (60 - 20) * model.inner_steps


def test_env_recovered_from_dataset(pendulum_dataset):
    model = MOORL("MlpPolicy", None, offline_dataset="test/pendulum/random-v0", **SMALL)
    assert model.env is not None and model.observation_space.shape == (3,)
    model.learn(30)


def test_env_required_without_dataset(make_dataset, counter_episodes):
    with pytest.raises(ValueError, match="needs an environment"):
        MOORL("MlpPolicy", None)
    # a dataset written without its environment cannot give one: the fix named, not Minari's env_spec message
    env = CounterEnv()
    make_dataset("test/counter/no-env-v0", counter_episodes, env.observation_space, env.action_space)
    with pytest.raises(ValueError, match=r"'test/counter/no-env-v0' records no environment to recover.*pass `env`"):
        MOORL("MlpPolicy", None, offline_dataset="test/counter/no-env-v0")


def test_dataset_type_error():
    with pytest.raises(TypeError, match="offline_dataset must be a Minari dataset id"):
        MOORL("MlpPolicy", "Pendulum-v1", offline_dataset=42)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"third positional argument, where SAC has learning_rate: pass SAC's arguments"):
        MOORL("MlpPolicy", "Pendulum-v1", 1e-3)  # type: ignore[arg-type]  # SAC's positional learning rate


def test_malformed_dataset_id_is_an_error_at_construction():
    """Not a FileNotFoundError advising `minari download pendulum-expert` at the first learn()."""
    with pytest.raises(ValueError, match=r"Invalid dataset id 'pendulum-expert': expected .*-v\(version\)"):
        MOORL("MlpPolicy", "Pendulum-v1", offline_dataset="pendulum-expert")


def test_missing_dataset_error_at_learn():
    model = MOORL("MlpPolicy", "Pendulum-v1", offline_dataset="nowhere/none/missing-v0", **SMALL)
    with pytest.raises(FileNotFoundError, match="minari download nowhere/none/missing-v0"):
        model.learn(10)


def test_dataset_of_other_env(pendulum_dataset):
    message = r"Observation space mismatch.*test/pendulum/random-v0.*shape=\(3,\).*shape=\(2,\)"
    # a MinariDataset handle is checked at construction (metadata only) ...
    with pytest.raises(ValueError, match=message):
        MOORL("MlpPolicy", "MountainCarContinuous-v0", offline_dataset=pendulum_dataset, **SMALL)
    # ... a dataset id when it is read, at the first learn()
    model = MOORL("MlpPolicy", "MountainCarContinuous-v0", offline_dataset="test/pendulum/random-v0", **SMALL)
    with pytest.raises(ValueError, match=message):
        model.learn(10)


def test_a_dataset_set_offline_dataset_refuses_leaves_the_attached_one(pendulum_dataset):
    """Nothing changes on an error: not the id, not the subset's episodes, not the buffer already read."""
    _, part = minari.split_dataset(pendulum_dataset, sizes=[2, 1], seed=0)
    model = MOORL("MlpPolicy", "Pendulum-v1", offline_dataset=part, **SMALL)
    model.learn(30)
    attached = (model.offline_dataset_id, model.offline_dataset_episodes, model.offline_buffer)
    env = gym.make("MountainCarContinuous-v0", max_episode_steps=20)
    other = write_episodes("test/mc/random-v0", rollout_episodes(env, 1), env.observation_space, env.action_space, env=env)
    with pytest.raises(ValueError, match="Observation space mismatch"):
        model.set_offline_dataset(other)
    assert (model.offline_dataset_id, model.offline_dataset_episodes, model.offline_buffer) == attached
    assert attached[1] is not None and len(attached[1]) == 1


def test_bad_arguments():
    with pytest.raises(ValueError, match="sampling_mode"):
        MOORL("MlpPolicy", "Pendulum-v1", sampling_mode="both")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="inner_steps"):
        MOORL("MlpPolicy", "Pendulum-v1", inner_steps=0)
    with pytest.raises(ValueError, match="offline_ratio"):
        MOORL("MlpPolicy", "Pendulum-v1", offline_ratio=1.5)
    with pytest.raises(ValueError, match="target_update_source must be 'inner' or 'meta'"):
        MOORL("MlpPolicy", "Pendulum-v1", target_update_source="both")  # type: ignore[arg-type]
    for ent_coef in ("auto_0", "auto_-1", "auto_fast", "auto_inf"):
        with pytest.raises(ValueError, match=r"ent_coef='auto_.*a finite number above 0 \(e\.g\. 'auto_0\.1'\)"):
            MOORL("MlpPolicy", "Pendulum-v1", ent_coef=ent_coef)
    with pytest.raises(ValueError, match=r"reward_shift with n-step returns.*gamma < 1"):
        MOORL("MlpPolicy", "Pendulum-v1", offline_dataset="test/y-v0", n_steps=3, gamma=1.0, reward_shift=-1.0)
    # NaN compares False with everything: it passed `meta_horizon < 1` and made the weights NaN at the first meta step
    for meta_horizon in (float("nan"), 0, "300000"):
        with pytest.raises(ValueError, match=r"meta_horizon must be a positive number of environment steps or None"):
            MOORL("MlpPolicy", "Pendulum-v1", meta_horizon=meta_horizon)  # type: ignore[arg-type]
    for meta_learning_rate in (float("nan"), float("inf"), -0.5):
        with pytest.raises(ValueError, match=r"meta_learning_rate must be a finite number >= 0"):
            MOORL("MlpPolicy", "Pendulum-v1", meta_learning_rate=meta_learning_rate)


def test_overrides_given_to_load_are_checked_as_the_constructor_checks_them(tmp_path):
    MOORL("MlpPolicy", "Pendulum-v1", **SMALL).save(tmp_path / "model")
    with pytest.raises(ValueError, match=r"meta_horizon must be a positive number"):
        MOORL.load(tmp_path / "model", meta_horizon=float("nan"))


def test_the_reward_shift_check_reads_the_buffer_that_was_built():
    """n-step returns are the online buffer's: refused when set through its kwargs, not where SB3 ignores n_steps."""
    undiscounted = dict(gamma=1.0, reward_shift=-1.0)
    with pytest.raises(ValueError, match=r"reward_shift with n-step returns.*gamma < 1"):
        MOORL(
            "MlpPolicy",
            "Pendulum-v1",
            replay_buffer_class=NStepReplayBuffer,
            replay_buffer_kwargs=dict(n_steps=3, gamma=1.0),
            **undiscounted,
        )
    with pytest.warns(UserWarning, match="`n_steps=3` is ignored"):  # SB3's warning: one-step returns
        model = MOORL("MlpPolicy", "Pendulum-v1", n_steps=3, replay_buffer_class=ReplayBuffer, **undiscounted)
    assert type(model.replay_buffer) is ReplayBuffer


def test_n_envs_and_callbacks(pendulum_dataset, tmp_path):
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=0)
    model = MOORL("MlpPolicy", env, offline_dataset=pendulum_dataset, tensorboard_log=str(tmp_path), **SMALL)
    eval_callback = EvalCallback(gym.make("Pendulum-v1"), eval_freq=50, n_eval_episodes=1, log_path=str(tmp_path))
    model.learn(200, callback=eval_callback, progress_bar=True)
    assert model.num_timesteps == 200
    assert len(eval_callback.evaluations_timesteps) == 2
    assert any(path.name.startswith("MOORL") for path in tmp_path.iterdir())


def test_vec_normalize(pendulum_dataset):
    env = VecNormalize(make_vec_env("Pendulum-v1", n_envs=1, seed=0))
    model = MOORL("MlpPolicy", env, offline_dataset=pendulum_dataset, **SMALL)
    model.learn(60)
    batch = model.offline_buffer.sample(500, env=env)  # type: ignore[union-attr]
    # normalized with the online statistics, clipped at clip_obs
    assert batch.observations.abs().max() <= env.clip_obs


def test_dict_observations(make_dataset):
    env = GoalEnv()
    dataset = make_dataset("test/goal/random-v0", rollout_episodes(env, 5), env.observation_space, env.action_space)
    model = MOORL("MultiInputPolicy", GoalEnv(), offline_dataset=dataset, **SMALL)
    model.learn(80)
    action, _ = model.predict(GoalEnv().reset(seed=0)[0], deterministic=True)
    assert action.shape == (2,)


def test_her_online_buffer(make_dataset):
    env = gym.make("PointMaze_UMaze-v3", max_episode_steps=30)
    dataset = make_dataset("test/pointmaze/random-v0", rollout_episodes(env, 2), env.observation_space, env.action_space)
    model = MOORL(
        "MultiInputPolicy",
        env,
        offline_dataset=dataset,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs=dict(n_sampled_goal=2, goal_selection_strategy="future"),
        **{**SMALL, "learning_starts": 60},
    )
    model.learn(100)
    assert isinstance(model.replay_buffer, HerReplayBuffer)


@pytest.mark.parametrize("share_features_extractor", [False, True])
def test_cnn_policy(make_dataset, share_features_extractor):
    env = ImageEnv()
    dataset = make_dataset("test/image/random-v0", rollout_episodes(env, 3), env.observation_space, env.action_space)
    model = MOORL(
        "CnnPolicy",
        ImageEnv(),
        offline_dataset=dataset,
        policy_kwargs=dict(
            net_arch=[32], features_extractor_kwargs=dict(features_dim=32), share_features_extractor=share_features_extractor
        ),
        **{key: value for key, value in SMALL.items() if key != "policy_kwargs"},
    )
    model.learn(40)
    # the offline buffer holds channel-first images, like the online buffer behind VecTransposeImage
    assert model.offline_buffer.observations.shape[1:] == model.observation_space.shape == (3, 36, 36)  # type: ignore[union-attr]
    if share_features_extractor:
        assert model.actor.features_extractor is model.critic.features_extractor
        assert model.inner_actor.features_extractor is model.inner_critic.features_extractor
        assert len(model.policy.meta_parameters()) == len(model.policy.inner_parameters())


def test_no_host_sync_per_step(pendulum_dataset, monkeypatch):
    """`.item()` (a host-device sync on a GPU) is called per train() call for logging, never per inner step."""
    model = MOORL("MlpPolicy", "Pendulum-v1", offline_dataset=pendulum_dataset, **SMALL)
    model.learn(30)
    calls = []
    original = th.Tensor.item
    monkeypatch.setattr(th.Tensor, "item", lambda self: calls.append(1) or original(self))
    model.train(gradient_steps=1, batch_size=16)
    one_iteration = len(calls)
    calls.clear()
    model.train(gradient_steps=10, batch_size=16)
    assert len(calls) == one_iteration


def test_n_updates_counts_gradient_steps_as_sac():
    """`_n_updates` (train/n_updates) counts gradient_steps units as SAC's; inner steps are counted apart (#15)."""
    kwargs = {**SMALL, "train_freq": 4, "gradient_steps": 3}
    sac = SAC("MlpPolicy", "Pendulum-v1", **kwargs).learn(60)
    model = MOORL("MlpPolicy", "Pendulum-v1", inner_steps=2, **kwargs).learn(60)
    assert model._n_updates == sac._n_updates == 30  # 10 rollouts past learning_starts, 3 gradient steps each
    assert model.logger.name_to_value["train/n_updates"] == sac.logger.name_to_value["train/n_updates"] == 30
    assert model._n_inner_updates == model.logger.name_to_value["train/n_inner_updates"] == 60


def _weights(module: th.nn.Module) -> list[th.Tensor]:
    return [param.detach().clone() for param in module.parameters()]


@pytest.mark.parametrize("algorithm", [SAC, MOORL])
def test_actor_optimizer_as_in_sac(pendulum_dataset, algorithm):
    """`model.actor.optimizer` / `model.critic.optimizer` are the optimizers that take the gradient steps (#15)."""
    kwargs = {**SMALL, "learning_rate": LinearSchedule(1e-3, 1e-4, 1.0)}
    if algorithm is MOORL:
        kwargs.update(offline_dataset=pendulum_dataset, meta_horizon=1000)  # a meta step > 0 in the train() below
    model = algorithm("MlpPolicy", "Pendulum-v1", **kwargs)
    model.learn(40)
    # inspection: the learning rate of the last train() call
    assert model.actor.optimizer.param_groups[0]["lr"] == pytest.approx(model.logger.name_to_value["train/learning_rate"])
    assert model.critic.optimizer.param_groups[0]["lr"] == pytest.approx(model.logger.name_to_value["train/learning_rate"])
    # a learning rate set by hand (the schedule's update switched off): a frozen actor, a training critic
    model._update_learning_rate = lambda optimizers: None  # type: ignore[method-assign]
    for group in model.actor.optimizer.param_groups:
        group["lr"] = 0.0
    actor, critic = _weights(model.actor), _weights(model.critic)
    model.train(gradient_steps=2, batch_size=16)
    assert all(th.equal(before, after) for before, after in zip(actor, _weights(model.actor), strict=True))
    assert any(not th.equal(before, after) for before, after in zip(critic, _weights(model.critic), strict=True))


def test_the_callers_kwargs_dicts_are_not_changed():
    """SB3 adds `use_sde`, `n_steps` and `gamma` to the dicts it keeps; a dict reused for another model stays as written."""
    policy_kwargs = dict(net_arch=[8])
    replay_buffer_kwargs = dict(handle_timeout_termination=True)
    n_step = MOORL(
        "MlpPolicy", "Pendulum-v1", n_steps=3, policy_kwargs=policy_kwargs, replay_buffer_kwargs=replay_buffer_kwargs
    )
    assert n_step.policy_kwargs["use_sde"] is False and n_step.replay_buffer_kwargs["n_steps"] == 3
    assert policy_kwargs == dict(net_arch=[8]) and replay_buffer_kwargs == dict(handle_timeout_termination=True)
    # the same dicts build a one-step model: SB3's ReplayBuffer would refuse `n_steps`
    one_step = MOORL("MlpPolicy", "Pendulum-v1", policy_kwargs=policy_kwargs, replay_buffer_kwargs=replay_buffer_kwargs)
    assert type(one_step.replay_buffer) is ReplayBuffer


def test_n_step_returns_with_dict_observations_name_the_limit():
    with pytest.raises(ValueError, match=r"n-step returns \(n_steps=3\) need Box observations.*Use n_steps=1"):
        MOORL("MultiInputPolicy", GoalEnv(), n_steps=3)
    # code written against SB3's AssertionError for the same case still catches it (issue #36)
    with pytest.raises(AssertionError, match="need Box observations"):
        MOORL("MultiInputPolicy", GoalEnv(), n_steps=3)

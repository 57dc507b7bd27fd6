"""The meta step's schedule follows the run's horizon, across chunked learn() calls and load() (issue #14)."""

import warnings

import pytest
import torch as th
from stable_baselines3.common.logger import configure

from sb3_moorl import MOORL

SMALL = dict(batch_size=8, learning_starts=10, policy_kwargs=dict(net_arch=[16]), seed=0)
N = 30


def _raise_zero_step_warning() -> None:
    """Inside ``warnings.catch_warnings()``: MOORL's zero-step warning raises; other libraries' warnings do not.

    CI installs the newest allowed dependencies, whose own warnings (deprecations, ...) are not this module's subject.
    """
    warnings.filterwarnings("error", message="MOORL's meta step size is 0", category=UserWarning)


MetaSteps = dict[int, list[tuple[int, float]]]


@pytest.fixture
def meta_steps(monkeypatch: pytest.MonkeyPatch) -> MetaSteps:
    """``(num_timesteps, meta step size)`` of every ``train()`` call, per model (``id(model)``).

    The class is patched, not the instances: an instance attribute would be pickled into the saved model.
    """
    steps: MetaSteps = {}
    train = MOORL.train

    def recording_train(self: MOORL, gradient_steps: int, batch_size: int = 256) -> None:
        train(self, gradient_steps, batch_size)
        assert self.meta_optimizer is not None
        steps.setdefault(id(self), []).append((self.num_timesteps, self.meta_optimizer.param_groups[0]["lr"]))

    monkeypatch.setattr(MOORL, "train", recording_train)
    return steps


def _model(dataset, **kwargs) -> MOORL:
    return MOORL("MlpPolicy", "Pendulum-v1", offline_dataset=dataset, **{**SMALL, **kwargs})


def test_one_learn_call_anneals_as_sb3_progress(pendulum_dataset, monkeypatch):
    """With one learn() call (the grid's cells) the schedule is SB3's progress of that call, step for step."""
    model = _model(pendulum_dataset)
    steps, expected = [], []
    train = MOORL.train

    def checking_train(self: MOORL, gradient_steps: int, batch_size: int = 256) -> None:
        expected.append((self.num_timesteps, self.meta_lr_schedule(self._current_progress_remaining)))
        train(self, gradient_steps, batch_size)
        assert self.meta_optimizer is not None
        steps.append((self.num_timesteps, self.meta_optimizer.param_groups[0]["lr"]))

    monkeypatch.setattr(MOORL, "train", checking_train)
    model.learn(N)
    assert steps == expected and len(steps) == N - 10
    assert steps[0][1] == pytest.approx(1 - 11 / N) and steps[-1] == (N, 0.0)


def test_chunked_learn_follows_one_schedule(pendulum_dataset, meta_steps):
    whole = _model(pendulum_dataset, meta_horizon=3 * N)
    whole.learn(3 * N)
    whole_steps = meta_steps[id(whole)]

    chunked = _model(pendulum_dataset, meta_horizon=3 * N)
    chunked.learn(N)
    with warnings.catch_warnings():
        _raise_zero_step_warning()  # no zero-step warning: the run is inside its horizon
        chunked.learn(N, reset_num_timesteps=False)
        chunked.learn(N, reset_num_timesteps=False)
    assert chunked.num_timesteps == 3 * N
    assert meta_steps[id(chunked)] == whole_steps
    assert whole_steps[-1] == (3 * N, 0.0) and min(step for _, step in whole_steps[:-1]) > 0.0


def test_save_load_keeps_the_schedule(pendulum_dataset, tmp_path, meta_steps):
    whole = _model(pendulum_dataset)
    whole.learn(3 * N)

    # The horizon is not stated: the first learn()'s total is, and it is saved with the model
    first = _model(pendulum_dataset)
    # a callback stops the run after N steps (SB3 then skips that step's train(), so N is missing below)
    first.learn(3 * N, callback=lambda _locals, _globals: first.num_timesteps < N)
    assert first.num_timesteps == N
    first.save(tmp_path / "half")
    loaded = MOORL.load(tmp_path / "half", env=first.get_env(), offline_dataset=pendulum_dataset)
    assert loaded.meta_step_horizon == 3 * N
    loaded.learn(2 * N, reset_num_timesteps=False)
    assert meta_steps[id(first)] + meta_steps[id(loaded)] == [(t, step) for t, step in meta_steps[id(whole)] if t != N]


def test_paper_horizon_in_a_short_run(pendulum_dataset, meta_steps):
    model = _model(pendulum_dataset, meta_horizon=10 * N)
    model.learn(N)
    steps = meta_steps[id(model)]
    # the anneal over 10 x the budget: the step stays in [0.9, 1]
    assert min(step for _, step in steps) >= 0.9 - 1e-9 and steps[0][1] < 1.0


def test_new_run_sets_a_new_horizon(pendulum_dataset):
    model = _model(pendulum_dataset)
    model.learn(N)
    assert model.meta_step_horizon == N
    model.learn(2 * N)  # reset_num_timesteps=True: a new run
    assert model.meta_step_horizon == 2 * N


def _meta_weights(model: MOORL) -> list[th.Tensor]:
    return [param.detach().clone() for param in model.policy.meta_parameters()]


def test_train_after_learn_warns_when_the_step_is_zero(pendulum_dataset):
    model = _model(pendulum_dataset)
    model.learn(N)
    before = _meta_weights(model)
    with pytest.warns(UserWarning, match="meta step size is 0"):
        model.train(gradient_steps=1, batch_size=8)
    assert all(th.equal(a, b) for a, b in zip(before, _meta_weights(model), strict=True))

    # a longer horizon: train() outside learn() takes the step of the current num_timesteps, 1 - N / (10 N)
    model.meta_horizon = 10 * N
    with warnings.catch_warnings():
        _raise_zero_step_warning()
        model.train(gradient_steps=1, batch_size=8)
    assert model.meta_optimizer is not None and model.meta_optimizer.param_groups[0]["lr"] == pytest.approx(0.9)
    assert any(not th.equal(a, b) for a, b in zip(before, _meta_weights(model), strict=True))


def test_learning_past_a_stated_horizon_warns(pendulum_dataset):
    model = _model(pendulum_dataset, meta_horizon=N)
    model.learn(N)
    with pytest.warns(UserWarning, match="meta step size is 0"):
        model.learn(N, reset_num_timesteps=False)
    assert model.meta_horizon == N and model.meta_step_horizon == N  # a stated horizon is never changed


def test_a_continuation_past_the_default_horizon_makes_the_run_longer(pendulum_dataset, meta_steps, tmp_path):
    """Issue #36: learn(N), then learn(N, reset_num_timesteps=False) anneals over 2 N instead of training at step 0."""
    model = _model(pendulum_dataset)
    model.learn(N)
    assert model.meta_step_horizon == N and meta_steps[id(model)][-1] == (N, 0.0)
    before = _meta_weights(model)
    with warnings.catch_warnings():
        _raise_zero_step_warning()  # no zero-step warning: the run is longer now
        model.learn(N, reset_num_timesteps=False)
    assert model.meta_horizon is None and model.meta_step_horizon == 2 * N
    continued = meta_steps[id(model)][N - 10 :]
    assert [t for t, _ in continued] == list(range(N + 1, 2 * N + 1))
    assert all(step == pytest.approx(1 - t / (2 * N)) for t, step in continued)
    assert any(not th.equal(a, b) for a, b in zip(before, _meta_weights(model), strict=True))
    # the new horizon is saved with the model
    model.save(tmp_path / "longer")
    assert MOORL.load(tmp_path / "longer").meta_step_horizon == 2 * N


def test_a_continuation_within_the_default_horizon_keeps_it(pendulum_dataset):
    model = _model(pendulum_dataset)
    model.learn(3 * N, callback=lambda _locals, _globals: model.num_timesteps < N)
    model.learn(N, reset_num_timesteps=False)  # ends at 2 N, inside the run's 3 N
    assert model.num_timesteps == 2 * N and model.meta_step_horizon == 3 * N


def test_a_model_saved_before_issue_36_keeps_its_horizon(pendulum_dataset, tmp_path):
    """The default horizon was saved as `_first_learn_total`: a model saved then loads with the same horizon."""
    model = _model(pendulum_dataset)
    model.learn(N)
    model._first_learn_total = model.__dict__.pop("_run_horizon")  # type: ignore[attr-defined]
    model.save(tmp_path / "old")
    loaded = MOORL.load(tmp_path / "old")
    assert loaded.meta_step_horizon == N and "_first_learn_total" not in loaded.__dict__


def test_train_before_learn_takes_a_full_step(pendulum_dataset):
    """train() before any learn() (no horizon yet) is at progress 1: meta step 1, the meta weights become the adapted."""
    model = _model(pendulum_dataset, learning_starts=0, offline_ratio=1.0)  # the online buffer is still empty
    assert model.meta_step_horizon is None and model._meta_progress_remaining() == 1.0
    model.set_logger(configure(None, []))
    before = [param.detach().clone() for param in model.policy.meta_parameters()]
    model.train(gradient_steps=1, batch_size=8)
    assert model.meta_optimizer is not None and model.meta_optimizer.param_groups[0]["lr"] == 1.0
    meta, adapted = model.policy.meta_parameters(), model.policy.inner_parameters()
    for meta_param, inner_param in zip(meta, adapted, strict=True):
        th.testing.assert_close(meta_param, inner_param)
    assert any(not th.equal(old, new) for old, new in zip(before, meta, strict=True))


def test_bad_horizon():
    with pytest.raises(ValueError, match="meta_horizon"):
        MOORL("MlpPolicy", "Pendulum-v1", meta_horizon=0)


def test_the_zero_step_warning_comes_once_per_learn_call(pendulum_dataset):
    """A continuation past a stated horizon (RL Zoo's -i) warns once, not at each of its train() calls."""
    model = _model(pendulum_dataset, meta_horizon=N)
    model.learn(N)
    for _ in range(2):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            model.learn(N, reset_num_timesteps=False)
        messages = [str(warning.message) for warning in caught if "meta step size is 0" in str(warning.message)]
        assert len(messages) == 1 and "Warned once per learn() call" in messages[0]


def test_the_zero_step_warning_names_what_still_moves(pendulum_dataset):
    """With the critic alone meta-updated, a zero step leaves the critic as it is; the actor takes the adapted weights."""
    model = _model(pendulum_dataset, meta_update_networks="critic")
    model.learn(N)
    actor, critic = model.policy.actor, model.policy.critic
    actor_before = [param.detach().clone() for param in actor.parameters()]
    critic_before = [param.detach().clone() for param in critic.parameters()]
    with pytest.warns(UserWarning, match=r"leaves the critic \(the actor still takes the adapted weights\) unchanged"):
        model.train(gradient_steps=2, batch_size=8)
    assert all(th.equal(a, b) for a, b in zip(critic_before, critic.parameters(), strict=True))
    assert any(not th.equal(a, b) for a, b in zip(actor_before, actor.parameters(), strict=True))
    with warnings.catch_warnings():
        _raise_zero_step_warning()  # said once, until the next learn() call
        model.train(gradient_steps=1, batch_size=8)

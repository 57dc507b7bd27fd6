"""Golden tests: the update rules on tiny fixed tensors against values computed by hand."""

import inspect
import math
import warnings
from typing import Any

import pytest
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution
from stable_baselines3.common.logger import configure
from stable_baselines3.common.utils import ConstantSchedule

from sb3_moorl import MOORL
from sb3_moorl.moorl.arguments import DEFAULT_OFFLINE_RATIO, DEFAULT_SAMPLING_MODE
from sb3_moorl.moorl.updates import copy_parameters, reptile_update, soft_bellman_target, soft_update, squashed_gaussian_sample
from sb3_moorl.zoo.hyperparams import constructor_hyperparams


def _meta_and_adapted() -> tuple[list[th.nn.Parameter], list[th.Tensor]]:
    meta = [th.nn.Parameter(th.tensor([1.0, 2.0]))]
    adapted = [th.tensor([0.5, 3.0])]
    return meta, adapted


def test_reptile_sgd_is_interpolation():
    meta, adapted = _meta_and_adapted()
    optimizer = th.optim.SGD(meta, lr=0.25)
    reptile_update(meta, adapted, optimizer)
    # pseudo-gradient meta - adapted = [0.5, -1.0]; meta - 0.25 * g = [0.875, 2.25]
    assert meta[0].detach().tolist() == pytest.approx([0.875, 2.25])
    assert meta[0].grad.tolist() == pytest.approx([0.5, -1.0])
    assert adapted[0].tolist() == [0.5, 3.0]  # the adapted weights are only read


def test_reptile_adam_two_steps():
    meta, adapted = _meta_and_adapted()
    optimizer = th.optim.Adam(meta, lr=0.1, betas=(0.9, 0.999), eps=1e-8)
    reptile_update(meta, adapted, optimizer)
    # first Adam step: m_hat = g, v_hat = g^2, so the step is lr * sign(g) = 0.1 * [1, -1]
    assert meta[0].detach().tolist() == pytest.approx([0.9, 2.1], abs=1e-7)
    # second step, g2 = [0.9, 2.1] - [1.0, 2.1] = [-0.1, 0]
    # m = 0.9 * 0.1 * g1 + 0.1 * g2 = [0.035, -0.09];  v = 0.999 * 0.001 * g1^2 + 0.001 * g2^2 = [0.00025975, 0.000999]
    # m_hat = m / 0.19, v_hat = v / 0.001999, step = 0.1 * m_hat / (sqrt(v_hat) + 1e-8)
    reptile_update(meta, [th.tensor([1.0, 2.1])], optimizer)
    step = [0.1 * (0.035 / 0.19) / (0.00025975 / 0.001999) ** 0.5, 0.1 * (-0.09 / 0.19) / (0.000999 / 0.001999) ** 0.5]
    assert step == pytest.approx([0.0511028, -0.0670055], abs=1e-6)
    assert meta[0].detach().tolist() == pytest.approx([0.9 - step[0], 2.1 - step[1]], abs=1e-6)


def test_soft_update_and_copy():
    target = [th.tensor([0.0, 10.0])]
    soft_update(target, [th.tensor([1.0, 20.0])], tau=0.1)
    assert target[0].tolist() == pytest.approx([0.1, 11.0])
    copy_parameters(target, [th.tensor([3.0, 4.0])])
    assert target[0].tolist() == [3.0, 4.0]


@pytest.mark.parametrize(
    "clipped_double_q, entropy_backup, expected_first",
    [
        (True, True, 1 + 0.9 * (3 + 0.5)),  # min(3, 5) - 0.5 * (-1)
        (True, False, 1 + 0.9 * 3),
        (False, True, 1 + 0.9 * (4 + 0.5)),  # mean(3, 5) - 0.5 * (-1)
        (False, False, 1 + 0.9 * 4),
    ],
)
def test_soft_bellman_target(clipped_double_q, entropy_backup, expected_first):
    target = soft_bellman_target(
        rewards=th.tensor([[1.0], [2.0]]),
        dones=th.tensor([[0.0], [1.0]]),
        discounts=0.9,
        next_q_values=th.tensor([[3.0, 5.0], [4.0, 1.0]]),
        next_log_prob=th.tensor([[-1.0], [2.0]]),
        ent_coef=0.5,
        clipped_double_q=clipped_double_q,
        entropy_backup=entropy_backup,
    )
    # the second transition is terminal: its target is its reward
    assert target.squeeze(1).tolist() == pytest.approx([expected_first, 2.0])


def test_squashed_gaussian_matches_sb3():
    mean = th.tensor([[0.1, -0.5], [1.5, 0.0]])
    log_std = th.tensor([[-1.0, 0.2], [-3.0, 0.5]])
    th.manual_seed(0)
    action, log_prob = squashed_gaussian_sample(mean, log_std)
    th.manual_seed(0)
    noise = th.randn_like(mean)
    gaussian = mean + log_std.exp() * noise
    assert th.allclose(action, th.tanh(gaussian))
    distribution = SquashedDiagGaussianDistribution(2).proba_distribution(mean, log_std)
    th.testing.assert_close(log_prob, distribution.log_prob(action, gaussian), rtol=1e-5, atol=1e-5)
    # by hand, first row: sum of N(u; mean, std) log-densities minus the tanh correction
    std = log_std[0].exp()
    by_hand = sum(
        -0.5 * ((gaussian[0, i] - mean[0, i]) / std[i]) ** 2
        - th.log(std[i])
        - 0.5 * math.log(2 * math.pi)
        - th.log(1 - th.tanh(gaussian[0, i]) ** 2 + 1e-6)
        for i in range(2)
    )
    assert log_prob[0].item() == pytest.approx(by_hand.item(), abs=1e-5)


def _meta_inner(model: MOORL) -> tuple[list[th.Tensor], list[th.Tensor]]:
    return [p.detach().clone() for p in model.policy.meta_parameters()], [
        p.detach().clone() for p in model.policy.inner_parameters()
    ]


@pytest.mark.parametrize("meta_lr", [0.0, 0.3, 1.0])
def test_meta_iteration_interpolates(pendulum_dataset, meta_lr):
    """One train() call: meta_new = meta_old + eps * (adapted - meta_old), for actor and critic."""
    model = MOORL(
        "MlpPolicy", "Pendulum-v1", pendulum_dataset, batch_size=8, learning_starts=0, meta_learning_rate=meta_lr, seed=0
    )
    model.learn(10)  # fills the online buffer; learning happened, now take one meta-iteration by hand
    meta_before, _ = _meta_inner(model)
    model.train(gradient_steps=1, batch_size=8)
    meta_after, adapted = _meta_inner(model)
    for before, after, inner in zip(meta_before, meta_after, adapted, strict=True):
        th.testing.assert_close(after, before + meta_lr * (inner - before), rtol=1e-5, atol=1e-6)
    # the inner weights did move away from the meta weights: the comparison is not trivial
    assert any(not th.allclose(inner, before) for before, inner in zip(meta_before, adapted, strict=True))


@pytest.mark.parametrize(("antmaze_options", "n_steps"), [(False, 1), (True, 1), (False, 3)])
def test_without_meta_update_the_inner_steps_are_sb3_sac_steps(antmaze_options, n_steps, monkeypatch):
    """
    The baselines' mechanism (``meta_update=False``, as the benchmark's ``sac`` and ``symmetric``): one train()
    call's K = 4 inner steps are SB3 SAC's 4 gradient steps on the same batches and noise, for the actor, the
    critics, their targets and the temperature; with n-step returns, on the discounts of SB3's NStepReplayBuffer.
    SAC has no AntMaze options (no clipped double Q, no entropy backup): with them, each target is built with both
    off, and the critics end elsewhere than SAC's.
    """
    clipped_double_q = entropy_backup = not antmaze_options
    target_options: list[tuple[bool, bool]] = []

    def recorded_target(*args: Any, **kwargs: Any) -> th.Tensor:
        target_options.append((kwargs["clipped_double_q"], kwargs["entropy_backup"]))
        return soft_bellman_target(*args, **kwargs)

    monkeypatch.setattr("sb3_moorl.moorl.moorl.soft_bellman_target", recorded_target)
    common = dict(
        batch_size=16, learning_starts=1_000, buffer_size=500, n_steps=n_steps, policy_kwargs=dict(net_arch=[16]), seed=0
    )
    sac = SAC("MlpPolicy", "Pendulum-v1", target_entropy=-1.0, **common)  # type: ignore[arg-type]
    sac.learn(100)  # collection only (learning_starts): the online data both models train on
    model = MOORL(
        "MlpPolicy",
        "Pendulum-v1",
        meta_update=False,
        inner_steps=4,
        target_entropy=-1.0,  # SAC's -dim(A); MOORL's "auto" is the paper's -dim(A) / 2
        clipped_double_q=clipped_double_q,
        entropy_backup=entropy_backup,
        **common,  # type: ignore[arg-type]
    )
    for meta, inner, source in (
        (model.policy.actor, model.policy.inner_actor, sac.policy.actor),
        (model.policy.critic, model.policy.inner_critic, sac.policy.critic),
    ):
        meta.load_state_dict(source.state_dict())
        inner.load_state_dict(source.state_dict())
    with th.no_grad():  # a target unlike the critic, so that a step bootstrapping from the critic would show
        for param in sac.policy.critic_target.parameters():
            param.add_(0.1 * th.randn_like(param))
    model.policy.critic_target.load_state_dict(sac.policy.critic_target.state_dict())
    model.set_logger(configure(None, []))
    model.replay_buffer = sac.replay_buffer  # the online data it trains on (train() refuses an empty buffer)
    batches = [sac.replay_buffer.sample(16) for _ in range(4)]
    # n-step batches: discounts gamma^m; here some m < 3 (returns cut at the buffer's last written step), so the
    # discounts are not one constant that a step could take from gamma
    assert (batches[0].discounts is None) == (n_steps == 1)
    if n_steps > 1:
        assert len(th.cat([batch.discounts for batch in batches]).unique()) > 1  # type: ignore[misc]
    sac_batches = iter(batches)
    sac.replay_buffer.sample = lambda *args, **kwargs: next(sac_batches)  # type: ignore[method-assign]
    model._sample_batches = lambda n_batches, batch_size, offline: batches  # type: ignore[method-assign]
    th.manual_seed(1)
    sac.train(gradient_steps=4, batch_size=16)
    th.manual_seed(1)
    model.train(gradient_steps=1, batch_size=16)

    def close(ours: th.nn.Module, theirs: th.nn.Module) -> bool:
        pairs = zip(ours.state_dict().values(), theirs.state_dict().values(), strict=True)
        return all(th.allclose(a, b, rtol=1e-4, atol=1e-6) for a, b in pairs)

    assert target_options == [(clipped_double_q, entropy_backup)] * 4
    assert close(model.policy.critic, sac.policy.critic) == (not antmaze_options)
    if not antmaze_options:
        assert close(model.policy.actor, sac.policy.actor)
        assert close(model.policy.critic_target, sac.policy.critic_target)
        assert model.log_ent_coef is not None and sac.log_ent_coef is not None
        th.testing.assert_close(model.log_ent_coef, sac.log_ent_coef, rtol=1e-4, atol=1e-7)
        # the steps moved the weights: the comparison is not between two untouched copies
        assert not th.allclose(model.log_ent_coef, th.zeros(1))


def test_sac_arguments_keep_their_names_and_defaults():
    """Every SAC argument, with SAC's default value (``target_entropy="auto"`` means the paper's ``-dim(A) / 2`` here,
    test_entropy_defaults_are_the_papers); by keyword, since ``offline_dataset`` is the third positional argument."""
    sac = inspect.signature(SAC.__init__).parameters
    moorl = inspect.signature(MOORL.__init__).parameters
    assert {name: moorl[name].default for name in sac} == {name: sac[name].default for name in sac}
    assert list(moorl)[:4] == ["self", "policy", "env", "offline_dataset"]
    assert (moorl["sampling_mode"].default, moorl["offline_ratio"].default) == (DEFAULT_SAMPLING_MODE, DEFAULT_OFFLINE_RATIO)


def test_entropy_defaults_are_the_papers():
    """Target entropy 'auto' is the paper's -dim(A) / 2 (SAC: -dim(A)); the temperature starts at 1.0, or as set."""
    model = MOORL("MlpPolicy", "MountainCarContinuous-v0", buffer_size=10, policy_kwargs=dict(net_arch=[8]))
    assert model.target_entropy == -0.5
    assert model.log_ent_coef is not None and model.log_ent_coef.exp().item() == pytest.approx(1.0)
    model = MOORL("MlpPolicy", "MountainCarContinuous-v0", ent_coef="auto_0.1", buffer_size=10)
    assert model.log_ent_coef is not None and model.log_ent_coef.exp().item() == pytest.approx(0.1)
    fixed = MOORL("MlpPolicy", "MountainCarContinuous-v0", ent_coef=0.2, buffer_size=10)
    assert fixed.log_ent_coef is None and fixed.ent_coef_optimizer is None


def test_no_meta_update_copies_adapted(pendulum_dataset):
    model = MOORL("MlpPolicy", "Pendulum-v1", pendulum_dataset, batch_size=8, learning_starts=0, meta_update=False, seed=0)
    model.learn(10)
    meta_before, _ = _meta_inner(model)
    model.train(gradient_steps=2, batch_size=8)
    meta, inner = _meta_inner(model)
    for m, i in zip(meta, inner, strict=True):
        assert th.equal(m, i)
    # the meta weights did take the adapted ones: they moved
    assert any(not th.equal(before, after) for before, after in zip(meta_before, meta, strict=True))


def test_inner_steps_count_and_meta_lr_schedule(pendulum_dataset):
    model = MOORL("MlpPolicy", "Pendulum-v1", pendulum_dataset, batch_size=8, learning_starts=0, inner_steps=3, seed=0)
    model.learn(20)
    # SB3's meaning: one update per gradient step (a meta-iteration); the K inner SAC steps are counted apart (#15)
    assert model._n_updates == 20
    assert model._n_inner_updates == 60
    logged = model.logger.name_to_value
    assert logged["train/n_updates"] == 20 and logged["train/n_inner_updates"] == 60
    # Reptile's annealing: 1 at the start, 0 at the end of training
    assert model.meta_lr_schedule(1.0) == 1.0 and model.meta_lr_schedule(0.0) == 0.0
    model = MOORL("MlpPolicy", "Pendulum-v1", meta_learning_rate=ConstantSchedule(0.5), learning_starts=0)
    assert model.meta_lr_schedule(0.1) == 0.5


@pytest.mark.parametrize("networks", ["critic", "actor"])
def test_meta_update_of_one_network(pendulum_dataset, networks):
    """Issue #18: the Reptile step moves one network; the other takes the adapted weights."""
    model = MOORL(
        "MlpPolicy",
        "Pendulum-v1",
        pendulum_dataset,
        batch_size=8,
        learning_starts=0,
        meta_learning_rate=0.3,
        meta_update_networks=networks,
        seed=0,
    )
    model.learn(10)
    policy = model.policy
    other = "actor" if networks == "critic" else "critic"
    meta_before = [p.detach().clone() for p in policy.meta_parameters(networks)]
    model.train(gradient_steps=1, batch_size=8)
    for before, after, inner in zip(
        meta_before, policy.meta_parameters(networks), policy.inner_parameters(networks), strict=True
    ):
        th.testing.assert_close(after, before + 0.3 * (inner - before), rtol=1e-5, atol=1e-6)
    for meta, inner in zip(policy.meta_parameters(other), policy.inner_parameters(other), strict=True):
        assert th.equal(meta, inner)
    # the two sets split the parameters, and the meta optimizer holds only the interpolated ones
    assert len(policy.meta_parameters(networks)) + len(policy.meta_parameters(other)) == len(policy.meta_parameters())
    assert model.meta_optimizer is not None
    assert {id(p) for p in model.meta_optimizer.param_groups[0]["params"]} == {id(p) for p in policy.meta_parameters(networks)}


def test_meta_update_networks_with_shared_features_extractor():
    model = MOORL("MlpPolicy", "Pendulum-v1", meta_update_networks="critic", policy_kwargs=dict(share_features_extractor=True))
    extractor = {id(p) for p in model.actor.features_extractor.parameters()}
    # the shared features extractor is trained by the actor loss: it goes with the actor
    assert not extractor & {id(p) for p in model.policy.meta_parameters("critic")}
    with pytest.raises(ValueError, match="meta_update_networks"):
        MOORL("MlpPolicy", "Pendulum-v1", meta_update_networks="both")  # type: ignore[arg-type]


def test_ent_coef_learning_rate(pendulum_dataset):
    model = MOORL(
        "MlpPolicy", "Pendulum-v1", pendulum_dataset, learning_rate=6e-4, ent_coef_learning_rate=3e-4, learning_starts=0
    )
    model.learn(5)
    assert model.ent_coef_optimizer is not None
    assert model.ent_coef_optimizer.param_groups[0]["lr"] == 3e-4
    assert model.actor.optimizer.param_groups[0]["lr"] == 6e-4 == model.critic.optimizer.param_groups[0]["lr"]
    # None: the temperature follows learning_rate, as in SAC
    model = MOORL("MlpPolicy", "Pendulum-v1", pendulum_dataset, learning_rate=6e-4, learning_starts=0)
    model.learn(5)
    assert model.ent_coef_optimizer is not None and model.ent_coef_optimizer.param_groups[0]["lr"] == 6e-4


def test_annealed_inner_learning_rate_with_constant_temperature(pendulum_dataset):
    """
    The benchmark's ``symmetric-lr-anneal`` control (issue #18): actor and critic follow ``learning_rate: lin_3e-4``
    over the ``learn()`` call, as in SAC, while the temperature keeps its own constant rate.
    """
    options = constructor_hyperparams(
        dict(meta_update=False, sampling_mode="symmetric", learning_rate="lin_3e-4", ent_coef_learning_rate=3e-4)
    )
    model = MOORL("MlpPolicy", "Pendulum-v1", pendulum_dataset, learning_starts=0, batch_size=8, **options)
    rates = []

    class RecordRates(BaseCallback):
        def _on_step(self) -> bool:
            rates.append((model.inner_actor.optimizer.param_groups[0]["lr"], model.ent_coef_optimizer.param_groups[0]["lr"]))
            return True

    model.learn(8, callback=RecordRates())
    actor_rates, temperature_rates = zip(*rates[1:], strict=True)
    # train() after step n of 8 sets 3e-4 * (1 - n / 8); the callback of step n + 1 sees it
    assert actor_rates == pytest.approx([3e-4 * (1 - n / 8) for n in range(1, 8)])
    assert model.inner_critic.optimizer.param_groups[0]["lr"] == pytest.approx(0.0, abs=1e-12)
    assert set(temperature_rates) == {3e-4}


@pytest.mark.parametrize("beta1", [0.9, 0.0])
def test_inner_adam_state_crosses_meta_iterations(pendulum_dataset, beta1):
    """
    The inner Adam state is never reset with the weights: its step count runs over every inner step of the run. With
    SB3's beta1 = 0.9 the first moment mixes earlier iterations' gradients in; with Reptile's beta1 = 0
    (``moorl-inner-beta1-0`` in the benchmark) it is the last inner step's gradient alone.
    """
    policy_kwargs = dict(net_arch=[16], optimizer_kwargs=dict(betas=(beta1, 0.999)))
    model = MOORL(
        "MlpPolicy", "Pendulum-v1", pendulum_dataset, batch_size=8, learning_starts=0, policy_kwargs=policy_kwargs, seed=0
    )
    model.learn(5)
    for optimizer in (model.inner_actor.optimizer, model.inner_critic.optimizer):
        assert optimizer.param_groups[0]["betas"] == (beta1, 0.999)
    critic_optimizer = model.inner_critic.optimizer
    parameters = [p for group in critic_optimizer.param_groups for p in group["params"]]
    assert all(int(critic_optimizer.state[p]["step"]) == model._n_inner_updates == 5 * 4 for p in parameters)
    # the critic's gradient of the last inner step is still on its parameters (the actor's loss leaves it alone)
    momentum_is_last_gradient = all(th.allclose(critic_optimizer.state[p]["exp_avg"], p.grad) for p in parameters)
    assert momentum_is_last_gradient == (beta1 == 0.0)


def test_fast_optimizer_kwargs_leave_the_users_choice():
    """The fastest Adam / SGD implementation unless the user picked one: torch refuses fused and foreach together."""
    from sb3_moorl.moorl.policies import fast_optimizer_kwargs

    fused_cpu = tuple(int(part) for part in th.__version__.split(".")[:2]) >= (2, 4)
    assert fast_optimizer_kwargs("cpu") == ({"fused": True} if fused_cpu else {"foreach": True})
    assert fast_optimizer_kwargs("cpu", th.optim.SGD) == {"foreach": True}
    assert fast_optimizer_kwargs("cpu", th.optim.RMSprop, {"alpha": 0.9}) == {"alpha": 0.9}
    assert fast_optimizer_kwargs("cpu", th.optim.Adam, {"foreach": True, "eps": 1e-5}) == {"foreach": True, "eps": 1e-5}
    assert fast_optimizer_kwargs("cpu", th.optim.SGD, {"fused": False}) == {"fused": False}
    assert fast_optimizer_kwargs("cpu", th.optim.SGD, {"momentum": 0.9}) == {"foreach": True, "momentum": 0.9}


@pytest.mark.parametrize(
    "meta_optimizer_class, meta_optimizer_kwargs",
    [(th.optim.Adam, {"foreach": True}), (th.optim.SGD, {"foreach": False, "momentum": 0.5})],
)
def test_meta_optimizer_takes_the_users_flags(pendulum_dataset, meta_optimizer_class, meta_optimizer_kwargs):
    model = MOORL(
        "MlpPolicy",
        "Pendulum-v1",
        pendulum_dataset,
        meta_optimizer_class=meta_optimizer_class,
        meta_optimizer_kwargs=meta_optimizer_kwargs,
        seed=0,
    )
    assert model.meta_optimizer is not None
    group = model.meta_optimizer.param_groups[0]
    assert all(group[key] == value for key, value in meta_optimizer_kwargs.items())


def test_meta_optimizer_lr_is_refused(pendulum_dataset):
    with pytest.raises(ValueError, match="meta_learning_rate"):
        MOORL("MlpPolicy", "Pendulum-v1", pendulum_dataset, meta_optimizer_kwargs={"lr": 0.1})


@pytest.mark.parametrize(
    "options, message",
    [
        ({"meta_optimizer_class": "torch.optim.Adam"}, r"meta_optimizer_class must be a torch optimizer class, e\.g\. th"),
        ({"meta_optimizer_class": th.nn.Linear}, r"meta_optimizer_class must be a torch optimizer class"),
        ({"meta_learning_rate": "lin_1.0"}, r"meta_learning_rate must be a number or a schedule .* LinearSchedule"),
    ],
)
def test_the_yaml_string_forms_are_refused_in_python(options, message):
    """RL Zoo's YAML turns these strings into objects (test_zoo.py::test_constructor_hyperparams); Python takes objects."""
    with pytest.raises(TypeError, match=message):
        MOORL("MlpPolicy", "Pendulum-v1", **options)


def test_arguments_the_others_make_ineffective_are_warned_of(pendulum_dataset):
    with pytest.warns(UserWarning, match=r"ent_coef_learning_rate=0.001 has no effect with a fixed ent_coef=0.1"):
        MOORL("MlpPolicy", "Pendulum-v1", pendulum_dataset, ent_coef=0.1, ent_coef_learning_rate=1e-3)
    with pytest.warns(UserWarning, match=r"sampling_mode='symmetric' and offline_ratio=0.5 have no effect while the model"):
        MOORL("MlpPolicy", "Pendulum-v1", meta_update=False, sampling_mode="symmetric")  # the dataset forgotten
    with pytest.warns(UserWarning, match=r"offline_ratio=0.25 have no effect"):
        MOORL("MlpPolicy", "Pendulum-v1", offline_ratio=0.25)
    with warnings.catch_warnings():
        # The same settings where they take effect, and the defaults: no such warning (only ours are errors: a
        # dependency's own warnings must not fail the test)
        warnings.filterwarnings("error", message=r".* ha(s|ve) no effect")
        MOORL("MlpPolicy", "Pendulum-v1", pendulum_dataset, ent_coef="auto_0.1", ent_coef_learning_rate=1e-3)
        MOORL("MlpPolicy", "Pendulum-v1", pendulum_dataset, sampling_mode="symmetric", offline_ratio=0.25)
        MOORL("MlpPolicy", "Pendulum-v1", meta_update=False)


@pytest.mark.parametrize("target_update_source", ["inner", "meta"])
def test_target_critic_tracks_its_source(pendulum_dataset, target_update_source):
    """
    With tau = 1 the target critic is its source after an update: the adapted inner critic ("inner", after each
    inner step) or the meta critic after the meta-update ("meta"). The interval counts inner steps for "inner"
    and meta-iterations for "meta": K = 4, 3 iterations, interval 2 gives 6 updates and 1.
    """
    model = MOORL(
        "MlpPolicy",
        "Pendulum-v1",
        pendulum_dataset,
        batch_size=8,
        learning_starts=100,  # learn(10) below only collects: the counters start at 0
        meta_learning_rate=0.5,  # meta and adapted critics differ after the meta-update
        tau=1.0,
        target_update_source=target_update_source,
        target_update_interval=2,
        policy_kwargs=dict(net_arch=[16]),
        seed=0,
    )
    model.learn(10)
    assert model._n_updates == model._n_inner_updates == 0
    calls = []
    update_target = model._update_target

    def counted_update() -> None:
        calls.append(1)
        update_target()

    model._update_target = counted_update  # type: ignore[method-assign]
    model.train(gradient_steps=3, batch_size=8)
    assert len(calls) == (6 if target_update_source == "inner" else 1)
    target = list(model.critic_target.parameters())
    source = model.inner_critic if target_update_source == "inner" else model.critic
    other = model.critic if target_update_source == "inner" else model.inner_critic
    if target_update_source == "meta":
        # its last update came after iteration 2; iteration 4 updates it from the meta critic as it now is
        model.train(gradient_steps=1, batch_size=8)
        assert len(calls) == 2
    for ours, theirs in zip(target, source.parameters(), strict=True):
        th.testing.assert_close(ours, theirs)
    assert any(not th.allclose(ours, theirs) for ours, theirs in zip(target, other.parameters(), strict=True))

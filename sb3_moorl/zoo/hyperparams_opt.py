"""Optuna sampler of MOORL's hyperparameters, in RL Zoo's format (``HYPERPARAMS_SAMPLER["moorl"]``)."""

from typing import Any

import optuna
from stable_baselines3.common.utils import LinearSchedule

# Reptile's interpolation fraction at the start of its anneal, for the default SGD meta-optimizer
META_LR_START_RANGE = (0.05, 1.0)
# Same names and sizes as RL Zoo's off-policy samplers; "medium" is the paper's 2 x 256
NET_ARCHS: dict[str, list[int]] = {
    "small": [64, 64],
    "medium": [256, 256],
    "big": [400, 300],
}


def convert_moorl_params(sampled_params: dict[str, Any]) -> dict[str, Any]:
    """
    Turn the values Optuna samples (and stores in the study) into MOORL's constructor arguments.
    RL Zoo calls it when loading a trial's hyperparameters (``--storage ... --study-name ... --trial-id N``).

    :param sampled_params: A trial's parameters, as named in ``sample_moorl_params``
    :return: The hyperparameters
    """
    hyperparams = dict(sampled_params)
    if "one_minus_gamma" in hyperparams:
        hyperparams["gamma"] = 1 - hyperparams.pop("one_minus_gamma")
    if "batch_size_pow" in hyperparams:
        hyperparams["batch_size"] = 2 ** hyperparams.pop("batch_size_pow")
    if "meta_lr_start" in hyperparams:
        # Reptile's schedule, from the sampled value down to 0 over training (the default starts at 1)
        hyperparams["meta_learning_rate"] = LinearSchedule(hyperparams.pop("meta_lr_start"), 0.0, 1.0)
    if "net_arch" in hyperparams:
        hyperparams["policy_kwargs"] = {"net_arch": NET_ARCHS[hyperparams.pop("net_arch")]}
    return hyperparams


def sample_moorl_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """
    Sampler for MOORL hyperparameters, around the paper's values (K = 4, lr 3e-4, batch 256, tau 0.005, gamma 0.99,
    2 x 256 networks). The meta step size is the start of Reptile's linear anneal to 0, for the default SGD meta
    optimizer (Reptile's interpolation, a fraction in (0, 1]); the sampler does not tune the Adam form.

    :param trial: The Optuna trial
    :param n_actions: Dimension of the action space (unused)
    :param n_envs: Number of environments (unused)
    :param additional_args: RL Zoo's extra arguments (unused: HER's settings are not sampled; a ``HerReplayBuffer``
        online buffer keeps the entry's ``replay_buffer_kwargs``)
    :return: The sampled hyperparameters, as MOORL's constructor arguments
    """
    inner_steps = trial.suggest_int("inner_steps", 1, 8)
    learning_rate = trial.suggest_float("learning_rate", 1e-5, 2e-3, log=True)
    meta_lr_start = trial.suggest_float("meta_lr_start", *META_LR_START_RANGE)
    # From 2**5 = 32 to 2**9 = 512: each meta-iteration costs K batches
    batch_size_pow = trial.suggest_int("batch_size_pow", 5, 9)
    tau = trial.suggest_float("tau", 0.001, 0.05, log=True)
    one_minus_gamma = trial.suggest_float("one_minus_gamma", 0.001, 0.03, log=True)
    offline_ratio = trial.suggest_float("offline_ratio", 0.1, 0.9)
    net_arch = trial.suggest_categorical("net_arch", list(NET_ARCHS))

    # Set after the last suggestion: a running trial with these attributes has all its parameters
    # (tests/test_distributed.py waits for them before it kills a worker)
    trial.set_user_attr("gamma", 1 - one_minus_gamma)
    trial.set_user_attr("batch_size", 2**batch_size_pow)

    return convert_moorl_params(
        {
            "inner_steps": inner_steps,
            "learning_rate": learning_rate,
            "meta_lr_start": meta_lr_start,
            "batch_size_pow": batch_size_pow,
            "tau": tau,
            "one_minus_gamma": one_minus_gamma,
            "offline_ratio": offline_ratio,
            "net_arch": net_arch,
        }
    )

"""
The RL Zoo (and SB3) internals that ``sb3_moorl.zoo`` replaces or relies on are where it expects them (issue #15).

``setup.cfg`` bounds rl_zoo3 to the versions these tests ran against; when a new release moves one of these,
this test names what moved and which part of sb3_moorl needs updating, instead of a failure deep in a run.
"""

import inspect

import optuna
import pytest
import rl_zoo3
import rl_zoo3.enjoy
import rl_zoo3.exp_manager
import rl_zoo3.train
from rl_zoo3.exp_manager import ExperimentManager
from stable_baselines3.common.callbacks import EvalCallback


def _source(function: object) -> str:
    return inspect.getsource(function)  # type: ignore[arg-type]


# (what, who relies on it, check)
INTERNALS = [
    (
        "rl_zoo3.train.ExperimentManager, looked up at call time",
        "zoo/train.py patches it",
        lambda: rl_zoo3.train.ExperimentManager,
    ),
    (
        "rl_zoo3.train.train() parses sys.argv",
        "zoo/train.py sets sys.argv",
        lambda: "parse_args()" in _source(rl_zoo3.train.train),
    ),
    (
        "rl_zoo3.train.train() builds ExperimentManager(args, algo, env_id, ...)",
        "zoo/train.py's make_manager",
        lambda: "ExperimentManager(\n        args,\n        args.algo,\n        env_id," in _source(rl_zoo3.train.train),
    ),
    (
        "ExperimentManager.__init__ sets log_path, save_path, params_path, tensorboard_log, uuid_str",
        "zoo/experiment.py renames the run folders",
        lambda: all(
            name in _source(ExperimentManager.__init__)
            for name in ("self.log_path", "self.save_path", "self.params_path", "self.tensorboard_log", "uuid_str")
        ),
    ),
    (
        "ExperimentManager._eval_env_kwargs_args / eval_env_kwargs / env_kwargs",
        "zoo/experiment.py's _preprocess_hyperparams",
        lambda: all(
            name in _source(ExperimentManager.__init__)
            for name in ("self._eval_env_kwargs_args", "self.eval_env_kwargs", "self.env_kwargs")
        ),
    ),
    (
        "ExperimentManager._preprocess_hyperparams returns (hyperparams, env_wrapper, callbacks, vec_env_wrapper)",
        "zoo/experiment.py overrides it",
        lambda: (
            "return hyperparams, env_wrapper, callbacks, vec_env_wrapper" in _source(ExperimentManager._preprocess_hyperparams)
        ),
    ),
    (
        "ExperimentManager.create_callbacks adds an EvalCallback when eval_freq > 0",
        "zoo/experiment.py replaces that evaluation",
        lambda: "self.eval_freq > 0" in _source(ExperimentManager.create_callbacks),
    ),
    (
        "ExperimentManager.hyperparameters_optimization calls optuna.create_study(storage=storage, ...)",
        "zoo/experiment.py hands it the database storage (zoo/distributed.py)",
        lambda: (
            "optuna.create_study(" in _source(ExperimentManager.hyperparameters_optimization)
            and "storage=storage" in _source(ExperimentManager.hyperparameters_optimization)
            and rl_zoo3.exp_manager.optuna is optuna
        ),
    ),
    (
        "ExperimentManager.objective(trial)",
        "zoo/experiment.py records the trial's worker",
        lambda: list(inspect.signature(ExperimentManager.objective).parameters) == ["self", "trial"],
    ),
    (
        "rl_zoo3.enjoy.EnvironmentName, get_model_path, create_test_env, looked up at call time",
        "zoo/enjoy.py patches them",
        lambda: all(
            name in _source(rl_zoo3.enjoy.enjoy) and hasattr(rl_zoo3.enjoy, name)
            for name in ("EnvironmentName", "get_model_path", "create_test_env")
        ),
    ),
    (
        "rl_zoo3.enjoy loads the model with ALGOS[algo].load(...), ALGOS looked up at call time",
        "zoo/enjoy.py patches ALGOS to load MOORL with a one-row replay buffer",
        lambda: "ALGOS[algo].load(" in _source(rl_zoo3.enjoy.enjoy) and hasattr(rl_zoo3.enjoy, "ALGOS"),
    ),
    (
        "EvalCallback records its results, then calls self.logger.dump(self.num_timesteps)",
        "callbacks.py's NormalizedScoreEvalCallback adds its score before that dump",
        lambda: "self.logger.dump(self.num_timesteps)" in _source(EvalCallback._on_step),
    ),
]


@pytest.mark.parametrize(("what", "user", "check"), INTERNALS, ids=[what for what, _, _ in INTERNALS])
def test_internal_is_where_sb3_moorl_expects_it(what, user, check):
    try:
        found = check()
    except (AttributeError, OSError, TypeError) as error:
        found, reason = False, f" ({error!r})"
    else:
        reason = ""
    assert found, (
        f"rl_zoo3 {rl_zoo3.__version__}: expected {what}{reason}; {user}. Update sb3_moorl.zoo for this release, "
        "or install a tested one (setup.cfg bounds rl_zoo3)."
    )

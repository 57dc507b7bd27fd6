"""RL Zoo's ExperimentManager for MOORL: runs named by (environment, dataset), normalised-score evaluation."""

import os
import warnings
from typing import Any, cast

import optuna
import torch as th
import yaml
from huggingface_sb3 import EnvironmentName
from rl_zoo3.callbacks import SaveVecNormalizeCallback
from rl_zoo3.exp_manager import ExperimentManager
from rl_zoo3.utils import get_latest_run_id
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.vec_env import VecEnv

from sb3_moorl.datasets.sb3_models import read_model_data
from sb3_moorl.moorl.arguments import target_entropy_of
from sb3_moorl.zoo.distributed import (
    DEFAULT_HEARTBEAT_INTERVAL,
    create_storage,
    create_study_safely,
    is_rdb_url,
    worker_name,
)
from sb3_moorl.zoo.hyperparams import DatasetInfo, constructor_hyperparams
from sb3_moorl.zoo.hyperparams_opt import META_LR_START_RANGE
from sb3_moorl.zoo.utils import patched

RUN_SEPARATOR = "__"


def dataset_slug(dataset_id: str) -> str:
    """
    :param dataset_id: A Minari dataset id, e.g. ``mujoco/hopper/medium-v0``
    :return: The id as one path component, e.g. ``mujoco-hopper-medium-v0``
    """
    return dataset_id.strip("/").replace("/", "-")


class RunName(EnvironmentName):
    """
    The name of an experiment's runs: ``<env>__<dataset>`` (e.g. ``Hopper-v5__mujoco-hopper-medium-v0``), or the
    environment's name alone without a dataset. RL Zoo names its log folders (``logs/moorl/<name>_<run id>/``),
    saved model (``<name>.zip``), config folder and TensorBoard folder after its ``EnvironmentName``; this one
    encodes the dataset too, so that runs on the datasets of one environment do not collide, while ``gym_id``
    stays the environment id that RL Zoo builds environments and looks up hyperparameters with.

    :param env_id: The environment id
    :param dataset_id: The offline dataset id, or None
    """

    dataset_id: str | None

    def __new__(cls, env_id: str, dataset_id: str | None = None) -> "RunName":
        name = EnvironmentName(env_id)
        if dataset_id is not None:
            name = EnvironmentName(f"{name}{RUN_SEPARATOR}{dataset_slug(dataset_id)}")
        run_name = str.__new__(cls, name)
        run_name._gym_id = env_id
        run_name.dataset_id = dataset_id
        return run_name

    def __getnewargs__(self) -> tuple[str, str | None]:  # type: ignore[override]
        return (self.gym_id, self.dataset_id)


def _saved_config(params_path: str) -> dict[str, Any]:
    """A run's ``config.yml`` (RL Zoo's dump of an OrderedDict), empty where there is none."""
    path = os.path.join(params_path, "config.yml")
    if not os.path.isfile(path):
        return {}
    with open(path) as file:
        return dict(yaml.load(file, Loader=yaml.UnsafeLoader))


class _ContinuedTraining:
    """
    A model seen through RL Zoo's ``learn()`` for ``-i``: its ``learn`` goes on from ``num_timesteps`` (SB3's
    ``reset_num_timesteps=False``), so the run keeps one schedule; every other attribute is the model's.

    :param model: the loaded agent
    """

    def __init__(self, model: BaseAlgorithm) -> None:
        self.model = model

    def learn(self, total_timesteps: int, **kwargs: Any) -> BaseAlgorithm:
        return self.model.learn(total_timesteps, reset_num_timesteps=False, **kwargs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.model, name)


class MOORLExperimentManager(ExperimentManager):
    """
    RL Zoo's ``ExperimentManager`` with, for MOORL:

    - runs named by :class:`RunName` (environment and dataset);
    - an evaluation callback that also logs ``eval/normalized_score`` (``NormalizedScoreEvalCallback``) when the
      dataset has D4RL reference scores;
    - the entry's ``env_kwargs`` used for the evaluation environment too (RL Zoo only does so for ``--env-kwargs``);
    - MOORL's own YAML strings turned into objects (``meta_learning_rate: lin_1.0``,
      ``meta_optimizer_class: torch.optim.Adam``);
    - the dataset and the user's hyperparameter file recorded in the run's ``args.yml``;
    - ``-i`` (continue a trained agent) goes on with the run: ``-n`` more steps from the saved ``num_timesteps``,
      so the meta step follows one schedule over the run (issue #14; RL Zoo restarts the step count at 0);
    - with a database ``--storage``, a study that workers started together can share (issue #17): the storage and
      the study are created before the trials, with retries, and running trials send heartbeats, so a killed
      worker's trial is marked failed and run again; each trial records its ``worker`` (``host:pid``).

    :param args: RL Zoo's parsed arguments
    :param algo: The algorithm name
    :param env_id: The environment id
    :param dataset: Metadata of the offline dataset (None: no dataset, or not stored locally)
    :param dataset_id: The offline dataset id, or None
    :param conf_file: The hyperparameter file the entry came from (recorded in ``args.yml``)
    :param heartbeat_interval: seconds between the heartbeats of a running trial (database storages only)
    :param kwargs: The other arguments of ``ExperimentManager``
    """

    def __init__(
        self,
        args: Any,
        algo: str,
        env_id: str,
        *positional: Any,
        dataset: DatasetInfo | None = None,
        dataset_id: str | None = None,
        conf_file: str | None = None,
        heartbeat_interval: int = DEFAULT_HEARTBEAT_INTERVAL,
        **kwargs: Any,
    ):
        super().__init__(args, algo, env_id, *positional, **kwargs)
        self.heartbeat_interval = heartbeat_interval
        self.dataset = dataset
        self.dataset_id = dataset_id
        # Rename the run folders (RL Zoo derives them from the environment's name alone)
        self.env_name = RunName(env_id, dataset_id)
        uuid_str = kwargs.get("uuid_str", "")
        self.save_path = os.path.join(
            self.log_path, f"{self.env_name}_{get_latest_run_id(self.log_path, self.env_name) + 1}{uuid_str}"
        )
        self.params_path = f"{self.save_path}/{self.env_name}"
        if self.tensorboard_log is not None:
            self.tensorboard_log = os.path.join(os.path.dirname(self.tensorboard_log), self.env_name)
        args.dataset = dataset_id
        if conf_file is not None:
            args.conf_file = conf_file

    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        hyperparams, saved_hyperparams = super().read_hyperparameters()
        first_run = os.path.join(os.path.dirname(self.trained_agent), self.env_name)
        if self.continue_training and "normalize" not in hyperparams and os.path.isfile(f"{first_run}/vecnormalize.pkl"):
            # RL Zoo loads the first run's statistics, but without `normalize` repeated it neither saves them nor
            # records `normalize` in config.yml (so enjoy would not load them): normalise as the first run did
            normalize = _saved_config(first_run).get("normalize", True)
            hyperparams["normalize"] = saved_hyperparams["normalize"] = normalize
        return hyperparams, saved_hyperparams

    def _load_pretrained_agent(self, hyperparams: dict[str, Any], env: VecEnv) -> BaseAlgorithm:
        saved = read_model_data(self.trained_agent)
        if "offline_dataset" in hyperparams and hyperparams["offline_dataset"] == saved.get("offline_dataset_id"):
            # The model's own dataset: load() keeps the subset of its episodes it trained on, where
            # load(offline_dataset=...) would attach the whole dataset
            del hyperparams["offline_dataset"]
        # RL Zoo's -i loads the model with the entry's hyperparameters (and -params): say which ones that changes
        plain = (bool, int, float, str)
        as_saved = dict(hyperparams)
        if "target_entropy" in as_saved:  # saved as the number 'auto' stands for
            as_saved["target_entropy"] = target_entropy_of(as_saved["target_entropy"], env.action_space)
        # Not compared: the policy (RL Zoo keeps the model's), and the buffer's size where its file is loaded (its own)
        kept = {"policy", "policy_kwargs"}
        if os.path.exists(os.path.join(os.path.dirname(self.trained_agent), "replay_buffer.pkl")):
            kept.add("buffer_size")
        changed = [
            f"{name}={hyperparams[name]!r} (the model's: {saved[name]!r})"
            for name, value in as_saved.items()
            if name not in kept and isinstance(value, plain) and isinstance(saved.get(name), plain) and value != saved[name]
        ]
        if changed:
            warnings.warn(
                f"-i goes on with the hyperparameters of the entry and -params, as RL Zoo's -i does, where they differ "
                f"from the model's: {', '.join(changed)}. To keep the model's, pass them with -params.",
                stacklevel=2,
            )
        return super()._load_pretrained_agent(hyperparams, env)

    def _preprocess_hyperparams(self, hyperparams: dict[str, Any]) -> tuple[dict[str, Any], Any, Any, Any]:
        hyperparams, env_wrapper, callbacks, vec_env_wrapper = super()._preprocess_hyperparams(hyperparams)
        # The evaluation environment is the training one (the dataset's task: maze, goal, ...) with --eval-env-kwargs
        # on top, not in place of it
        self.eval_env_kwargs = {**self.env_kwargs, **(self._eval_env_kwargs_args or {})}
        return constructor_hyperparams(hyperparams), env_wrapper, callbacks, vec_env_wrapper

    def create_callbacks(self) -> None:
        # The parent makes the progress bar, checkpoints and a plain EvalCallback: make the evaluation here
        eval_freq, self.eval_freq = self.eval_freq, -1
        super().create_callbacks()
        self.eval_freq = eval_freq
        if self.eval_freq <= 0 or self.optimize_hyperparameters:
            return
        # Account for the number of parallel environments
        self.eval_freq = max(self.eval_freq // self.n_envs, 1)
        if self.verbose > 0:
            print("Creating test environment")
        eval_kwargs: dict[str, Any] = dict(
            callback_on_new_best=SaveVecNormalizeCallback(save_freq=1, save_path=self.params_path),
            best_model_save_path=self.save_path,
            n_eval_episodes=self.n_eval_episodes,
            log_path=self.save_path,
            eval_freq=self.eval_freq,
            deterministic=self.deterministic_eval,
        )
        eval_env = self.create_envs(self.n_eval_envs, eval_env=True)
        if self.dataset is not None and self.dataset.has_reference_scores:
            from sb3_moorl.callbacks import NormalizedScoreEvalCallback

            eval_callback: EvalCallback = NormalizedScoreEvalCallback(eval_env, dataset=self.dataset.dataset_id, **eval_kwargs)
        else:
            eval_callback = EvalCallback(eval_env, **eval_kwargs)
        self.callbacks.append(eval_callback)

    def learn(self, model: BaseAlgorithm) -> None:
        if not self.continue_training:
            super().learn(model)
            return
        # RL Zoo's learn() on a stand-in, not a patched model: an attribute set on the model would go into every
        # save made during learn() (the best model, checkpoints) and fail to pickle (issue #18's review)
        super().learn(cast(BaseAlgorithm, _ContinuedTraining(model)))

    def hyperparameters_optimization(self) -> None:
        meta_optimizer_class = self._hyperparams.get("meta_optimizer_class", th.optim.SGD)
        if meta_optimizer_class is not th.optim.SGD:
            # sample_moorl_params samples Reptile's interpolation fraction, which another optimizer would take as
            # its learning rate (0.05 to 1 for Adam)
            name = meta_optimizer_class.__name__
            raise ValueError(
                "The search samples the meta step for the default SGD meta-optimizer (Reptile's interpolation, "
                f"meta_lr_start in {list(META_LR_START_RANGE)}), but the entry sets meta_optimizer_class: {name}, "
                "which would take those values as its learning rate. Search with the entry's meta_optimizer_class "
                "removed, or tune that optimizer's meta_learning_rate by hand (without -optimize)."
            )
        if not is_rdb_url(self.storage):
            super().hyperparameters_optimization()
            return
        assert isinstance(self.storage, str)
        if self.study_name is None:
            # RL Zoo would create an auto-named study for each worker: none of them would share trials
            raise ValueError(
                f"A database --storage ({self.storage}) needs --study-name: the workers of a search share a study by "
                "its name, and without one each run creates a study of its own."
            )
        url = self.storage
        if url.startswith("sqlite:///") and (folder := os.path.dirname(url[len("sqlite:///") :])):
            # SQLite makes the database file, not its folder (RL Zoo makes a journal's folder too)
            os.makedirs(folder, exist_ok=True)
        storage = create_storage(url, heartbeat_interval=self.heartbeat_interval)
        create_study_safely(storage, self.study_name)
        create_study = optuna.create_study

        def create_study_on_storage(*args: Any, **kwargs: Any) -> optuna.Study:
            # RL Zoo's own call, on the storage opened above instead of the URL
            if kwargs.get("storage") == url:
                kwargs["storage"] = storage
            return create_study(*args, **kwargs)

        with patched(optuna, create_study=create_study_on_storage):
            super().hyperparameters_optimization()

    def objective(self, trial: optuna.Trial) -> float:
        trial.set_user_attr("worker", worker_name())
        return super().objective(trial)

"""
The hyperparameter file (``zoo_hyperparams/moorl.yml``): one entry per dataset, per environment, and ``default``.

An experiment is an (environment, dataset) pair. Its entry is found by dataset id first, environment id second,
``default`` last; a dataset entry names its environment (``env:``) and its dataset (``offline_dataset:``).
"""

import copy
import importlib
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import yaml
from gymnasium.envs.registration import EnvSpec
from rl_zoo3.utils import get_class_by_name
from stable_baselines3.common.utils import LinearSchedule

from sb3_moorl.datasets.envs import same_value
from sb3_moorl.datasets.sb3_models import read_model_data
from sb3_moorl.datasets.scoring import read_reference_scores
from sb3_moorl.datasets.store import how_to_get, minari_store
from sb3_moorl.offline.loading import load_minari_dataset

CONFIG_NAME = os.path.join("zoo_hyperparams", "moorl.yml")

# Keys RL Zoo's ExperimentManager consumes itself (everything else goes to the model's constructor)
ZOO_KEYS = frozenset(
    {
        "n_timesteps",
        "n_envs",
        "normalize",
        "env_kwargs",
        "env_wrapper",
        "vec_env_wrapper",
        "frame_stack",
        "callback",
        "monitor_kwargs",
        "noise_type",
        "noise_std",
    }
)
# Keys of our own: the environment of a dataset entry (removed before RL Zoo reads the entry)
ENTRY_KEYS = frozenset({"env"})


def default_config_path() -> str:
    """
    :return: ``zoo_hyperparams/moorl.yml`` of the working directory, else the package's own copy
        (``sb3_moorl/zoo_hyperparams``: a link to the checkout's top-level folder, package data in a wheel, as
        RL Zoo ships its ``hyperparams``; issue #15)
    """
    for root in (Path.cwd(), Path(__file__).resolve().parents[1]):
        path = root / CONFIG_NAME
        if path.is_file():
            return str(path)
    raise FileNotFoundError(f"{CONFIG_NAME} not found in the working directory nor in the package: pass -conf FILE")


def load_config(path: str) -> dict[str, dict[str, Any]]:
    """
    Read a hyperparameter file as RL Zoo's ``-conf`` does: a YAML file, a Python file defining ``hyperparams``, or
    the name of an importable module that defines it.

    :param path: The file (``.yml``, ``.yaml``, ``.py``) or module name
    :return: Its entries, by key
    """
    if path.endswith((".yml", ".yaml")):
        with open(path) as file:
            config = yaml.safe_load(file)
    elif path.endswith(".py"):
        namespace: dict[str, Any] = {}
        exec(Path(path).read_text(), namespace)  # as RL Zoo: the user's own file
        if "hyperparams" not in namespace:
            raise ValueError(f"{path} must define a dictionary `hyperparams`, as RL Zoo's -conf Python files do")
        config = namespace["hyperparams"]
    else:
        config = getattr(importlib.import_module(path), "hyperparams", None)
    if not isinstance(config, dict) or not all(isinstance(entry, dict) for entry in config.values()):
        raise ValueError(f"{path} must map dataset ids, environment ids or 'default' to dictionaries of hyperparameters")
    return config


def select_entry(config: dict[str, dict[str, Any]], dataset_id: str | None, env_id: str | None) -> tuple[str, dict[str, Any]]:
    """
    Find an experiment's hyperparameters: by dataset first, environment second, ``default`` last.

    :param config: The entries of a hyperparameter file
    :param dataset_id: The experiment's Minari dataset id, or None
    :param env_id: The experiment's environment id, or None
    :return: The key of the entry found and a copy of the entry
    """
    for key in (dataset_id, env_id, "default"):
        if key is not None and key in config:
            # Deep copy: entries merged from one anchor share their nested dictionaries
            return key, copy.deepcopy(config[key])
    raise KeyError(f"No hyperparameters for dataset {dataset_id!r} nor environment {env_id!r}, and no 'default' entry")


def constructor_hyperparams(hyperparams: dict[str, Any]) -> dict[str, Any]:
    """
    Turn the MOORL values a YAML file writes as strings into objects (RL Zoo converts its own keys, such as
    ``learning_rate: lin_3e-4``, before this runs): ``lin_<start>`` for ``meta_learning_rate`` (Reptile's anneal),
    ``ent_coef_learning_rate`` or ``learning_rate`` (outside RL Zoo) is a linear schedule from ``start`` to 0
    (``LinearSchedule(start, 0, 1)``), and ``meta_optimizer_class: torch.optim.Adam`` the class.

    :param hyperparams: Hyperparameters (modified in place)
    :return: The same dictionary
    """
    for key in ("learning_rate", "ent_coef_learning_rate", "meta_learning_rate"):
        value = hyperparams.get(key)
        if isinstance(value, str):
            schedule, _, start = value.partition("_")
            if schedule != "lin" or not start:
                raise ValueError(f"{key} must be a number or 'lin_<start>', not {value!r}")
            hyperparams[key] = LinearSchedule(float(start), 0.0, 1.0)
    if isinstance(hyperparams.get("meta_optimizer_class"), str):
        hyperparams["meta_optimizer_class"] = get_class_by_name(hyperparams["meta_optimizer_class"])
    return hyperparams


# ------------------------------------------------------------ dataset metadata


@dataclass(frozen=True)
class DatasetInfo:
    """
    What an experiment needs from a local Minari dataset's metadata (no transitions are read).

    :param dataset_id: The dataset id
    :param env_id: Id of the environment the agent should act in: the dataset's evaluation environment when it
        has one (D4RL's AntMaze: the task's fixed goal), else the environment the data was collected in
    :param env_kwargs: Arguments of that environment that differ from its registration (e.g. a maze map), and
        ``max_episode_steps`` when it differs
    :param ref_min_score: D4RL reference score of a random policy, when the dataset has one
    :param ref_max_score: D4RL reference score of an expert policy, when the dataset has one
    """

    dataset_id: str
    env_id: str | None
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    ref_min_score: float | None = None
    ref_max_score: float | None = None

    @property
    def has_reference_scores(self) -> bool:
        return self.ref_min_score is not None and self.ref_max_score is not None and self.ref_min_score != self.ref_max_score


def spec_env_kwargs(spec: EnvSpec) -> dict[str, Any]:
    """
    :param spec: An environment spec, as stored in a dataset
    :return: Its arguments that differ from the registered environment's, plus ``max_episode_steps`` if it differs
    """
    registered = gym.registry.get(spec.id)
    base_kwargs = registered.kwargs if registered is not None else {}
    kwargs = {
        key: value
        for key, value in spec.kwargs.items()
        if key != "render_mode" and (key not in base_kwargs or not same_value(base_kwargs[key], value))
    }
    if spec.max_episode_steps is not None and (registered is None or registered.max_episode_steps != spec.max_episode_steps):
        kwargs["max_episode_steps"] = spec.max_episode_steps
    return kwargs


def saved_dataset_id(model_path: str) -> str | None:
    """
    :param model_path: A saved MOORL model (.zip)
    :return: Its ``offline_dataset_id``, read without loading the model
    """
    dataset_id = read_model_data(model_path).get("offline_dataset_id")
    return dataset_id if isinstance(dataset_id, str) else None


def read_dataset_info(dataset_id: str) -> DatasetInfo | None:
    """
    :param dataset_id: A Minari dataset id
    :return: The dataset's environment and reference scores, None when it is not in the local Minari store
    """
    try:
        dataset = load_minari_dataset(dataset_id)  # a damaged copy: an error that names it
    except FileNotFoundError:
        return None
    # Minari keeps the evaluation environment's spec apart from the collection one's (not in `dataset.spec`)
    spec: EnvSpec | None = getattr(dataset, "_eval_env_spec", None) or dataset.spec.env_spec
    ref_min, ref_max = read_reference_scores(dataset) or (None, None)
    return DatasetInfo(
        dataset_id=dataset_id,
        env_id=None if spec is None else spec.id,
        env_kwargs={} if spec is None else spec_env_kwargs(spec),
        ref_min_score=ref_min,
        ref_max_score=ref_max,
    )


def resolve_env(dataset_id: str, info: DatasetInfo | None, config: dict[str, dict[str, Any]] | None = None) -> str:
    """
    The environment of a dataset: from its metadata when it is stored locally, else from its entry's ``env:``.

    :param dataset_id: A Minari dataset id
    :param info: The dataset's metadata (None: not stored locally)
    :param config: Hyperparameter entries
    :return: The environment id
    """
    if info is not None and info.env_id is not None:
        return info.env_id
    entry = (config or {}).get(dataset_id, {})
    if "env" in entry:
        if info is None:
            warnings.warn(
                f"Dataset {dataset_id!r} is not in the local Minari store ({minari_store()}): using env "
                f"{entry['env']!r} of its hyperparameter entry, without the dataset's environment arguments. "
                f"To train with the dataset's environment, {how_to_get(dataset_id)} first."
            )
        return str(entry["env"])
    where = "not in the local Minari store" if info is None else "without an environment spec"
    raise ValueError(f"Dataset {dataset_id!r} is {where} and has no hyperparameter entry with `env:`: pass --env")

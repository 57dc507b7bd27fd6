"""
``python -m sb3_moorl.train`` / ``moorl-train``: RL Baselines3 Zoo's ``train`` for MOORL.

Every RL Zoo train flag works (``-n``, ``--seed``, ``-f``, ``--eval-freq``, ``-tb``, ``-params``, ``-P``,
``--vec-env``, ``-optimize``, ``--n-trials``, ``--storage``, ``--study-name``, ...), plus ``--dataset``::

    python -m sb3_moorl.train --dataset mujoco/hopper/medium-v0 -conf zoo_hyperparams/moorl.yml
    python -m sb3_moorl.train --algo moorl --env Hopper-v5 --dataset local/hopper/random-v0 -n 100000

``--algo`` defaults to ``moorl``; the environment defaults to the dataset's; the hyperparameters are the
dataset's entry of the ``-conf`` file (default ``zoo_hyperparams/moorl.yml``), else the environment's, else
``default``. Runs go to ``<log folder>/moorl/<env>__<dataset>_<run id>/``.
"""

import argparse
import contextlib
import os
import sys
import types
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from rl_zoo3.utils import StoreDict

from sb3_moorl.datasets.sb3_models import read_model_data
from sb3_moorl.datasets.store import how_to_get, is_local_id, minari_store
from sb3_moorl.zoo.distributed import DEFAULT_HEARTBEAT_INTERVAL
from sb3_moorl.zoo.experiment import MOORLExperimentManager
from sb3_moorl.zoo.hyperparams import (
    DatasetInfo,
    default_config_path,
    load_config,
    read_dataset_info,
    resolve_env,
    saved_dataset_id,
    select_entry,
)
from sb3_moorl.zoo.registration import ALGO_NAME, register_moorl
from sb3_moorl.zoo.utils import command_line, parse_own_arguments, patched

# RL Zoo loads ``-conf NAME`` (neither .yml nor .py) as a Python module's ``hyperparams``: the selected entry
# is handed over in such a module, so any value (e.g. parsed --env-kwargs) goes through as it is
SELECTED_MODULE = "sb3_moorl.zoo._selected_hyperparams"


@dataclass
class Experiment:
    """
    One (environment, dataset) experiment, ready for RL Zoo.

    :param env_id: The environment id
    :param dataset_id: The offline dataset id, or None
    :param dataset: The dataset's metadata (None: no dataset, or not stored locally)
    :param conf_file: The hyperparameter file
    :param entry_key: The key of the entry used in it
    :param hyperparams: The entry, with ``offline_dataset`` and ``env_kwargs`` set
    :param argv: The arguments for RL Zoo's ``train``
    :param heartbeat_interval: seconds between the heartbeats of a running trial (database storages)
    """

    env_id: str
    dataset_id: str | None
    dataset: DatasetInfo | None
    conf_file: str
    entry_key: str
    hyperparams: dict[str, Any]
    argv: list[str]
    heartbeat_interval: int = DEFAULT_HEARTBEAT_INTERVAL


def build_parser() -> argparse.ArgumentParser:
    """:return: The parser of the arguments ``moorl-train`` reads before RL Zoo's ``train`` reads the others"""
    parser = argparse.ArgumentParser(
        prog="moorl-train",
        add_help=False,
        allow_abbrev=False,  # abbreviations of these options are refused (parse_own_arguments)
        description="RL Zoo's train for MOORL. Options read here (all of RL Zoo's train options work too):",
    )
    parser.add_argument(
        "--dataset",
        default=None,
        help="Minari dataset id of the offline data (e.g. mujoco/hopper/medium-v0), read from MINARI_DATASETS_PATH",
    )
    parser.add_argument("--env", default=None, help="environment id (default: the dataset's)")
    parser.add_argument("--algo", default=ALGO_NAME, help="RL algorithm (default: moorl)")
    parser.add_argument("-conf", "--conf-file", default=None, help="hyperparameter file (default: zoo_hyperparams/moorl.yml)")
    parser.add_argument(
        "--heartbeat-interval",
        type=int,
        default=DEFAULT_HEARTBEAT_INTERVAL,
        help="with a database --storage: seconds between the heartbeats of a running trial; a trial silent for twice "
        f"that long (its worker died) is marked failed and run again (default {DEFAULT_HEARTBEAT_INTERVAL})",
    )
    parser.add_argument(
        "--env-kwargs",
        type=str,
        nargs="+",
        action=StoreDict,
        default=None,
        help="environment arguments, over the dataset's and the entry's (e.g. continuing_task:False)",
    )
    return parser


def _trained_agent(zoo_argv: Sequence[str]) -> str | None:
    """The model file RL Zoo's ``-i`` / ``--trained-agent`` continues, None without ``-i``."""
    parser = argparse.ArgumentParser(add_help=False)  # allow_abbrev, as RL Zoo's own parser
    parser.add_argument("-i", "--trained-agent", default="")
    path = parser.parse_known_args(zoo_argv)[0].trained_agent
    if not path:
        return None
    # RL Zoo's rule, said before the dataset is looked for
    example = "e.g. logs/moorl/<env>__<dataset>_1/<env>__<dataset>.zip"
    if not os.path.exists(path):
        raise FileNotFoundError(f"-i {path}: does not exist. RL Zoo continues a run from its model, {example}")
    if not (path.endswith(".zip") and os.path.isfile(path)):
        raise ValueError(f"-i {path}: is not a .zip file. RL Zoo continues a run from its model, {example}")
    return path


def _check_dataset_stored(dataset_id: str, dataset: DatasetInfo | None, download: bool) -> None:
    """Training reads the dataset at its start: say so now, before RL Zoo makes the run's folder."""
    if dataset is None and (not download or is_local_id(dataset_id)):  # no remote holds a local/ dataset
        raise FileNotFoundError(
            f"Offline dataset {dataset_id!r} is not in the local Minari store ({minari_store()}): check the id, "
            f"{how_to_get(dataset_id)}, or point MINARI_DATASETS_PATH at a folder that holds it"
            + ("." if is_local_id(dataset_id) else "; training can also download it (`-params download_dataset:True`).")
        )


def _zoo_params(zoo_argv: Sequence[str], hyperparams: dict[str, Any]) -> dict[str, Any]:
    """The entry's hyperparameters with RL Zoo's ``-params`` overrides of the command line on top."""
    # allow_abbrev as RL Zoo's own parser: `--hyper` is `--hyperparams` there too
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("-params", "--hyperparams", type=str, nargs="+", action=StoreDict, default={})
    return {**hyperparams, **parser.parse_known_args(zoo_argv)[0].hyperparams}


def _check_zoo_overrides(overrides: dict[str, Any], dataset_id: str | None, dataset_env_kwargs: dict[str, Any]) -> None:
    """
    Refuse the ``-params`` overrides RL Zoo would apply behind the experiment's back: another dataset than the
    experiment's (which names the run and gives its reference scores), and ``env_kwargs`` that drop the dataset's
    (RL Zoo replaces the entry's ``env_kwargs`` with them, and with it the task the data is from).
    """
    if "offline_dataset" in overrides and overrides["offline_dataset"] != dataset_id:
        raise ValueError(
            f"-params offline_dataset:{overrides['offline_dataset']!r} is not the experiment's dataset ({dataset_id!r}): "
            "give it with --dataset, which also names the run, picks its entry and gives the reference scores"
        )
    given = overrides.get("env_kwargs")
    dropped = sorted(set(dataset_env_kwargs) - set(given if isinstance(given, dict) else {}))
    if "env_kwargs" in overrides and dropped:
        raise ValueError(
            f"-params env_kwargs replaces the environment's arguments, and would drop {', '.join(dropped)} of dataset "
            f"{dataset_id!r} ({dataset_env_kwargs}, the task its data is from): pass yours with --env-kwargs key:value, "
            "which go over the dataset's and the entry's"
        )


def prepare_experiment(argv: Sequence[str]) -> Experiment:
    """
    Resolve the environment, the dataset and the hyperparameter entry of a ``moorl-train`` command line.

    :param argv: The command line arguments (without the program name)
    :return: The experiment, with the arguments for RL Zoo's ``train``
    """
    parser = build_parser()
    args, rest = parse_own_arguments(parser, argv)
    conf_file = args.conf_file or default_config_path()
    config = load_config(conf_file)

    dataset_id: str | None = args.dataset
    trained_agent = _trained_agent(rest)
    saved = saved_dataset_id(trained_agent) if trained_agent else None
    if dataset_id is None and saved is not None:
        # -i without --dataset: the run goes on with its dataset (its run folder, scores and VecNormalize statistics)
        dataset_id = saved
    elif dataset_id is not None and saved is not None and saved != dataset_id:
        warnings.warn(
            f"--dataset {dataset_id!r} is not the dataset the model of -i was trained on ({saved!r}): the run is named "
            "after the new one, and the first run's VecNormalize statistics, if any, are not carried over"
        )
    # The model of -i downloads its dataset where it was made to (RL Zoo's load keeps the saved download_dataset)
    download_saved = bool(trained_agent and read_model_data(trained_agent).get("download_dataset"))
    dataset = read_dataset_info(dataset_id) if dataset_id is not None else None
    if dataset_id is not None:
        # Before resolve_env, whose advice (--env, or a warning) would only postpone this error
        download = download_saved or bool(_zoo_params(rest, config.get(dataset_id, {})).get("download_dataset"))
        _check_dataset_stored(dataset_id, dataset, download)
    env_id: str | None = args.env
    if env_id is None:
        if dataset_id is None:
            parser.error("give the experiment's --dataset (its environment is recovered from it), or --env")
        env_id = resolve_env(dataset_id, dataset, config)

    entry_key, hyperparams = select_entry(config, dataset_id, env_id)
    entry_env = hyperparams.pop("env", None)
    if dataset_id is None:
        # An environment's entry may name its dataset
        dataset_id = hyperparams.get("offline_dataset")
        dataset = read_dataset_info(dataset_id) if dataset_id is not None else None
        if dataset_id is not None:
            download = download_saved or bool(_zoo_params(rest, hyperparams).get("download_dataset"))
            _check_dataset_stored(dataset_id, dataset, download)
    else:
        hyperparams["offline_dataset"] = dataset_id
    if entry_key == dataset_id and entry_env is not None and entry_env != env_id:
        warnings.warn(f"Entry {entry_key!r} is for env {entry_env!r}, running it on {env_id!r}")

    # Environment arguments: the dataset's (a maze map, the episode length, ...), the entry's, the command line's
    env_kwargs: dict[str, Any] = {}
    if dataset is not None and dataset.env_id == env_id:
        env_kwargs.update(dataset.env_kwargs)
    elif dataset is not None and dataset.env_id is not None:
        warnings.warn(f"Dataset {dataset_id!r} is for env {dataset.env_id!r}: its environment arguments are not used")
    _check_zoo_overrides(_zoo_params(rest, {}), dataset_id, dict(env_kwargs))
    env_kwargs.update(hyperparams.get("env_kwargs") or {})
    env_kwargs.update(args.env_kwargs or {})
    if env_kwargs:
        hyperparams["env_kwargs"] = env_kwargs

    print(f"Hyperparameters of {env_id} / {dataset_id}: entry {entry_key!r} of {conf_file}")
    zoo_argv = [*rest, "--algo", ALGO_NAME, "--env", env_id, "-conf", SELECTED_MODULE]
    return Experiment(env_id, dataset_id, dataset, conf_file, entry_key, hyperparams, zoo_argv, args.heartbeat_interval)


@contextlib.contextmanager
def selected_hyperparams(env_id: str, hyperparams: dict[str, Any]) -> Iterator[None]:
    """Hand RL Zoo the selected entry, keyed by the environment id, as the module ``SELECTED_MODULE``."""
    module = types.ModuleType(SELECTED_MODULE)
    module.hyperparams = {env_id: hyperparams}  # type: ignore[attr-defined]
    sys.modules[SELECTED_MODULE] = module
    try:
        yield
    finally:
        sys.modules.pop(SELECTED_MODULE, None)


def run_train(argv: Sequence[str] | None = None) -> MOORLExperimentManager | None:
    """
    Run RL Zoo's ``train`` on a ``moorl-train`` command line.

    :param argv: The arguments (default: ``sys.argv[1:]``)
    :return: The experiment manager (its ``save_path`` is the run folder); None for another ``--algo``
    """
    import rl_zoo3.train

    register_moorl()
    argv = list(sys.argv[1:] if argv is None else argv)
    help_asked = "-h" in argv or "--help" in argv
    if help_asked:
        build_parser().print_help()
        print("\nRL Zoo's train options:")
    known, _ = build_parser().parse_known_args(argv)
    if help_asked or known.algo != ALGO_NAME:
        # Help, or another algorithm: RL Zoo's train as it is
        with command_line("moorl-train", argv):
            rl_zoo3.train.train()
        return None

    experiment = prepare_experiment(argv)
    managers: list[MOORLExperimentManager] = []

    def make_manager(*args: Any, **kwargs: Any) -> MOORLExperimentManager:
        manager = MOORLExperimentManager(
            *args,
            dataset=experiment.dataset,
            dataset_id=experiment.dataset_id,
            conf_file=experiment.conf_file,
            heartbeat_interval=experiment.heartbeat_interval,
            **kwargs,
        )
        managers.append(manager)
        return manager

    with (
        selected_hyperparams(experiment.env_id, experiment.hyperparams),
        patched(rl_zoo3.train, ExperimentManager=make_manager),
        command_line("moorl-train", experiment.argv),
    ):
        rl_zoo3.train.train()
    return managers[-1] if managers else None


def main(argv: Sequence[str] | None = None) -> None:
    """Command line entry point (``moorl-train``)."""
    run_train(argv)


if __name__ == "__main__":
    main()

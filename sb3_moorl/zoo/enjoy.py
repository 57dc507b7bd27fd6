"""
``python -m sb3_moorl.enjoy`` / ``moorl-enjoy``: RL Baselines3 Zoo's ``enjoy`` for MOORL, plus the normalised score.

Every RL Zoo enjoy flag works (``-f``, ``--exp-id``, ``-n``, ``--no-render``, ``--load-best``, ``--deterministic``,
...), plus ``--dataset``, which picks the runs of that dataset::

    python -m sb3_moorl.enjoy --dataset mujoco/hopper/medium-v0 -f logs --no-render -n 5000

``--algo`` defaults to ``moorl`` and ``-f`` to ``logs``; the environment defaults to the dataset's, or to the one
environment of the dataset's runs (their ``args.yml``) where those runs are on another. After the
episodes, the D4RL normalised score (x100) is reported when the model's dataset (its ``offline_dataset_id``) is
stored locally with reference scores (``ref_min_score`` / ``ref_max_score``).
"""

import argparse
import glob
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import yaml
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from huggingface_sb3 import EnvironmentName

from sb3_moorl.datasets.scoring import normalized_score
from sb3_moorl.zoo.experiment import RUN_SEPARATOR, RunName, dataset_slug
from sb3_moorl.zoo.hyperparams import read_dataset_info, saved_dataset_id
from sb3_moorl.zoo.registration import ALGO_NAME, register_moorl
from sb3_moorl.zoo.utils import command_line, parse_own_arguments, patched


class EpisodeRecorder(VecEnvWrapper):
    """
    Record the returns and lengths of finished episodes, as the ``Monitor`` wrapper reports them (the environment's
    own rewards, before any reward normalisation).

    :param venv: The vectorized environment (its environments wrapped in ``Monitor``)
    """

    def __init__(self, venv: VecEnv):
        super().__init__(venv)
        self.episode_returns: list[float] = []
        self.episode_lengths: list[int] = []

    def reset(self) -> VecEnvObs:
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        observations, rewards, dones, infos = self.venv.step_wait()
        for info in infos:
            if "episode" in info:
                self.episode_returns.append(float(info["episode"]["r"]))
                self.episode_lengths.append(int(info["episode"]["l"]))
        return observations, rewards, dones, infos


@dataclass
class EnjoyResult:
    """
    What ``moorl-enjoy`` measured.

    :param model_path: The model that was run
    :param dataset_id: Its offline dataset, or None
    :param episode_returns: Returns of the finished episodes
    :param normalized_scores: Their D4RL normalised scores (x100), None without reference scores
    :param model: The loaded model (None if RL Zoo did not load one)
    """

    model_path: str
    dataset_id: str | None
    episode_returns: list[float] = field(default_factory=list)
    normalized_scores: list[float] | None = None
    model: BaseAlgorithm | None = None


def build_parser() -> argparse.ArgumentParser:
    """:return: The parser of the arguments ``moorl-enjoy`` reads before RL Zoo's ``enjoy`` reads the others"""
    parser = argparse.ArgumentParser(
        prog="moorl-enjoy",
        add_help=False,
        allow_abbrev=False,  # abbreviations of these options are refused (parse_own_arguments)
        description="RL Zoo's enjoy for MOORL. Options read here (all of RL Zoo's enjoy options work too):",
    )
    parser.add_argument("--dataset", default=None, help="Minari dataset id the model was trained with (names its runs)")
    parser.add_argument("--env", default=None, help="environment id (default: the dataset's, or that of its runs)")
    parser.add_argument("--algo", default=ALGO_NAME, help="RL algorithm (default: moorl)")
    parser.add_argument("-f", "--folder", default="logs", help="log folder (default: logs)")
    parser.add_argument("--exp-id", type=int, default=0, help="run id (default: 0, the latest)")
    return parser


def _runs(folder: str, algo: str, name: str) -> dict[int, str]:
    """The run folders ``<folder>/<algo>/<name>_<id>`` by id."""
    runs: dict[int, str] = {}
    for path in glob.glob(os.path.join(glob.escape(os.path.join(folder, algo)), f"{glob.escape(name)}_[0-9]*")):
        run_name, _, run_id = os.path.basename(path).rpartition("_")
        if run_id.isdigit() and run_name == name:
            runs[int(run_id)] = path
    return runs


def _saved_args(run: str) -> dict[str, Any] | None:
    args_path = os.path.join(run, os.path.basename(run).rpartition("_")[0], "args.yml")
    if not os.path.isfile(args_path):
        return None
    with open(args_path) as file:
        # Written by RL Zoo (yaml.dump of an OrderedDict)
        return dict(yaml.load(file, Loader=yaml.UnsafeLoader))


def _datasets_of_runs(folder: str, algo: str, env_id: str) -> list[str]:
    """The datasets of the runs of an environment, read from their ``args.yml``, newest run first."""
    prefix = f"{EnvironmentName(env_id)}{RUN_SEPARATOR}"
    paths = glob.glob(os.path.join(glob.escape(os.path.join(folder, algo)), f"{glob.escape(prefix)}*_[0-9]*"))
    datasets: list[str] = []
    for path in sorted(paths, key=os.path.getmtime, reverse=True):
        saved = _saved_args(path)
        dataset = None if saved is None else saved.get("dataset")
        if isinstance(dataset, str) and saved is not None and saved.get("env") == env_id and dataset not in datasets:
            datasets.append(dataset)
    return datasets


def saved_env_ids(folder: str, algo: str, dataset_id: str) -> list[str]:
    """
    The environments of the runs of a dataset, read from each environment's latest run's ``args.yml`` (run ids are
    numbered per environment, so the runs are grouped by environment first).

    :param folder: The log folder
    :param algo: The algorithm
    :param dataset_id: The dataset id
    :return: The environment ids, in name order; empty when no run of this dataset is found
    """
    suffix = f"{RUN_SEPARATOR}{dataset_slug(dataset_id)}"
    names = set()
    for path in glob.glob(os.path.join(glob.escape(os.path.join(folder, algo)), f"*{glob.escape(suffix)}_[0-9]*")):
        name, _, run_id = os.path.basename(path).rpartition("_")
        if run_id.isdigit() and name.endswith(suffix):
            names.add(name)
    env_ids = []
    for name in sorted(names):
        runs = _runs(folder, algo, name)
        saved = _saved_args(runs[max(runs)]) if runs else None
        env_id = None if saved is None else saved.get("env")
        if isinstance(env_id, str) and env_id not in env_ids:
            env_ids.append(env_id)
    return env_ids


def run_enjoy(argv: Sequence[str] | None = None) -> EnjoyResult | None:
    """
    Run RL Zoo's ``enjoy`` on a ``moorl-enjoy`` command line, and report the normalised score.

    :param argv: The arguments (default: ``sys.argv[1:]``)
    :return: The episodes' returns and normalised scores; None for another ``--algo``
    """
    import rl_zoo3.enjoy as zoo_enjoy

    register_moorl()
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args, rest = parse_own_arguments(parser, argv)
    help_asked = "-h" in argv or "--help" in argv
    if help_asked:
        parser.print_help()
        print("\nRL Zoo's enjoy options:")
    if help_asked or args.algo != ALGO_NAME:
        # Help, or another algorithm: RL Zoo's enjoy as it is
        with command_line("moorl-enjoy", argv):
            zoo_enjoy.enjoy()
        return None

    dataset_id: str | None = args.dataset
    env_id: str | None = args.env
    if env_id is None:
        if dataset_id is None:
            parser.error("give the model's --dataset (or --env)")
        # The dataset's environment where it has runs of the dataset (or none has), else the one environment of
        # the dataset's runs (their args.yml): a run may be on another environment than the dataset's
        info = read_dataset_info(dataset_id)
        dataset_env = info.env_id if info is not None else None
        run_envs = saved_env_ids(args.folder, args.algo, dataset_id)
        if dataset_env is not None and (dataset_env in run_envs or not run_envs):
            env_id = dataset_env
        elif len(run_envs) == 1:
            env_id = run_envs[0]
        elif run_envs:
            parser.error(f"dataset {dataset_id!r} has runs on several environments ({', '.join(run_envs)}): pass --env")
        else:
            parser.error(f"no run of dataset {dataset_id!r} in {args.folder}/{args.algo}, and it is not stored locally")
    elif dataset_id is None and not _runs(args.folder, args.algo, str(EnvironmentName(env_id))):
        datasets = _datasets_of_runs(args.folder, args.algo, env_id)
        if datasets:
            parser.error(
                f"no run of {env_id} without a dataset in {args.folder}/{args.algo}; its runs are of the datasets "
                f"{', '.join(datasets)}: pass --dataset {datasets[0]}"
            )

    model_paths: list[str] = []
    recorders: list[EpisodeRecorder] = []

    def get_model_path(*path_args: Any, **path_kwargs: Any) -> tuple[str, str, str]:
        found = zoo_enjoy_get_model_path(*path_args, **path_kwargs)
        model_paths.append(found[1])
        return found

    def create_test_env(*env_args: Any, **env_kwargs: Any) -> VecEnv:
        recorder = EpisodeRecorder(zoo_create_test_env(*env_args, **env_kwargs))
        recorders.append(recorder)
        return recorder

    models: list[BaseAlgorithm] = []
    algorithm = zoo_enjoy.ALGOS[ALGO_NAME]

    class InferenceLoad:
        """MOORL's ``load`` with a one-row replay buffer, as RL Zoo's enjoy loads its own off-policy algorithms."""

        @staticmethod
        def load(*load_args: Any, **load_kwargs: Any) -> BaseAlgorithm:
            models.append(algorithm.load(*load_args, **{"buffer_size": 1, "optimize_memory_usage": False, **load_kwargs}))
            return models[-1]

    zoo_enjoy_get_model_path, zoo_create_test_env = zoo_enjoy.get_model_path, zoo_enjoy.create_test_env
    zoo_argv = [*rest, "--algo", ALGO_NAME, "--env", env_id, "-f", args.folder, "--exp-id", str(args.exp_id)]
    with (
        patched(
            zoo_enjoy,
            # RL Zoo's --env is an EnvironmentName: our run names encode the dataset too
            EnvironmentName=lambda env: RunName(env, dataset_id),
            get_model_path=get_model_path,
            create_test_env=create_test_env,
            ALGOS={**zoo_enjoy.ALGOS, ALGO_NAME: InferenceLoad},
        ),
        command_line("moorl-enjoy", zoo_argv),
    ):
        zoo_enjoy.enjoy()

    result = EnjoyResult(model_path=model_paths[-1], dataset_id=saved_dataset_id(model_paths[-1]) or dataset_id)
    result.model = models[-1] if models else None
    result.episode_returns = recorders[-1].episode_returns if recorders else []
    info = read_dataset_info(result.dataset_id) if result.dataset_id is not None else None
    if info is not None and info.has_reference_scores and result.episode_returns:
        assert info.ref_min_score is not None and info.ref_max_score is not None
        scores = normalized_score(np.asarray(result.episode_returns), info.ref_min_score, info.ref_max_score)
        result.normalized_scores = [float(score) for score in scores]
        print(
            f"Normalized score: {np.mean(scores):.2f} +/- {np.std(scores):.2f} over {len(scores)} episodes "
            f"(D4RL x100, {result.dataset_id}: ref_min_score={info.ref_min_score:g}, ref_max_score={info.ref_max_score:g})"
        )
    elif result.dataset_id is not None and result.episode_returns:
        print(f"No normalized score: dataset {result.dataset_id!r} has no reference scores or is not stored locally")
    return result


def main(argv: Sequence[str] | None = None) -> None:
    """Command line entry point (``moorl-enjoy``)."""
    run_enjoy(argv)


if __name__ == "__main__":
    main()

"""
Command line: build D4RL-style Minari datasets locally.

Examples::

    python -m sb3_moorl.datasets collect --env Hopper-v5 --policy ../shared/agents/tqc_Hopper.zip \\
        --quality medium --steps 200000 --id local/hopper/medium-v0 --seed 0
    python -m sb3_moorl.datasets collect --env Hopper-v5 --policy ../shared/agents/tqc_Hopper.zip \\
        --quality medium-replay --steps 1000000 --id local/hopper/medium-replay-v0 --seed 0
    python -m sb3_moorl.datasets combine local/hopper/medium-v0 local/hopper/expert-v0 --id local/hopper/medium-expert-v0
    python -m sb3_moorl.datasets info local/hopper/medium-v0
    python -m sb3_moorl.datasets from-replay-buffer sac_pendulum_buffer.pkl --env Pendulum-v1 \\
        --dataset-id local/pendulum/sac-replay-v0
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

import gymnasium as gym

from sb3_moorl.datasets.calibration import DEFAULT_CALIBRATION_TOLERANCE, DEFAULT_CALIBRATION_TRIES, NOISE_TYPES
from sb3_moorl.datasets.collect import QUALITIES, collect_dataset
from sb3_moorl.datasets.from_replay_buffer import DONES_AS, dataset_from_replay_buffer
from sb3_moorl.datasets.scoring import REF_SEED
from sb3_moorl.datasets.summary import summarize_dataset
from sb3_moorl.datasets.writer import DatasetExistsError, combine_datasets


def _json_dict(text: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as e:
        raise argparse.ArgumentTypeError(f"not valid JSON: {e}") from e
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError("expected a JSON object, e.g. '{\"continuing_task\": false}'")
    return value


def _float_list(text: str) -> list[float]:
    try:
        return [float(item) for item in text.split(",") if item.strip()]
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from e


def _add_output_arguments(group: argparse._ArgumentGroup, progress: bool, lossless: bool) -> None:
    """
    The options of a command that writes a dataset (``collect``, ``from-replay-buffer``).

    :param group: Where the options go
    :param progress: Add ``--no-progress``
    :param lossless: Store image observations exact unless ``--jpeg`` is given (a conversion of the user's own data);
        otherwise JPEG-encode them unless ``--no-jpeg`` is given (Minari's default, for newly collected data)
    """
    group.add_argument("--overwrite", action="store_true", help="replace an existing dataset with the same id")
    if lossless:
        group.add_argument(
            "--jpeg", dest="jpeg_encoding", action="store_true", help="JPEG-encode image observations (lossy, smaller)"
        )
    else:
        group.add_argument(
            "--no-jpeg",
            dest="jpeg_encoding",
            action="store_false",
            help="store image observations raw (default: JPEG-encoded, Minari's default, lossy)",
        )
    group.add_argument("--author", default=None)
    group.add_argument("--code-permalink", default=None)
    group.add_argument("--description", default=None, help="text prepended to the generated description")
    if progress:
        group.add_argument("--no-progress", action="store_true", help="no progress bar")
    group.add_argument("--quiet", action="store_true", help="print nothing but errors")


def _output_options(args: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments of ``_add_output_arguments``' options, for the function that writes the dataset."""
    return {
        "description": args.description,
        "author": args.author,
        "code_permalink": args.code_permalink,
        "jpeg_encoding": args.jpeg_encoding,
        "overwrite": args.overwrite,
        "verbose": 0 if args.quiet else 1,
    }


def build_parser() -> argparse.ArgumentParser:
    """:return: The argument parser of ``python -m sb3_moorl.datasets`` / ``moorl-datasets``"""
    parser = argparse.ArgumentParser(
        prog="moorl-datasets",
        description="Build D4RL-style Minari datasets locally (written to MINARI_DATASETS_PATH or ~/.minari/datasets).",
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest for batch-1 rollouts)")
    commands = parser.add_subparsers(dest="command", required=True)

    collect = commands.add_parser("collect", help="collect a dataset with a teacher policy")
    collect.add_argument("--env", required=True, help="gymnasium environment id, e.g. Hopper-v5, PointMaze_UMaze-v3")
    collect.add_argument(
        "--policy",
        default=None,
        help="teacher: path to an SB3 .zip, 'random', or 'maze' (scripted PointMaze controller). "
        "For --quality random and medium-replay it only gives the expert reference score",
    )
    collect.add_argument("--algo", default=None, help="SB3 algorithm of --policy (default: from the file name, e.g. tqc_)")
    collect.add_argument("--quality", choices=QUALITIES, default="expert", help="dataset kind (default: expert)")
    collect.add_argument(
        "--steps",
        type=int,
        default=100_000,
        help="transitions in the dataset; for medium-replay, the most training steps (default: 100000)",
    )
    collect.add_argument("--id", dest="dataset_id", default=None, help="dataset id (default: local/<env>/<quality>-v0)")
    collect.add_argument("--seed", type=int, default=0, help="seed of the collection (default: 0)")
    collect.add_argument("--env-kwargs", type=_json_dict, default=None, help="JSON keyword arguments of gym.make")
    collect.add_argument("--stochastic", action="store_true", help="sample the SB3 teacher's actions (default: deterministic)")
    noise = collect.add_argument_group("medium data")
    noise.add_argument("--noise-sigma", type=float, default=None, help="Gaussian action noise (x half the action range)")
    noise.add_argument("--random-prob", type=float, default=None, help="probability of a uniform random action (eps)")
    noise.add_argument(
        "--noise-type",
        choices=NOISE_TYPES,
        default="gaussian",
        help="noise that the calibration searches first (then its wider range, the other type, a mix)",
    )
    noise.add_argument(
        "--target-fraction",
        type=float,
        default=1.0 / 3.0,
        help="calibrate the noise (medium) or train (medium-replay) so the normalised score is near this fraction "
        "of the expert's (default: 1/3)",
    )
    noise.add_argument("--calibration-grid", type=_float_list, default=None, help="noise levels to try, e.g. 0.1,0.3,0.5")
    noise.add_argument("--calibration-episodes", type=int, default=5, help="episodes per noise setting (default: 5)")
    noise.add_argument(
        "--calibration-tries",
        type=int,
        default=DEFAULT_CALIBRATION_TRIES,
        help=f"most noise settings the calibration searches (default: {DEFAULT_CALIBRATION_TRIES})",
    )
    noise.add_argument(
        "--calibration-tolerance",
        type=float,
        default=DEFAULT_CALIBRATION_TOLERANCE,
        help="normalised points from the target within which the closest setting is accepted when no two settings "
        f"bracket the target (default: {DEFAULT_CALIBRATION_TOLERANCE:g})",
    )
    noise.add_argument("--expert-noise-sigma", type=float, default=0.0, help="Gaussian noise of the expert data (default 0)")
    replay = collect.add_argument_group("medium-replay data")
    replay.add_argument(
        "--train-kwargs",
        type=_json_dict,
        default=None,
        help="JSON arguments of stable-baselines3's SAC, the agent trained, on top of SAC's own defaults (one gradient "
        "step per environment step, batch 256, lr 3e-4, learning_starts 100, 2 x 256 networks), e.g. "
        "'{\"learning_starts\": 10000}'",
    )
    replay.add_argument("--eval-freq", type=int, default=5000, help="evaluate the agent every N steps (default: 5000)")
    replay.add_argument("--eval-episodes", type=int, default=5, help="episodes per evaluation (default: 5)")
    replay.add_argument(
        "--checkpoint-dir",
        default=None,
        help="save the training run here at the first episode end after every --checkpoint-freq steps, and resume "
        "from it when the same command runs again (removed once the dataset is written; default: no checkpoints)",
    )
    replay.add_argument("--checkpoint-freq", type=int, default=50_000, help="steps between checkpoints (default: 50000)")
    ref = collect.add_argument_group("reference scores")
    ref.add_argument("--ref-min-score", type=float, default=None, help="random return (default: measured)")
    ref.add_argument("--ref-max-score", type=float, default=None, help="expert return (default: the teacher's, measured)")
    ref.add_argument("--ref-episodes", type=int, default=10, help="episodes to measure the expert (default: 10)")
    ref.add_argument("--ref-random-episodes", type=int, default=100, help="episodes to measure random (default: 100)")
    ref.add_argument("--ref-seed", type=int, default=REF_SEED, help=f"seed of the measurements (default: {REF_SEED})")
    _add_output_arguments(collect.add_argument_group("output"), progress=True, lossless=False)

    combine = commands.add_parser("combine", help="concatenate datasets (e.g. medium + expert = medium-expert)")
    combine.add_argument("sources", nargs="+", help="ids of the datasets to concatenate, in order")
    combine.add_argument("--id", dest="dataset_id", required=True, help="id of the new dataset")
    combine.add_argument("--ref-min-score", type=float, default=None, help="default: the first dataset's")
    combine.add_argument("--ref-max-score", type=float, default=None, help="default: the first dataset's")
    combine.add_argument("--description", default=None, help="default: names the combined datasets")
    combine.add_argument("--overwrite", action="store_true", help="replace an existing dataset with the same id")

    buffer = commands.add_parser(
        "from-replay-buffer",
        help="write the transitions of an SB3 replay buffer (model.save_replay_buffer) as a dataset",
        description="Write the transitions of a replay buffer saved with save_replay_buffer (SAC, TD3, ..., MOORL) as a "
        "Minari dataset: one episode per stretch between SB3's dones, values in the environment's units. The file is "
        "only read (it is a pickle: convert only files you trust).",
    )
    buffer.add_argument("buffer", help="the replay buffer file (.pkl) written by model.save_replay_buffer(path)")
    buffer.add_argument("--env", required=True, help="gymnasium id of the environment the buffer was filled in")
    buffer.add_argument(
        "--dataset-id", "--id", dest="dataset_id", required=True, help="id of the new dataset, e.g. local/pendulum/sac-v0"
    )
    buffer.add_argument(
        "--env-kwargs", type=_json_dict, default=None, help="JSON keyword arguments of gym.make (recorded in the dataset)"
    )
    buffer.add_argument(
        "--raw-actions",
        action="store_true",
        help="the buffer holds the actions the environment took (filled by hand with replay_buffer.add), not SB3's "
        "Box actions rescaled to [-1, 1]",
    )
    buffer.add_argument(
        "--dones-as",
        choices=DONES_AS,
        default=None,
        help="for a buffer without timeouts (handle_timeout_termination=False, as optimize_memory_usage needs): what its "
        "dones are (default: terminations, what SB3 trained on)",
    )
    buffer_ref = buffer.add_argument_group("reference scores (default: none)")
    buffer_ref.add_argument("--ref-min-score", type=float, default=None, help="random return (default: measured)")
    buffer_ref.add_argument("--ref-max-score", type=float, default=None, help="expert return")
    buffer_ref.add_argument("--ref-random-episodes", type=int, default=100, help="episodes to measure random (default: 100)")
    buffer_ref.add_argument("--ref-seed", type=int, default=REF_SEED, help=f"seed of the measurement (default: {REF_SEED})")
    _add_output_arguments(buffer.add_argument_group("output"), progress=False, lossless=True)

    info = commands.add_parser("info", help="print a dataset's summary (returns, normalised score, size)")
    info.add_argument("dataset_ids", nargs="+", help="local dataset ids")
    info.add_argument("--json", action="store_true", help="print JSON")
    return parser


def main(argv: Sequence[str] | None = None) -> None:
    """
    Entry point of ``python -m sb3_moorl.datasets`` and ``moorl-datasets``.

    :param argv: Command line arguments (default: ``sys.argv[1:]``)
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    import torch as th

    th.set_num_threads(args.threads)
    try:
        if args.command == "collect":
            collect_dataset(
                args.env,
                args.policy,
                n_steps=args.steps,
                dataset_id=args.dataset_id,
                seed=args.seed,
                quality=args.quality,
                algo=args.algo,
                env_kwargs=args.env_kwargs,
                deterministic=not args.stochastic,
                noise_sigma=args.noise_sigma,
                random_prob=args.random_prob,
                noise_type=args.noise_type,
                target_fraction=args.target_fraction,
                calibration_grid=args.calibration_grid,
                calibration_episodes=args.calibration_episodes,
                calibration_tries=args.calibration_tries,
                calibration_tolerance=args.calibration_tolerance,
                expert_noise_sigma=args.expert_noise_sigma,
                train_kwargs=args.train_kwargs,
                eval_freq=args.eval_freq,
                eval_episodes=args.eval_episodes,
                checkpoint_dir=args.checkpoint_dir,
                checkpoint_freq=args.checkpoint_freq,
                ref_min_score=args.ref_min_score,
                ref_max_score=args.ref_max_score,
                ref_episodes=args.ref_episodes,
                ref_random_episodes=args.ref_random_episodes,
                ref_seed=args.ref_seed,
                progress=not (args.no_progress or args.quiet),
                **_output_options(args),
            )
        elif args.command == "from-replay-buffer":
            dataset_from_replay_buffer(
                args.buffer,
                args.env,
                args.dataset_id,
                env_kwargs=args.env_kwargs,
                scaled_actions=not args.raw_actions,
                dones_as=args.dones_as,
                ref_min_score=args.ref_min_score,
                ref_max_score=args.ref_max_score,
                ref_random_episodes=args.ref_random_episodes,
                ref_seed=args.ref_seed,
                **_output_options(args),
            )
        elif args.command == "combine":
            dataset = combine_datasets(
                args.sources,
                args.dataset_id,
                ref_min_score=args.ref_min_score,
                ref_max_score=args.ref_max_score,
                description=args.description,
                overwrite=args.overwrite,
            )
            print(summarize_dataset(dataset))
        else:
            summaries = [summarize_dataset(dataset_id) for dataset_id in args.dataset_ids]
            if args.json:
                print(json.dumps([summary.to_dict() for summary in summaries], indent=2, default=str))
            else:
                print("\n\n".join(str(summary) for summary in summaries))
    except (DatasetExistsError, OSError, ValueError, gym.error.Error) as e:  # OSError: a file missing or damaged
        parser.exit(2, f"moorl-datasets: error: {e}\n")


if __name__ == "__main__":
    main(sys.argv[1:])

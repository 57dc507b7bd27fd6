"""Collect a D4RL-style dataset (random, medium, expert, medium-expert, medium-replay) and write it to Minari."""

from __future__ import annotations

import inspect
import json
import time
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import minari
import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_moorl.checkpoints import remove_checkpoints
from sb3_moorl.datasets.calibration import (
    DEFAULT_CALIBRATION_TOLERANCE,
    DEFAULT_CALIBRATION_TRIES,
    calibrate_noise,
    noisy_teacher,
)
from sb3_moorl.datasets.maze import MazeController
from sb3_moorl.datasets.replay import TargetNotReachedError, train_to_score
from sb3_moorl.datasets.envs import make_env
from sb3_moorl.datasets.rollouts import rollout
from sb3_moorl.datasets.sb3_models import load_sb3_model
from sb3_moorl.datasets.scoring import REF_SEED, check_reference_scores, reference_scores, target_return
from sb3_moorl.datasets.store import LOCAL_NAMESPACE
from sb3_moorl.datasets.summary import summarize_dataset
from sb3_moorl.datasets.teachers import CallableTeacher, NoisyTeacher, RandomTeacher, SB3Teacher, Teacher
from sb3_moorl.datasets.writer import check_dataset_id, write_dataset

QUALITIES = ("random", "medium", "expert", "medium-expert", "medium-replay")

PolicyLike = str | Teacher | BaseAlgorithm | Callable[[Any], Any]
Log = Callable[[str], None]


def make_teacher(policy: PolicyLike, env: gym.Env, algo: str | None = None, deterministic: bool = True) -> Teacher:
    """
    Build a teacher from a name, a model file, a model or a function.

    :param policy: ``"random"`` (uniform), ``"maze"`` (scripted PointMaze controller), a path to an SB3 ``.zip``,
        an SB3 model, a ``Teacher`` or a function ``observation -> action``
    :param env: The environment the teacher acts in
    :param algo: SB3 algorithm of a model file (None: guessed from the file name)
    :param deterministic: Deterministic actions for SB3 models
    :return: The teacher
    """
    if isinstance(policy, Teacher):
        return policy
    if isinstance(policy, BaseAlgorithm):
        return SB3Teacher(policy, deterministic=deterministic)
    if isinstance(policy, str):
        if policy == "random":
            return RandomTeacher(env.action_space)
        if policy == "maze":
            return MazeController(env)
        model = load_sb3_model(policy, env.observation_space, env.action_space, algo=algo)
        return SB3Teacher(model, deterministic=deterministic, path=policy)
    if callable(policy):
        return CallableTeacher(policy)
    raise TypeError(f"Unsupported policy {policy!r}")


def default_dataset_id(env_id: str, quality: str) -> str:
    """
    :param env_id: Environment id, e.g. ``Hopper-v5``
    :param quality: Dataset quality, e.g. ``medium``
    :return: A dataset id like ``local/hopper/medium-v0``
    """
    name = env_id.rsplit("-v", 1)[0].lower().replace("_", "-")
    return f"{LOCAL_NAMESPACE}/{name}/{quality}-v0"


def collect_dataset(
    env_id: str,
    policy: PolicyLike | None = None,
    n_steps: int = 100_000,
    dataset_id: str | None = None,
    seed: int = 0,
    quality: str = "expert",
    *,
    algo: str | None = None,
    env_kwargs: dict[str, Any] | None = None,
    deterministic: bool = True,
    noise_sigma: float | None = None,
    random_prob: float | None = None,
    noise_type: str = "gaussian",
    target_fraction: float = 1.0 / 3.0,
    calibration_grid: Sequence[float] | None = None,
    calibration_episodes: int = 5,
    calibration_tries: int = DEFAULT_CALIBRATION_TRIES,
    calibration_tolerance: float = DEFAULT_CALIBRATION_TOLERANCE,
    expert_noise_sigma: float = 0.0,
    train_kwargs: dict[str, Any] | None = None,
    eval_freq: int = 5000,
    eval_episodes: int = 5,
    checkpoint_dir: str | None = None,
    checkpoint_freq: int = 50_000,
    ref_min_score: float | None = None,
    ref_max_score: float | None = None,
    ref_episodes: int = 10,
    ref_random_episodes: int = 100,
    ref_seed: int = REF_SEED,
    description: str | None = None,
    author: str | None = None,
    code_permalink: str | None = None,
    jpeg_encoding: bool = True,
    overwrite: bool = False,
    progress: bool = True,
    verbose: int = 1,
) -> minari.MinariDataset:
    """
    Collect a D4RL-style dataset with a teacher policy and write it as a local Minari dataset (HDF5).

    Qualities:

    - ``random``: uniform random actions (``policy``, if given, only provides ``ref_max_score``)
    - ``expert``: the teacher (deterministic by default; ``expert_noise_sigma`` adds Gaussian action noise)
    - ``medium``: the teacher with clipped Gaussian action noise (``noise_sigma``) and/or random actions
      (``random_prob``); when neither is given, the noise is calibrated so that the normalised score is close to
      ``target_fraction`` of the expert's (D4RL medium: about 1/3), and a ``CalibrationError`` says so when no
      noise setting reaches it (see ``sb3_moorl.datasets.calibration``)
    - ``medium-expert``: ``n_steps // 2`` medium transitions followed by expert ones, in one dataset
    - ``medium-replay``: every transition of SB3's ``SAC`` (at its defaults: one gradient step per environment
      step) trained online until its normalised score reaches ``target_fraction`` (``n_steps`` is the most training
      steps; ``policy``, if given, only provides ``ref_max_score``); a ``TargetNotReachedError`` when it does not
      reach it

    :param env_id: Gymnasium environment id
    :param policy: ``"random"``, ``"maze"`` (scripted PointMaze controller), a path to an SB3 ``.zip``,
        an SB3 model, a ``Teacher`` or a function ``observation -> action``
    :param n_steps: Number of transitions in the dataset (``medium-replay``: the most training steps)
    :param dataset_id: Minari dataset id (default: ``local/<env>/<quality>-v0``)
    :param seed: Seed of the collection (same seed, same transitions)
    :param quality: One of ``QUALITIES``
    :param algo: SB3 algorithm of a model file (None: guessed from the file name prefix, e.g. ``tqc_``)
    :param env_kwargs: Keyword arguments of ``gym.make``, recorded in the dataset's env spec
    :param deterministic: Deterministic actions for SB3 teachers
    :param noise_sigma: Gaussian action noise of the medium data (in units of half the action range)
    :param random_prob: Probability of a random action in the medium data
    :param noise_type: Noise that the calibration searches first: ``"gaussian"`` or ``"random"``
    :param target_fraction: Normalised score wanted for the medium (and medium-replay) data, as a fraction of the
        expert's
    :param calibration_grid: Noise levels the calibration tries first
    :param calibration_episodes: Episodes per noise setting in the calibration
    :param calibration_tries: The most noise settings the calibration searches
    :param calibration_tolerance: Without two settings that bracket the target, the closest one still reaches it
        when it scores within this many normalised points of it
    :param expert_noise_sigma: Gaussian action noise of the expert data (default: none)
    :param train_kwargs: ``medium-replay``: arguments of SB3's ``SAC``, on top of its defaults (and of
        ``sb3_moorl.datasets.replay.DEFAULT_TRAIN_KWARGS``, empty)
    :param eval_freq: ``medium-replay``: evaluate the agent every this many steps
    :param eval_episodes: ``medium-replay``: episodes per evaluation
    :param checkpoint_dir: ``medium-replay``: folder of the training run's checkpoints, which a new call with the
        same settings resumes from; removed once the dataset is written (None: no checkpoints)
    :param checkpoint_freq: ``medium-replay``: environment steps between checkpoints
    :param ref_min_score: Reference random return (default: measured over ``ref_random_episodes``)
    :param ref_max_score: Reference expert return (default: the teacher's mean return over ``ref_episodes``)
    :param ref_episodes: Episodes to measure the expert's reference return
    :param ref_random_episodes: Episodes to measure the random reference return
    :param ref_seed: Seed of the reference measurements
    :param description: Extra description text
    :param author: Author stored in the metadata
    :param code_permalink: Code link stored in the metadata
    :param jpeg_encoding: JPEG-encode image observations
    :param overwrite: Replace an existing dataset with the same id
    :param progress: Show a progress bar
    :param verbose: 0: silent, 1: print the steps and the summary
    :return: The new dataset
    """
    _check_arguments(quality, policy, n_steps, target_fraction, ref_min_score, ref_max_score)
    check_collection_settings(
        counts=dict(
            ref_episodes=ref_episodes, ref_random_episodes=ref_random_episodes, calibration_episodes=calibration_episodes,
            calibration_tries=calibration_tries, eval_freq=eval_freq, eval_episodes=eval_episodes,
            checkpoint_freq=checkpoint_freq,
        ),
        non_negative=dict(expert_noise_sigma=expert_noise_sigma, calibration_tolerance=calibration_tolerance),
        ref_scores=(ref_min_score, ref_max_score),
    )  # fmt: skip
    _check_options_apply(
        quality,
        dict(
            noise_sigma=noise_sigma, random_prob=random_prob, noise_type=noise_type, target_fraction=target_fraction,
            calibration_grid=calibration_grid, calibration_episodes=calibration_episodes,
            calibration_tries=calibration_tries, calibration_tolerance=calibration_tolerance,
            expert_noise_sigma=expert_noise_sigma, train_kwargs=train_kwargs, eval_freq=eval_freq,
            eval_episodes=eval_episodes, checkpoint_dir=checkpoint_dir, checkpoint_freq=checkpoint_freq,
        ),
    )  # fmt: skip
    dataset_id = dataset_id or default_dataset_id(env_id, quality)
    check_dataset_id(dataset_id, overwrite)  # fail early; an existing dataset is replaced only when writing
    start = time.perf_counter()
    th.manual_seed(seed)
    env = make_env(env_id, env_kwargs)
    env.action_space.seed(seed)

    def log(message: str) -> None:
        if verbose >= 1:
            print(message)

    expert = None if policy is None else make_teacher(policy, env, algo=algo, deterministic=deterministic)
    if isinstance(expert, RandomTeacher):
        expert = None

    ref_min_score, ref_max_score, num_ref_episodes = collection_reference_scores(
        env, expert, ref_min_score, ref_max_score, ref_episodes, ref_random_episodes, ref_seed, log
    )

    collection_seq, calibration_seq = np.random.SeedSequence(seed).spawn(2)
    phase_seeds = [int(s.generate_state(1)[0]) for s in collection_seq.spawn(2)]
    calibration_seed = int(calibration_seq.generate_state(1)[0])
    info: dict[str, Any] = {
        "quality": quality,
        "env_id": env_id,
        "env_kwargs": env_kwargs or {},
        "n_steps": n_steps,
        "seed": seed,
        "policy": _describe_policy(policy),
        "algo": algo or (type(expert.model).__name__.lower() if isinstance(expert, SB3Teacher) else None),
        "deterministic": deterministic,
        "ref_episodes": ref_episodes,
        "ref_random_episodes": ref_random_episodes,
        "ref_seed": ref_seed,
    }

    if quality == "medium-replay":
        if ref_min_score is None or ref_max_score is None:
            raise ValueError("medium-replay needs reference scores: a teacher --policy, or --ref-max-score")
        episodes = _replay_episodes(
            env, info, env_kwargs, ref_min_score, ref_max_score, target_fraction, n_steps, seed, eval_freq,
            eval_episodes, train_kwargs, checkpoint_dir, checkpoint_freq, progress, verbose, log,
        )  # fmt: skip
    else:
        medium = None
        if quality in ("medium", "medium-expert"):
            assert expert is not None
            medium = _medium_teacher(
                env, expert, info, noise_sigma, random_prob, noise_type, target_fraction, calibration_grid,
                calibration_episodes, calibration_tries, calibration_tolerance, ref_min_score, ref_max_score,
                calibration_seed, verbose, log,
            )  # fmt: skip
        info["expert_noise_sigma"] = expert_noise_sigma
        episodes = []
        info["parts"] = []
        for index, (name, teacher, steps) in enumerate(_parts(quality, env, expert, medium, expert_noise_sigma, n_steps)):
            if steps == 0:
                continue
            log(f"Collecting {steps} {name} transitions on {env_id}")
            part = rollout(env, teacher, n_steps=steps, seed=phase_seeds[index], progress=progress, desc=name)
            info["parts"].append({"name": name, "first_episode": len(episodes), "n_episodes": len(part), "n_steps": steps})
            episodes.extend(part)
    info["cut_episodes"] = [i for i, episode in enumerate(episodes) if episode["cut"]]
    # a resumed medium-replay run: its earlier parts, in other processes, count too
    earlier_parts_s = info.get("training", {}).get("earlier_parts_s", 0.0)
    info["collection_time_s"] = round(time.perf_counter() - start + earlier_parts_s, 1)

    text = _description(env_id, quality, info, ref_min_score, ref_max_score)
    if description:
        text = f"{description} {text}"
    dataset = write_dataset(
        dataset_id,
        episodes,
        env,
        ref_min_score,
        ref_max_score,
        description=text,
        algorithm_name=_algorithm_name(quality, info),
        author=author,
        code_permalink=code_permalink,
        collection_info=info,
        num_episodes_average_score=num_ref_episodes,
        jpeg_encoding=jpeg_encoding,
        overwrite=overwrite,
    )
    env.close()
    if quality == "medium-replay" and checkpoint_dir:
        remove_checkpoints(checkpoint_dir)  # the run is in the dataset now
    if verbose >= 1:
        print(summarize_dataset(dataset))
        print(f"time:             {info['collection_time_s']:.1f} s")
    return dataset


def _check_arguments(
    quality: str,
    policy: PolicyLike | None,
    n_steps: int,
    target_fraction: float,
    ref_min_score: float | None,
    ref_max_score: float | None,
) -> None:
    """Refuse bad arguments before anything is measured or collected."""
    if quality not in QUALITIES:
        raise ValueError(f"Unknown quality {quality!r}, expected one of {QUALITIES}")
    if n_steps < 1:
        raise ValueError(f"n_steps must be positive, got {n_steps}")
    no_teacher = policy is None or (isinstance(policy, str) and policy == "random") or isinstance(policy, RandomTeacher)
    if quality == "medium-replay":
        if no_teacher and ref_max_score is None:
            raise ValueError(
                "Quality 'medium-replay' needs reference scores: a teacher policy to measure ref_max_score "
                "(--policy PATH.zip), or --ref-max-score (and --ref-min-score)"
            )
    elif quality != "random" and no_teacher:
        raise ValueError(f"Quality {quality!r} needs a teacher policy (--policy PATH.zip, or 'maze' for PointMaze)")
    if quality in ("medium", "medium-expert", "medium-replay") and not 0 < target_fraction < 1:
        raise ValueError(f"target_fraction must be in (0, 1), got {target_fraction}")
    if ref_min_score is not None and ref_max_score is None and no_teacher:
        raise ValueError("Give ref_max_score too, or a teacher policy to measure it")


# The qualities whose data each option shapes: set for another quality, it would change nothing (refused)
_NOISY = ("medium", "medium-expert")
QUALITY_OPTIONS: dict[str, tuple[str, ...]] = {
    **dict.fromkeys(
        ("noise_sigma", "random_prob", "noise_type", "calibration_grid", "calibration_episodes", "calibration_tries",
         "calibration_tolerance"),
        _NOISY,
    ),
    "target_fraction": (*_NOISY, "medium-replay"),
    "expert_noise_sigma": ("expert", "medium-expert"),
    **dict.fromkeys(("train_kwargs", "eval_freq", "eval_episodes", "checkpoint_dir", "checkpoint_freq"), ("medium-replay",)),
}  # fmt: skip


def _check_options_apply(quality: str, options: dict[str, Any]) -> None:
    """Refuse options set away from their defaults for a quality whose data they do not shape."""
    defaults = inspect.signature(collect_dataset).parameters
    unused = [
        name for name, value in options.items() if quality not in QUALITY_OPTIONS[name] and value != defaults[name].default
    ]
    if unused:
        named = ", ".join(f"{name} (--{name.replace('_', '-')})" for name in unused)
        kinds = sorted({kind for name in unused for kind in QUALITY_OPTIONS[name]}, key=QUALITIES.index)
        raise ValueError(
            f"Quality {quality!r} does not use {named}, options of {' or '.join(kinds)} data: leave them out, or "
            "collect that kind of data."
        )


def check_collection_settings(
    counts: dict[str, int], non_negative: dict[str, float], ref_scores: tuple[float | None, float | None]
) -> None:
    """Refuse settings that would give NaN scores or fail after minutes of work (episode counts of 0, ...)."""
    for name, count in counts.items():
        if count < 1:
            raise ValueError(f"{name} must be at least 1, got {count}")
    for name, value in non_negative.items():
        if not value >= 0:
            raise ValueError(f"{name} must be 0 or more, got {value}")
    check_reference_scores(*ref_scores)


def collection_reference_scores(
    env: gym.Env,
    expert: Teacher | None,
    ref_min_score: float | None,
    ref_max_score: float | None,
    ref_episodes: int,
    ref_random_episodes: int,
    ref_seed: int,
    log: Log,
) -> tuple[float | None, float | None, int | None]:
    """Reference scores: the given ones, or measured (random policy and expert, fixed seed)."""
    num_ref_episodes = None
    # For the warning below: which scores were given, and which are measured here
    said = {
        name: "measured" if score is None else "given"
        for name, score in (("ref_min_score", ref_min_score), ("ref_max_score", ref_max_score))
    }
    if ref_min_score is None or ref_max_score is None:
        measure_expert = expert is not None and ref_max_score is None
        log(
            f"Measuring reference scores: random policy ({ref_random_episodes} episodes)"
            + (f", expert ({ref_episodes} episodes)" if measure_expert else "")
        )
        measured_min, measured_max = reference_scores(
            env, expert if measure_expert else None, ref_random_episodes, ref_episodes, ref_seed
        )
        ref_min_score = measured_min if ref_min_score is None else ref_min_score
        ref_max_score = measured_max if ref_max_score is None else ref_max_score
        num_ref_episodes = ref_episodes
    if ref_max_score is None:
        log("No expert policy given: the dataset has no reference scores (no normalised score)")
        return None, None, None
    log(f"Reference scores: ref_min_score {ref_min_score:.2f}, ref_max_score {ref_max_score:.2f}")
    check_reference_scores(ref_min_score, ref_max_score, require_order=False)  # equal measured ones: no score
    if ref_max_score < ref_min_score:  # one of them measured (both given and swapped: refused before)
        warnings.warn(
            f"ref_max_score {ref_max_score:.2f} ({said['ref_max_score']}, the expert's return) is below ref_min_score "
            f"{ref_min_score:.2f} ({said['ref_min_score']}, the random policy's): check the teacher policy and the score "
            "given. This dataset's normalised scores run the wrong way (a higher return scores lower)."
        )
    return ref_min_score, ref_max_score, num_ref_episodes


def _parts(
    quality: str,
    env: gym.Env,
    expert: Teacher | None,
    medium: Teacher | None,
    expert_noise_sigma: float,
    n_steps: int,
) -> list[tuple[str, Teacher, int]]:
    """(name, collecting policy, steps) of each part of the dataset."""
    if quality == "random":
        return [("random", RandomTeacher(env.action_space), n_steps)]
    assert expert is not None
    expert_teacher: Teacher = expert
    if expert_noise_sigma > 0:
        expert_teacher = NoisyTeacher(expert, env.action_space, noise_sigma=expert_noise_sigma)
    if quality == "expert":
        return [("expert", expert_teacher, n_steps)]
    assert medium is not None
    if quality == "medium":
        return [("medium", medium, n_steps)]
    return [("medium", medium, n_steps // 2), ("expert", expert_teacher, n_steps - n_steps // 2)]


def _medium_teacher(
    env: gym.Env,
    expert: Teacher,
    info: dict[str, Any],
    noise_sigma: float | None,
    random_prob: float | None,
    noise_type: str,
    target_fraction: float,
    grid: Sequence[float] | None,
    calibration_episodes: int,
    calibration_tries: int,
    calibration_tolerance: float,
    ref_min_score: float | None,
    ref_max_score: float | None,
    seed: int,
    verbose: int,
    log: Log,
) -> NoisyTeacher:
    """The noisy teacher of the medium data, with the noise given or calibrated (``CalibrationError`` if missed)."""
    if noise_sigma is None and random_prob is None:
        if ref_min_score is None or ref_max_score is None:
            raise ValueError("Calibrating the medium noise needs reference scores")
        target = target_return(ref_min_score, ref_max_score, target_fraction)
        log(
            f"Calibrating the noise for a normalised score near {100 * target_fraction:.1f} (mean return {target:.1f}), "
            f"{noise_type} noise first"
        )
        calibration = calibrate_noise(
            env, expert, ref_min_score=ref_min_score, ref_max_score=ref_max_score, target_fraction=target_fraction,
            noise_type=noise_type, grid=grid, n_episodes=calibration_episodes, seed=seed, max_tries=calibration_tries,
            tolerance=calibration_tolerance, verbose=verbose,
        )  # fmt: skip
        if not calibration.reached:
            raise calibration.error()
        info["calibration"] = calibration.to_dict()
        best = calibration.best
        info["target"] = _target(
            target_fraction,
            target,
            best.mean_return,
            best.normalized_score,
            f"calibration (noise_sigma {best.noise_sigma:.3g}, random_prob {best.random_prob:.3g}, "
            f"{len(calibration.points)} settings tried)",
        )
        log(f"Chosen: noise_sigma {best.noise_sigma:.3g}, random_prob {best.random_prob:.3g}")
        noise_sigma, random_prob = best.noise_sigma, best.random_prob
    info["noise_sigma"] = float(noise_sigma or 0.0)
    info["random_prob"] = float(random_prob or 0.0)
    return noisy_teacher(expert, env.action_space, info["noise_sigma"], info["random_prob"])


def _replay_episodes(
    env: gym.Env,
    info: dict[str, Any],
    env_kwargs: dict[str, Any] | None,
    ref_min_score: float,
    ref_max_score: float,
    target_fraction: float,
    max_steps: int,
    seed: int,
    eval_freq: int,
    eval_episodes: int,
    train_kwargs: dict[str, Any] | None,
    checkpoint_dir: str | None,
    checkpoint_freq: int,
    progress: bool,
    verbose: int,
    log: Log,
) -> list[dict[str, Any]]:
    """Every transition of SB3's SAC trained to the target (``TargetNotReachedError`` if missed)."""
    target = target_return(ref_min_score, ref_max_score, target_fraction)
    log(
        f"Training SAC online for at most {max_steps} steps, until its normalised score reaches "
        f"{100 * target_fraction:.1f} (mean return {target:.1f}; evaluated every {eval_freq} steps)"
    )
    eval_env = make_env(info["env_id"], env_kwargs)
    run = train_to_score(
        env, eval_env, ref_min_score=ref_min_score, ref_max_score=ref_max_score, target_fraction=target_fraction,
        max_steps=max_steps, seed=seed, eval_freq=eval_freq, eval_episodes=eval_episodes, train_kwargs=train_kwargs,
        checkpoint_dir=checkpoint_dir, checkpoint_freq=checkpoint_freq, progress=progress, verbose=verbose,
    )  # fmt: skip
    eval_env.close()
    if not run.reached:
        best = run.best()
        raise TargetNotReachedError(
            f"SAC did not reach the target normalised score {run.target_score:.1f} "
            f"(mean return {target:.2f}) in {max_steps} steps: its best evaluation scored {best['normalized_score']:.1f} "
            f"(mean return {best['mean_return']:.2f}) at step {int(best['timesteps'])}. Nothing was written. Train longer "
            "with --steps (n_steps=), lower the target with --target-fraction (target_fraction=), or change the "
            "training with --train-kwargs (train_kwargs=)."
        )
    last = run.evaluations[-1]
    n_steps = sum(len(episode["rewards"]) for episode in run.episodes)
    info.update(n_steps=n_steps, max_steps=max_steps)
    info["training"] = {
        "algorithm": "SAC",  # SB3's (before issue #37: MOORL with meta_update=False)
        "train_kwargs": run.train_kwargs,
        "hyperparameters": run.hyperparameters,
        "eval_freq": eval_freq,
        "eval_episodes": eval_episodes,
        "eval_seed": seed,  # train_to_score evaluates with the training seed
        "evaluations": run.evaluations,
        "wall_time_s": round(run.wall_time_s, 1),
        "resumed_at": run.resumed_at,
        "earlier_parts_s": round(run.earlier_parts_s, 1),
    }
    info["target"] = _target(
        target_fraction, target, last["mean_return"], last["normalized_score"], f"training (evaluation at step {n_steps})"
    )
    return run.episodes


def _target(fraction: float, target: float, reached_return: float, reached_score: float, reached_by: str) -> dict[str, Any]:
    """The ``target`` entry of the collection metadata: the score a dataset was made for, and what was reached."""
    return {
        "fraction": fraction,
        "return": target,
        "normalized_score": 100.0 * fraction,
        "reached_return": reached_return,
        "reached_normalized_score": reached_score,
        "reached_by": reached_by,
    }


def _describe_policy(policy: PolicyLike | None) -> Any:
    if policy is None or isinstance(policy, str):
        return policy
    if isinstance(policy, Teacher):
        return policy.describe()
    if isinstance(policy, BaseAlgorithm):
        return type(policy).__name__
    return getattr(policy, "__name__", type(policy).__name__)


def _algorithm_name(quality: str, info: dict[str, Any]) -> str:
    teacher = str(info.get("algo") or info.get("policy") or "teacher")
    if quality == "random":
        return "uniform random"
    if quality == "medium-replay":
        return "SAC (stable-baselines3), replay buffer"
    noise = f"sigma={info.get('noise_sigma', 0):g}, eps={info.get('random_prob', 0):g}"
    if quality == "medium":
        return f"{teacher} + noise ({noise})"
    if quality == "expert":
        sigma = info.get("expert_noise_sigma", 0.0)
        return f"{teacher}" + (f" + noise (sigma={sigma:g})" if sigma else " (deterministic)" if info["deterministic"] else "")
    return f"{teacher} + noise ({noise}) / {teacher}"


def _sac_recipe(info: dict[str, Any]) -> str:
    """How the medium-replay agent trained, for the description: its defaults, or the arguments changed."""
    training = info.get("training", {})
    hyperparameters = training.get("hyperparameters", {})
    frequency, unit = hyperparameters.get("train_freq", [1, "step"])
    steps = f"gradient_steps {hyperparameters.get('gradient_steps', 1)} every {frequency} {unit}(s)"
    changed = {key: value for key, value in training.get("train_kwargs", {}).items() if key != "policy"}
    return f"({'its defaults' if not changed else 'train_kwargs ' + json.dumps(changed)}; {steps})"


def _description(
    env_id: str, quality: str, info: dict[str, Any], ref_min_score: float | None, ref_max_score: float | None
) -> str:
    noise = (
        f"action noise (Gaussian sigma {info.get('noise_sigma', 0):g}, "
        f"random-action probability {info.get('random_prob', 0):g})"
    )
    target = info.get("target", {})
    text = {
        "random": "Uniform random actions.",
        "medium": f"Teacher {info['policy']} with {noise}.",
        "expert": f"Teacher {info['policy']}, expert_noise_sigma {info.get('expert_noise_sigma', 0):g}.",
        "medium-expert": f"First half: teacher {info['policy']} with {noise}; second half: the teacher alone.",
        "medium-replay": "Every transition, in order (random warm-up included), of stable-baselines3's SAC "
        f"{_sac_recipe(info)} trained online until its deterministic policy's normalised score reached "
        f"{target.get('normalized_score', 0):.1f}.",
    }[quality]
    text = f"D4RL-style {quality} dataset on {env_id}, {info['n_steps']} steps, seed {info['seed']}. {text}"
    if target:
        text += (
            f" Target normalised score {target['normalized_score']:.1f}; the {target['reached_by']} reached "
            f"{target['reached_normalized_score']:.1f}."
        )
    if ref_max_score is not None:
        text += f" Reference scores: random {ref_min_score:.2f}, expert {ref_max_score:.2f}."
    return text + " Made with sb3_moorl.datasets."

"""D4RL scores: the normalised score formula, a dataset's reference scores, and measuring them."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from sb3_moorl.datasets.rollouts import evaluate_teacher
from sb3_moorl.datasets.teachers import RandomTeacher, Teacher

if TYPE_CHECKING:
    import gymnasium as gym
    import minari

# Reference scores use a fixed seed, so that all datasets of one environment and teacher share them
REF_SEED = 12345


def normalized_score(returns: ArrayLike, ref_min_score: float, ref_max_score: float) -> np.ndarray:
    """
    D4RL normalised score, x100: 0 = random policy, 100 = expert.

    :param returns: Undiscounted episode return(s)
    :param ref_min_score: Mean return of a random policy
    :param ref_max_score: Mean return of an expert
    :return: The normalised score(s)
    """
    return 100.0 * (np.asarray(returns, dtype=np.float64) - ref_min_score) / (ref_max_score - ref_min_score)


def check_reference_scores(ref_min_score: float | None, ref_max_score: float | None, require_order: bool = True) -> None:
    """
    Refuse reference scores that give no normalised score (not finite, equal) or, given by hand, one upside down.

    :param ref_min_score: Mean return of a random policy (None: not given, not checked)
    :param ref_max_score: Mean return of an expert, above ``ref_min_score`` (None: not given, not checked)
    :param require_order: Refuse ``ref_min_score > ref_max_score``; False where they may be measured (an untrained
        teacher can be worse than random, and the collector warns about it)
    """
    given = [score for score in (ref_min_score, ref_max_score) if score is not None]
    if not all(isinstance(score, (int, float, np.integer, np.floating)) and not isinstance(score, bool) for score in given):
        raise TypeError(
            f"Reference scores must be numbers, got ref_min_score={ref_min_score!r}, ref_max_score={ref_max_score!r}"
        )
    if not all(np.isfinite(score) for score in given):
        raise ValueError(
            f"Reference scores must be finite numbers, got ref_min_score={ref_min_score}, ref_max_score={ref_max_score}"
        )
    if ref_min_score is None or ref_max_score is None:
        return
    if ref_min_score == ref_max_score:
        raise ValueError(
            f"ref_min_score and ref_max_score are both {ref_min_score}: normalised scores would divide by 0 (they must differ)"
        )
    if require_order and ref_min_score > ref_max_score:
        raise ValueError(
            f"ref_min_score {ref_min_score} (the random policy's return) is above ref_max_score {ref_max_score} (the "
            "expert's): swapped, or an expert worse than random? The normalised score is 0 at ref_min_score and 100 at "
            "ref_max_score."
        )


def target_return(ref_min_score: float, ref_max_score: float, fraction: float) -> float:
    """
    :param ref_min_score: Mean return of a random policy
    :param ref_max_score: Mean return of an expert
    :param fraction: The normalised score wanted, as a fraction of the expert's (D4RL medium: about 1/3)
    :return: The return whose normalised score is ``100 * fraction``
    """
    return ref_min_score + fraction * (ref_max_score - ref_min_score)


def read_reference_scores(dataset: minari.MinariDataset | Mapping[str, Any]) -> tuple[float, float] | None:
    """
    Read the D4RL reference scores (``ref_min_score``, ``ref_max_score``) of a dataset, from its metadata.

    :param dataset: A Minari dataset, or its metadata (``dataset.storage.metadata``)
    :return: ``(ref_min_score, ref_max_score)``, None when the metadata lacks one of them
    """
    metadata = dataset if isinstance(dataset, Mapping) else dataset.storage.metadata
    ref_min, ref_max = metadata.get("ref_min_score"), metadata.get("ref_max_score")
    if ref_min is None or ref_max is None:
        return None
    return float(ref_min), float(ref_max)


def get_reference_scores(dataset: minari.MinariDataset | str) -> tuple[float, float]:
    """
    Read the D4RL reference scores (``ref_min_score``, ``ref_max_score``) of a Minari dataset.

    :param dataset: A Minari dataset or a local dataset id
    :return: ``(ref_min_score, ref_max_score)``
    """
    from sb3_moorl.offline.loading import load_minari_dataset

    if isinstance(dataset, str):
        dataset = load_minari_dataset(dataset)  # an id not on disk: the error says how to get it
    scores = read_reference_scores(dataset)
    if scores is None:
        raise ValueError(f"Dataset {dataset.id!r} has no reference scores (ref_min_score / ref_max_score in its metadata)")
    return scores


def reference_scores(
    env: gym.Env,
    expert: Teacher | None,
    n_random_episodes: int = 100,
    n_expert_episodes: int = 10,
    seed: int = REF_SEED,
) -> tuple[float, float | None]:
    """
    Measure D4RL-style reference scores: mean return of a uniform random policy, and of the expert.

    :param env: The environment
    :param expert: The expert policy (None: no ``ref_max_score``)
    :param n_random_episodes: Episodes of the random policy
    :param n_expert_episodes: Episodes of the expert
    :param seed: Seed of the evaluation (fixed by default, so that datasets of one environment share the scores)
    :return: ``(ref_min_score, ref_max_score)``
    """
    ref_min = float(np.mean(evaluate_teacher(env, RandomTeacher(env.action_space), n_random_episodes, seed)))
    ref_max = None if expert is None else float(np.mean(evaluate_teacher(env, expert, n_expert_episodes, seed)))
    return ref_min, ref_max

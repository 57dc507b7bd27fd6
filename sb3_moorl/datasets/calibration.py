"""
Calibration of the medium data's noise: the action noise that brings a teacher down to a target normalised score.

The search is bounded and says when it missed (issue #16):

1. the grid of the chosen noise type (Gaussian sigma, or the probability eps of a uniform random action);
2. when the grid's returns do not bracket the target, the range of that noise type widened (stronger noise when
   every level scored above the target, weaker when every level scored below);
3. then the other noise type, its grid and its widened range;
4. then, when both were too weak, a mix: the strongest Gaussian sigma tried plus random actions (eps grid);

at most ``max_tries`` noise settings in all. As soon as two neighbouring levels of one noise type bracket the
target, the level interpolated between them is tried too, and the setting closest to the target is kept. The target
is reached when two settings bracket it, or when the closest setting scores within ``tolerance`` normalised points
of it; otherwise ``Calibration.reached`` is False and ``Calibration.error()`` names the closest setting and how to
go on.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_moorl.datasets.rollouts import evaluate_teacher
from sb3_moorl.datasets.scoring import check_reference_scores, normalized_score, target_return
from sb3_moorl.datasets.teachers import NoisyTeacher, Teacher

NOISE_TYPES = ("gaussian", "random")
DEFAULT_CALIBRATION_GRID = {
    "gaussian": (0.1, 0.2, 0.3, 0.4, 0.5, 0.75, 1.0),
    "random": (0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7),
}
# The default bound on the noise settings tried: enough for the grid, its widened range, the other noise type's
# grid and widened range, and the mix, with the default grids
DEFAULT_CALIBRATION_TRIES = 30
# Normalised points from the target within which the closest setting counts as reaching it without a bracket (the
# calibration's own noise: 5 episodes of Hopper differ by about that much)
DEFAULT_CALIBRATION_TOLERANCE = 5.0


class CalibrationError(ValueError):
    """Raised when no noise setting of the calibration reaches the target score."""


@dataclass
class CalibrationPoint:
    """
    One noise setting the calibration tried.

    :param noise_type: The family searched: ``"gaussian"`` (level: sigma), ``"random"`` (level: eps) or ``"mix"``
        (level: eps, on top of a fixed Gaussian sigma)
    :param level: The searched parameter
    :param noise_sigma: Gaussian action noise (in units of half the action range)
    :param random_prob: Probability of a uniform random action
    :param mean_return: Mean return over the calibration episodes
    :param normalized_score: Its D4RL normalised score (x100)
    :param stage: Which step of the search tried it: ``grid``, ``wider``, ``other noise``, ``other noise, wider``,
        ``mix`` or ``interpolated``
    """

    noise_type: str
    level: float
    noise_sigma: float
    random_prob: float
    mean_return: float
    normalized_score: float
    stage: str

    def describe(self) -> str:
        """:return: The setting as the CLI's options write it"""
        return f"--noise-sigma {self.noise_sigma:.3g} --random-prob {self.random_prob:.3g}"


@dataclass
class Calibration:
    """
    What the calibration tried and found.

    :param target_fraction: The normalised score wanted, as a fraction of the expert's
    :param target_return: The return of that score
    :param ref_min_score: Mean return of a random policy
    :param ref_max_score: Mean return of the expert
    :param max_tries: The bound on the noise settings searched
    :param tolerance: How far (in normalised points) from the target the closest setting may score and count as
        reaching it, when no two settings bracket the target
    :param points: Every setting tried, in order
    :param reached: Whether two settings bracketed the target, or the closest one is within ``tolerance`` of it
    """

    target_fraction: float
    target_return: float
    ref_min_score: float
    ref_max_score: float
    max_tries: int
    tolerance: float
    points: list[CalibrationPoint] = field(default_factory=list)
    reached: bool = False

    @property
    def target_score(self) -> float:
        """:return: The normalised score wanted (x100)"""
        return 100.0 * self.target_fraction

    @property
    def best(self) -> CalibrationPoint:
        """:return: The setting whose mean return is closest to the target"""
        return min(self.points, key=lambda point: abs(point.mean_return - self.target_return))

    def to_dict(self) -> dict[str, Any]:
        """:return: The calibration as stored in a dataset's metadata (JSON-serialisable)"""
        best = self.best
        return {
            "target_fraction": self.target_fraction,
            "target_return": self.target_return,
            "target_normalized_score": self.target_score,
            "reached": self.reached,
            "max_tries": self.max_tries,
            "tolerance": self.tolerance,
            "noise_sigma": best.noise_sigma,
            "random_prob": best.random_prob,
            "mean_return": best.mean_return,
            "normalized_score": best.normalized_score,
            "table": [asdict(point) for point in self.points],
        }

    def error(self) -> CalibrationError:
        """:return: The error that says the target was not reached, the closest setting, and how to go on"""
        best = self.best
        tried = ", ".join(_describe_levels(noise_type, points) for noise_type, points in _points_by_type(self.points).items())
        return CalibrationError(
            f"The noise calibration did not reach the target normalised score {self.target_score:.1f} "
            f"(mean return {self.target_return:.2f}, {self.target_fraction:.3g} of the way from the random policy's "
            f"{self.ref_min_score:.2f} to the expert's {self.ref_max_score:.2f}), nor came within {self.tolerance:g} "
            f"points of it, in {len(self.points)} tries ({tried}). "
            f"The closest setting is noise_sigma {best.noise_sigma:.3g}, random_prob {best.random_prob:.3g}: "
            f"mean return {best.mean_return:.2f}, normalised score {best.normalized_score:.1f}. "
            f"Accept it with `{best.describe()}` (noise_sigma=, random_prob=), change the target with "
            f"--target-fraction (target_fraction=; {best.normalized_score / 100:.2f} is what this setting reaches), "
            "or search more settings with --calibration-grid / --calibration-tries (or accept a wider "
            "--calibration-tolerance)."
        )


def _points_by_type(points: Sequence[CalibrationPoint]) -> dict[str, list[CalibrationPoint]]:
    by_type: dict[str, list[CalibrationPoint]] = {}
    for point in points:
        by_type.setdefault(point.noise_type, []).append(point)
    return by_type


def _describe_levels(noise_type: str, points: Sequence[CalibrationPoint]) -> str:
    """The range of levels tried, e.g. ``gaussian sigma 0.1-3``, ``mix: sigma 3 + eps 0.05-1``."""
    levels = [point.level for point in points]
    span = f"{min(levels):.3g}-{max(levels):.3g}"
    if noise_type == "gaussian":
        return f"gaussian sigma {span}"
    if noise_type == "random":
        return f"random eps {span}"
    return f"mix: sigma {points[0].noise_sigma:.3g} + eps {span}"


def noisy_teacher(expert: Teacher, action_space: gym.Space, noise_sigma: float, random_prob: float) -> NoisyTeacher:
    """
    :param expert: The teacher to perturb
    :param action_space: The environment's (Box) action space
    :param noise_sigma: Gaussian action noise
    :param random_prob: Probability of a uniform random action
    :return: The teacher with this noise
    """
    return NoisyTeacher(expert, action_space, noise_sigma=noise_sigma, random_prob=random_prob)


def _wider(noise_type: str, levels: Sequence[float], stronger: bool) -> list[float]:
    """Levels beyond those tried: stronger noise above the largest, or weaker below the smallest."""
    if not stronger:
        smallest = min(levels)
        return [smallest * factor for factor in (0.5, 0.25, 0.1)] if smallest > 0 else []
    largest = max(levels)
    if noise_type == "gaussian":
        # Clipped to the bounds: at sigma 3 (half ranges) the actions are nearly all at the bounds
        return [largest * factor for factor in (1.5, 2.0, 3.0)]
    # A probability: up to 1, the uniform random policy
    return [level for level in (largest + (1.0 - largest) / 2, 1.0) if level > largest]


def calibrate_noise(
    env: gym.Env,
    expert: Teacher,
    *,
    ref_min_score: float,
    ref_max_score: float,
    target_fraction: float = 1.0 / 3.0,
    noise_type: str = "gaussian",
    grid: Sequence[float] | None = None,
    n_episodes: int = 5,
    seed: int | None = None,
    refine: bool = True,
    max_tries: int = DEFAULT_CALIBRATION_TRIES,
    tolerance: float = DEFAULT_CALIBRATION_TOLERANCE,
    verbose: int = 0,
) -> Calibration:
    """
    Search the action noise whose mean return is closest to the target score (see the module's docstring): the
    grid, its widened range, the other noise type, a mix, then one level interpolated between the two neighbouring
    levels that bracket the target.

    :param env: The environment
    :param expert: The expert to perturb
    :param ref_min_score: Mean return of a random policy
    :param ref_max_score: Mean return of the expert
    :param target_fraction: Normalised score wanted, as a fraction of the expert's (D4RL medium: about 1/3)
    :param noise_type: Noise searched first: ``"gaussian"`` (sigma of clipped Gaussian action noise) or ``"random"``
        (probability eps of a uniform random action)
    :param grid: Levels of ``noise_type`` tried first (default: ``DEFAULT_CALIBRATION_GRID[noise_type]``)
    :param n_episodes: Episodes per noise setting
    :param seed: Seed of the evaluations (the same for every setting)
    :param refine: Also try the level interpolated between the two levels whose returns bracket the target
    :param max_tries: The most noise settings searched (the interpolated one comes on top)
    :param tolerance: Without a bracket, the closest setting still reaches the target when it scores within this
        many normalised points of it
    :param verbose: Print each setting's mean return
    :return: The settings tried, the closest one (``best``) and whether the target was reached (``reached``)
    """
    if noise_type not in NOISE_TYPES:
        raise ValueError(f"Unknown noise type {noise_type!r}, expected one of {NOISE_TYPES}")
    grid = DEFAULT_CALIBRATION_GRID[noise_type] if grid is None else grid
    if not grid:
        raise ValueError("Empty calibration grid")
    if any(level < 0 for level in grid) or (noise_type == "random" and any(level > 1 for level in grid)):
        raise ValueError(f"Invalid calibration grid {list(grid)}: sigma >= 0, eps in [0, 1]")
    if max_tries < 1:
        raise ValueError(f"max_tries must be positive, got {max_tries}")
    check_reference_scores(ref_min_score, ref_max_score, require_order=False)  # measured ones, maybe upside down
    target = target_return(ref_min_score, ref_max_score, target_fraction)
    calibration = Calibration(target_fraction, target, ref_min_score, ref_max_score, max_tries, tolerance)
    search = _NoiseSearch(env, expert, calibration, n_episodes, seed, verbose)
    other = NOISE_TYPES[1 - NOISE_TYPES.index(noise_type)]
    first = search.noise_type(noise_type, grid, "grid")
    points = first
    if _bracket(points, target) is None:
        points = search.noise_type(other, DEFAULT_CALIBRATION_GRID[other], "other noise")
    if _bracket(points, target) is None and first and points and search.too_weak(first) and search.too_weak(points):
        # Both noise types alone are too weak: random actions on top of the strongest Gaussian noise tried
        gaussian = first if noise_type == "gaussian" else points
        random_levels = list(DEFAULT_CALIBRATION_GRID["random"])
        random_levels += _wider("random", random_levels, stronger=True)
        points = search.levels("mix", random_levels, "mix", mix_sigma=max(point.level for point in gaussian))
    bracket = _bracket(points, target)
    calibration.reached = bracket is not None or abs(calibration.best.normalized_score - calibration.target_score) <= tolerance
    if bracket is not None and refine:
        point_a, point_b = bracket
        level = point_a.level + (target - point_a.mean_return) / (point_b.mean_return - point_a.mean_return) * (
            point_b.level - point_a.level
        )
        # noise_sigma is the fixed sigma of a mix (0 for random actions alone, and unused for Gaussian noise)
        search.evaluate(point_a.noise_type, level, point_a.noise_sigma, "interpolated")
    return calibration


class _NoiseSearch:
    """The evaluations of a calibration: each noise setting's mean return, appended to ``calibration.points``."""

    def __init__(
        self, env: gym.Env, expert: Teacher, calibration: Calibration, n_episodes: int, seed: int | None, verbose: int
    ):
        self.env = env
        self.expert = expert
        self.calibration = calibration
        self.n_episodes = n_episodes
        self.seed = seed
        self.verbose = verbose

    def evaluate(self, noise_type: str, level: float, mix_sigma: float, stage: str) -> None:
        """Evaluate one setting: ``level`` is sigma for ``gaussian``, eps (on top of ``mix_sigma``) otherwise."""
        calibration = self.calibration
        noise_sigma, random_prob = (level, 0.0) if noise_type == "gaussian" else (mix_sigma, level)
        teacher = noisy_teacher(self.expert, self.env.action_space, noise_sigma, random_prob)
        mean_return = float(np.mean(evaluate_teacher(self.env, teacher, self.n_episodes, self.seed)))
        score = float(normalized_score(mean_return, calibration.ref_min_score, calibration.ref_max_score))
        point = CalibrationPoint(noise_type, float(level), noise_sigma, random_prob, mean_return, score, stage)
        calibration.points.append(point)
        if self.verbose >= 1:
            print(
                f"  calibration ({stage}): sigma {noise_sigma:.3g}, eps {random_prob:.3g} -> mean return "
                f"{mean_return:.1f}, normalised score {score:.1f} (target {calibration.target_score:.1f})"
            )

    def levels(self, noise_type: str, levels: Sequence[float], stage: str, mix_sigma: float = 0.0) -> list[CalibrationPoint]:
        """Try the levels, within the bound on tries; return every point of this noise type, sorted by level."""
        for level in levels:
            if len(self.calibration.points) >= self.calibration.max_tries:
                break
            self.evaluate(noise_type, level, mix_sigma, stage)
        points = (point for point in self.calibration.points if point.noise_type == noise_type)
        return sorted(points, key=lambda point: point.level)

    def noise_type(self, noise_type: str, levels: Sequence[float], stage: str) -> list[CalibrationPoint]:
        """Try the levels of one noise type, then its widened range when they do not bracket the target."""
        points = self.levels(noise_type, levels, stage)
        if points and _bracket(points, self.calibration.target_return) is None:
            wider = _wider(noise_type, [point.level for point in points], stronger=self.too_weak(points))
            points = self.levels(noise_type, wider, f"{stage}, wider")
        return points

    def too_weak(self, points: Sequence[CalibrationPoint]) -> bool:
        """:return: Whether every point scored above the target (the noise is too weak)"""
        return all(point.normalized_score > self.calibration.target_score for point in points)


def _bracket(points: Sequence[CalibrationPoint], target: float) -> tuple[CalibrationPoint, CalibrationPoint] | None:
    """The first two neighbouring points (sorted by level) whose mean returns bracket the target."""
    for point_a, point_b in itertools.pairwise(points):
        low, high = sorted((point_a.mean_return, point_b.mean_return))
        if low <= target <= high and point_a.mean_return != point_b.mean_return:
            return point_a, point_b
    return None

"""
The medium data's noise calibration (issue #16): it widens the range, tries the other noise type and a mix until the
target is bracketed, and stops with a clear error when nothing reaches it.

The environments are ``conftest.ActionRewardEnv``: rewards of the action alone, 50 steps an episode, so that each
noise setting's score is known in closed form (see the comments) and the calibration is cheap.
"""

import numpy as np
import pytest
from conftest import ActionRewardEnv, push_right

from sb3_moorl.datasets import (
    COLLECTION_METADATA_KEY,
    CalibrationError,
    CallableTeacher,
    calibrate_noise,
    collect_dataset,
    dataset_exists,
    summarize_dataset,
)
from sb3_moorl.datasets.__main__ import main

# The random policy and the teacher on ActionRewardEnv (50 steps): "sign" 25 / 50, "edge" 5 / 50
REFS = {"sign": (25.0, 50.0), "edge": (5.0, 50.0)}
FAST = dict(ref_random_episodes=20, ref_episodes=1, progress=False, verbose=0)


def _calibrate(reward, **kwargs):
    ref_min, ref_max = REFS[reward]
    params = dict(ref_min_score=ref_min, ref_max_score=ref_max, n_episodes=10, seed=0)
    return calibrate_noise(ActionRewardEnv(reward), CallableTeacher(push_right), **{**params, **kwargs})


def test_gaussian_grid_too_weak_widens_the_range():
    # "sign": P(reward) = Phi(1 / sigma), 1/3 of the way from random (0.5) to the teacher (1) is 0.667: sigma 2.3
    calibration = _calibrate("sign")
    stages = [point.stage for point in calibration.points]
    assert stages == ["grid"] * 7 + ["grid, wider"] * 3 + ["interpolated"]
    grid = calibration.points[:7]
    assert all(point.normalized_score > calibration.target_score for point in grid)  # up to sigma 1: too weak
    assert [point.level for point in calibration.points[7:10]] == [1.5, 2.0, 3.0]
    assert calibration.reached
    best = calibration.best
    assert best.noise_type == "gaussian" and best.random_prob == 0.0
    assert 2.0 <= best.noise_sigma <= 3.0
    assert abs(best.normalized_score - calibration.target_score) < 8


def test_gaussian_cannot_reach_random_actions_can():
    # "edge": with Gaussian noise more than half of the steps keep abs(a) > 0.9 at any sigma (score > 50); with eps,
    # P(reward) = 1 - 0.9 eps, a score of 100 (1 - eps): the target 33.3 is eps 0.667
    calibration = _calibrate("edge")
    stages = [point.stage for point in calibration.points]
    assert stages == ["grid"] * 7 + ["grid, wider"] * 3 + ["other noise"] * 7 + ["interpolated"]
    gaussian = [point for point in calibration.points if point.noise_type == "gaussian"]
    assert len(gaussian) == 10 and min(point.normalized_score for point in gaussian) > 45
    assert calibration.reached
    best = calibration.best
    assert best.noise_type == "random" and best.noise_sigma == 0.0
    assert best.stage == "interpolated" and 0.6 < best.random_prob < 0.73
    assert abs(best.normalized_score - calibration.target_score) < 5


def test_collect_medium_reaches_the_target_and_says_so():
    dataset = collect_dataset(
        "sb3_moorl_tests/ActionEdge-v0",
        push_right,
        n_steps=2000,
        dataset_id="test/edge/medium-v0",
        quality="medium",
        calibration_episodes=10,
        **FAST,
    )
    info = dataset.storage.metadata[COLLECTION_METADATA_KEY]
    assert info["noise_sigma"] == 0.0 and 0.6 < info["random_prob"] < 0.73
    calibration = info["calibration"]
    assert calibration["reached"] and len(calibration["table"]) == 18
    assert {row["noise_type"] for row in calibration["table"]} == {"gaussian", "random"}
    summary = summarize_dataset(dataset)
    assert summary.target_normalized_score == pytest.approx(100 / 3)
    assert summary.reached_normalized_score == info["target"]["reached_normalized_score"] == calibration["normalized_score"]
    assert abs(summary.normalized_score - 100 / 3) < 6  # the data itself: 2000 steps at eps ~0.67
    text = str(summary)
    assert "target:           normalized score 33.3; the calibration (noise_sigma 0, random_prob 0.6" in text
    assert f"reached {summary.reached_normalized_score:.1f}" in text
    description = dataset.storage.metadata["description"]
    assert "Target normalised score 33.3" in description


def test_unreachable_target_stops_with_the_closest_setting():
    # ref_min_score -100: the target return is -50, below anything (returns are >= 0): no setting reaches it
    calibration = _calibrate("edge", ref_min_score=-100.0)
    assert not calibration.reached
    stages = [point.stage for point in calibration.points]
    # The whole bounded search: grid, wider, the other noise type and its wider range, a mix; no interpolation
    assert stages == ["grid"] * 7 + ["grid, wider"] * 3 + ["other noise"] * 7 + ["other noise, wider"] * 2 + ["mix"] * 9
    mix = [point for point in calibration.points if point.noise_type == "mix"]
    assert {point.noise_sigma for point in mix} == {3.0}  # the strongest Gaussian noise tried, plus random actions
    best = calibration.best
    assert best.mean_return == min(point.mean_return for point in calibration.points)
    message = str(calibration.error())
    assert f"--noise-sigma {best.noise_sigma:.3g} --random-prob {best.random_prob:.3g}" in message
    assert f"normalised score {best.normalized_score:.1f}" in message and "--target-fraction" in message
    # The bound on the tries holds
    assert len(_calibrate("edge", ref_min_score=-100.0, max_tries=5).points) == 5

    with pytest.raises(CalibrationError, match=r"did not reach the target normalised score 33\.3.*--noise-sigma"):
        collect_dataset(
            "sb3_moorl_tests/ActionEdge-v0",
            push_right,
            n_steps=100,
            dataset_id="test/edge/medium-v0",
            quality="medium",
            calibration_episodes=2,
            ref_min_score=-100.0,
            **FAST,
        )
    assert not dataset_exists("test/edge/medium-v0")


def test_cli_calibration_error(capsys):
    args = ["collect", "--env", "sb3_moorl_tests/ActionEdge-v0", "--policy", "random", "--quality", "random"]
    args += ["--steps", "100", "--id", "test/edge/random-v0", "--ref-max-score", "50", "--quiet"]
    main(args)  # the CLI's policy is a file: a random dataset only needs the reference scores
    assert dataset_exists("test/edge/random-v0")
    with pytest.raises(SystemExit) as error:
        main(["collect", "--env", "sb3_moorl_tests/ActionEdge-v0", "--quality", "medium", "--id", "test/edge/m-v0"])
    assert error.value.code == 2 and "needs a teacher policy" in capsys.readouterr().err


def test_calibration_arguments():
    with pytest.raises(ValueError, match="eps in"):
        _calibrate("edge", noise_type="random", grid=[0.5, 1.5])
    with pytest.raises(ValueError, match="max_tries"):
        _calibrate("edge", max_tries=0)
    with pytest.raises(ValueError, match="differ"):
        _calibrate("edge", ref_min_score=50.0)
    with pytest.raises(TypeError):
        calibrate_noise(ActionRewardEnv("edge"), CallableTeacher(push_right), 10.0)  # the old positional target_return
    # noise_type="random" first: the eps grid brackets the target at once
    calibration = _calibrate("edge", noise_type="random")
    assert [point.stage for point in calibration.points] == ["grid"] * 7 + ["interpolated"]
    assert np.isclose(calibration.best.random_prob, 2 / 3, atol=0.07)

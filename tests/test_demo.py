"""``make demo`` (``python -m sb3_moorl.demo``): its scripted expert, and the whole job end to end on a tiny budget."""

import os
from pathlib import Path

import gymnasium as gym
import minari
import numpy as np
import pytest

from sb3_moorl import MOORL
from sb3_moorl.demo import PendulumSwingUp, main


def test_scripted_expert_swings_up_and_balances() -> None:
    # The demo's dataset is "expert" only if the controller is one: a random policy scores about -1200 on
    # Pendulum-v1, the controller about -140 (its docstring)
    env = gym.make("Pendulum-v1")
    expert = PendulumSwingUp()
    returns = []
    for seed in range(3):
        observation, _ = env.reset(seed=seed)
        total, done = 0.0, False
        while not done:
            observation, reward, terminated, truncated, _ = env.step(expert(observation))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
        # balanced at the top at the end: cos(theta) near 1 and little angular velocity
        assert observation[0] > 0.99 and abs(observation[2]) < 0.5
    assert np.mean(returns) > -400.0


@pytest.mark.slow
def test_demo_runs_end_to_end(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    # The demo points Minari at its own store; monkeypatch puts the variable back after the test
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "elsewhere"))
    output = tmp_path / "demo_output"
    main(["--timesteps", "150", "--dataset-steps", "400", "--eval-episodes", "1", "--output", str(output)])

    printed = capsys.readouterr().out
    for step in ("== 1.", "== 2.", "== 3.", "== 4."):
        assert step in printed
    assert "MOORL" in printed and "normalised score" in printed

    # The dataset went to the demo's own store inside the output folder, nowhere else
    assert os.environ["MINARI_DATASETS_PATH"] == str(output / "minari")
    dataset = minari.load_dataset("local/pendulum/scripted-expert-v0")
    assert dataset.total_steps == 400
    assert not (tmp_path / "elsewhere").exists()

    # The saved model loads and acts, and it trained for the budget asked
    model = MOORL.load(output / "moorl_pendulum.zip")
    assert model.num_timesteps == 150
    action, _ = model.predict(np.zeros(3, dtype=np.float32), deterministic=True)
    assert action.shape == (1,) and -2.0 <= float(action[0]) <= 2.0

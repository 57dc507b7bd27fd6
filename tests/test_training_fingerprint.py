"""scripts/training_fingerprint.py: the check that a change leaves the training path bit-identical (issues #35, #37)."""

import importlib.util
import os

import gymnasium as gym
import pytest
from conftest import rollout_episodes, write_episodes

SCRIPT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "scripts", "training_fingerprint.py")


@pytest.fixture(scope="module")
def fingerprint():
    spec = importlib.util.spec_from_file_location("training_fingerprint", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow  # three rounds of three 400-step runs
def test_the_same_code_gives_the_same_lines(fingerprint, minari_store):
    first = fingerprint.training_fingerprints()
    assert [line.split(":")[0] for line in first] == ["moorl", "symmetric", "online-only"]
    assert len({line.split(", ")[0] for line in first}) == 3  # three training paths, three weight hashes
    assert fingerprint.training_fingerprints() == first
    # other sizes (--cells-scale takes the cells' 256) train other networks: every line changes
    other = fingerprint.training_fingerprints(width=16, batch_size=16)
    assert [line.split(":")[0] for line in other] == ["moorl", "symmetric", "online-only"]
    assert not set(other) & set(first)
    assert os.environ["MINARI_DATASETS_PATH"] == minari_store  # its temporary store is gone, the caller's is back


def test_the_buffer_line_changes_with_one_reward(fingerprint):
    env = gym.make("Pendulum-v1")
    episodes = rollout_episodes(env, n_episodes=2)
    write_episodes("test/fingerprint/a-v0", episodes, env.observation_space, env.action_space, env="Pendulum-v1")
    episodes[1]["rewards"][3] += 1e-3
    write_episodes("test/fingerprint/b-v0", episodes, env.observation_space, env.action_space, env="Pendulum-v1")
    line = fingerprint.buffer_fingerprint("test/fingerprint/a-v0", "Pendulum-v1")
    assert line == fingerprint.buffer_fingerprint("test/fingerprint/a-v0", "Pendulum-v1")
    other = fingerprint.buffer_fingerprint("test/fingerprint/b-v0", "Pendulum-v1")
    assert line.split(", ")[-1] != other.split(", ")[-1]

"""RL Zoo entry points: every entry of zoo_hyperparams/moorl.yml builds, train -> enjoy, Optuna search."""

import inspect
import os
import re
import subprocess
import sys
import warnings

import gymnasium as gym
import gymnasium_robotics
import minari
import numpy as np
import optuna
import pytest
import yaml
from conftest import rollout_episodes, write_episodes
from minari.data_collector import EpisodeBuffer
from rl_zoo3.hyperparams_opt import HYPERPARAMS_SAMPLER
from rl_zoo3.utils import ALGOS
from stable_baselines3.common.save_util import load_from_pkl
from stable_baselines3.common.utils import LinearSchedule

import sb3_moorl.zoo.enjoy
from sb3_moorl import MOORL
from sb3_moorl.zoo.enjoy import build_parser as build_enjoy_parser
from sb3_moorl.zoo.enjoy import run_enjoy, saved_dataset_id, saved_env_ids
from sb3_moorl.zoo.experiment import RunName, dataset_slug
from sb3_moorl.zoo.hyperparams import (
    ENTRY_KEYS,
    DatasetInfo,
    ZOO_KEYS,
    constructor_hyperparams,
    default_config_path,
    load_config,
    read_dataset_info,
    select_entry,
)
from sb3_moorl.zoo.registration import register_moorl
from sb3_moorl.zoo.train import prepare_experiment, run_train
from sb3_moorl.zoo.utils import parse_own_arguments

gym.register_envs(gymnasium_robotics)

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = load_config(default_config_path())
DATASET_KEYS = [key for key, entry in CONFIG.items() if "offline_dataset" in entry]
LEVELS = ["random", "medium", "medium-replay", "medium-expert", "expert"]
LOCOMOTION = [f"{env}/{level}" for env in ("halfcheetah", "hopper", "walker2d") for level in LEVELS]
ANTMAZE = ["umaze", "umaze-diverse", "medium-play", "medium-diverse", "large-play", "large-diverse"]
PAPER_DATASETS = [
    *[
        f"{'mujoco' if level in ('medium', 'expert') else 'local'}/{env}/{level}-v0"
        for env, level in (task.split("/") for task in LOCOMOTION)
    ],
    *[f"D4RL/antmaze/{maze}-v1" for maze in ANTMAZE],
    *[f"D4RL/{task}/expert-v2" for task in ("pen", "door", "hammer")],
]
PAPER_VALUES = {
    "batch_size": 256,
    "gamma": 0.99,
    "learning_rate": 3e-4,
    "tau": 0.005,
    "inner_steps": 4,
    "ent_coef": "auto",
    "target_entropy": "auto",
    "n_timesteps": 300_000,
}
QUICK = ["--seed", "0", "--verbose", "0"]
REF_DATASET = "test/pendulum/ref-v0"


@pytest.fixture(autouse=True)
def in_tmp_path(tmp_path, monkeypatch):
    """Run in a temporary folder: MuJoCo writes MUJOCO_LOG.TXT to the working directory."""
    monkeypatch.chdir(tmp_path)


@pytest.fixture
def ref_dataset() -> minari.MinariDataset:
    """A small Pendulum-v1 dataset with D4RL reference scores (for the normalised score)."""
    env = gym.make("Pendulum-v1")
    buffers = [EpisodeBuffer(id=i, **episode) for i, episode in enumerate(rollout_episodes(env, n_episodes=3))]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # Minari's reminders of unset metadata
        return minari.create_dataset_from_buffers(
            REF_DATASET, buffers, env="Pendulum-v1", ref_min_score=-1400.0, ref_max_score=-150.0, data_format="hdf5"
        )


def write_stand_in(dataset_id: str, env_id: str) -> None:
    """A tiny random-policy dataset of ``env_id``'s spaces under the id of a dataset that is not on disk."""
    env = gym.wrappers.TimeLimit(gym.make(env_id), max_episode_steps=5)
    write_episodes(dataset_id, rollout_episodes(env, n_episodes=2), env.observation_space, env.action_space, env=env_id)


# ---------------------------------------------------------------- the hyperparameter file


def test_entry_keys_are_arguments():
    arguments = set(inspect.signature(MOORL.__init__).parameters) - {"self", "env", "_init_setup_model"}
    for key, entry in CONFIG.items():
        unknown = set(entry) - arguments - ZOO_KEYS - ENTRY_KEYS
        assert not unknown, f"{key}: {sorted(unknown)} are neither MOORL arguments nor RL Zoo keys"


def test_paper_tasks():
    local_tasks = ("pendulum", "mountaincar", "pointmaze")
    assert sorted(PAPER_DATASETS) == sorted(key for key in DATASET_KEYS if key.split("/")[1] not in local_tasks)
    assert len(PAPER_DATASETS) == 24
    for key in [*PAPER_DATASETS, "default"]:
        entry = CONFIG[key]
        assert {name: entry[name] for name in PAPER_VALUES} == PAPER_VALUES, key
        assert entry["policy_kwargs"]["net_arch"] == [256, 256]
    for maze in ANTMAZE:
        entry = CONFIG[f"D4RL/antmaze/{maze}-v1"]
        assert entry["policy"] == "MultiInputPolicy"
        assert (entry["clipped_double_q"], entry["entropy_backup"], entry["reward_shift"]) == (False, False, -1.0)
    assert "clipped_double_q" not in CONFIG["mujoco/hopper/medium-v0"]


@pytest.mark.parametrize("key", DATASET_KEYS)
def test_dataset_entries_name_their_dataset_and_env(key):
    entry = CONFIG[key]
    assert entry["offline_dataset"] == key
    assert entry["env"] in gym.registry
    # The environment has an entry too, for the other datasets of that environment
    assert entry["env"] in CONFIG


DATASET_ENVS = sorted({CONFIG[key]["env"] for key in DATASET_KEYS})


@pytest.mark.parametrize("env_id", DATASET_ENVS)
def test_unknown_dataset_of_a_known_env(env_id, tmp_path):
    """Any other dataset of an environment with dataset entries gets the environment's entry, and trains (#15)."""
    dataset_id = f"someone/{env_id.lower()}/unknown-v0"
    write_stand_in(dataset_id, env_id)
    key, entry = select_entry(CONFIG, dataset_id, env_id)
    assert key == env_id
    assert entry["policy"] == next(CONFIG[k]["policy"] for k in DATASET_KEYS if CONFIG[k]["env"] == env_id)
    manager = run_train(["--dataset", dataset_id, "-n", "1", "--eval-freq", "-1", "-f", str(tmp_path), *QUICK])
    assert manager is not None


def test_conf_file_as_rl_zoo_reads_it(pendulum_dataset, tmp_path, monkeypatch):
    """-conf: a YAML file, a Python file defining `hyperparams`, or an importable module (RL Zoo's three forms)."""
    entries = {"Pendulum-v1": {"policy": "MlpPolicy", "n_timesteps": 1000, "inner_steps": 2}}
    (tmp_path / "moorl_conf.py").write_text(f"hyperparams = {entries!r}\n")
    with open(tmp_path / "moorl_conf.yml", "w") as file:
        yaml.safe_dump(entries, file)
    monkeypatch.syspath_prepend(str(tmp_path))
    for conf in (str(tmp_path / "moorl_conf.py"), str(tmp_path / "moorl_conf.yml"), "moorl_conf"):
        experiment = prepare_experiment(["--dataset", "test/pendulum/random-v0", "-conf", conf])
        assert experiment.entry_key == "Pendulum-v1" and experiment.hyperparams["inner_steps"] == 2, conf
    (tmp_path / "empty_conf.py").write_text("settings = {}\n")
    with pytest.raises(ValueError, match=r"must define a dictionary `hyperparams`"):
        prepare_experiment(["--dataset", "test/pendulum/random-v0", "-conf", str(tmp_path / "empty_conf.py")])


def test_select_entry():
    assert select_entry(CONFIG, "mujoco/hopper/medium-v0", "Hopper-v5")[0] == "mujoco/hopper/medium-v0"
    assert select_entry(CONFIG, "local/hopper/medium-v0", "Hopper-v5")[0] == "Hopper-v5"
    assert select_entry(CONFIG, "local/other/data-v0", "InvertedPendulum-v5")[0] == "default"
    _, entry = select_entry(CONFIG, "D4RL/antmaze/umaze-v1", None)
    entry["policy_kwargs"]["net_arch"].append(1)  # a copy: the anchors' shared blocks are untouched
    assert CONFIG["AntMaze_Medium-v4"]["policy_kwargs"]["net_arch"] == [256, 256]


def test_constructor_hyperparams():
    import torch as th

    hyperparams = constructor_hyperparams({"meta_learning_rate": "lin_0.5", "meta_optimizer_class": "torch.optim.Adam"})
    assert isinstance(hyperparams["meta_learning_rate"], LinearSchedule)
    assert hyperparams["meta_learning_rate"](1.0) == 0.5 and hyperparams["meta_learning_rate"](0.0) == 0.0
    assert hyperparams["meta_optimizer_class"] is th.optim.Adam
    with pytest.raises(ValueError, match="meta_learning_rate must be a number or 'lin_<start>'"):
        constructor_hyperparams({"meta_learning_rate": "cosine_1.0"})
    # the inner learning rates too, for callers outside RL Zoo (which converts learning_rate itself)
    hyperparams = constructor_hyperparams({"learning_rate": "lin_3e-4", "ent_coef_learning_rate": "lin_1e-4"})
    assert hyperparams["learning_rate"](0.5) == pytest.approx(1.5e-4)
    assert hyperparams["ent_coef_learning_rate"](1.0) == pytest.approx(1e-4)


def _default_env() -> str:
    return next(env for env in ("InvertedPendulum-v5", "MountainCarContinuous-v0", "Pendulum-v1") if env not in CONFIG)


@pytest.mark.parametrize("key", list(CONFIG))
def test_entry_builds(key, tmp_path):
    """Every entry goes through the train command and builds a model; dataset entries read a stand-in dataset."""
    entry = CONFIG[key]
    if "offline_dataset" in entry:
        write_stand_in(key, entry["env"])
        target = ["--dataset", key]
    else:
        target = ["--env", _default_env() if key == "default" else key]
    # One step: the offline dataset is read and checked against the environment, learning has not started
    manager = run_train([*target, "-n", "1", "--eval-freq", "-1", "-f", str(tmp_path), *QUICK])
    assert manager is not None
    model_path = os.path.join(manager.save_path, f"{manager.env_name}.zip")
    assert saved_dataset_id(model_path) == entry.get("offline_dataset")
    model = MOORL.load(model_path)
    assert model.inner_steps == entry["inner_steps"] and model.batch_size == entry["batch_size"]
    assert model.clipped_double_q == entry.get("clipped_double_q", True)
    assert model.policy_class is MOORL.policy_aliases[entry["policy"]]
    # the entry's other plain settings reach the model (AntMaze: entropy_backup, reward_shift)
    for name in ("entropy_backup", "reward_scale", "reward_shift", "sampling_mode", "offline_ratio", "gamma", "tau"):
        if name in entry:
            assert getattr(model, name) == entry[name], (key, name)


def test_continue_with_trained_agent_follows_one_schedule(pendulum_dataset, tmp_path):
    """``-i``: the run goes on from its num_timesteps, on the meta step's horizon (issue #14)."""
    common = ["--dataset", "test/pendulum/random-v0", "--eval-freq", "-1", "-f", str(tmp_path), *QUICK]
    params = ["-params", "learning_starts:50", "batch_size:16", "meta_horizon:300"]
    first = run_train([*common, "-n", "100", *params, "--save-replay-buffer"])
    assert first is not None
    saved = os.path.join(first.save_path, f"{first.env_name}.zip")
    # saves during learn() (the best model, a checkpoint) must not store the continuation's partial (issue #18 review)
    mid_run_saves = ["--eval-freq", "50", "--eval-episodes", "1", "--save-freq", "50"]
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        second = run_train([*common, "-n", "100", *params, "-i", saved, "--save-replay-buffer", *mid_run_saves])
    assert not [warning for warning in said if "differ from the model's" in str(warning.message)]  # the same entry
    assert second is not None and second.save_path != first.save_path
    # RL Zoo read the first run's buffer (saved compact, its filled rows only) and went on filling it
    first_buffer = load_from_pkl(os.path.join(first.save_path, "replay_buffer.pkl"))
    second_buffer = load_from_pkl(os.path.join(second.save_path, "replay_buffer.pkl"))
    assert first_buffer.pos == 100 and second_buffer.pos == 200
    assert np.array_equal(second_buffer.observations[:100], first_buffer.observations[:100])
    model = MOORL.load(os.path.join(second.save_path, f"{second.env_name}.zip"))
    # 100 more steps after the first 100 (RL Zoo alone would restart at 0), the meta step at 1 - 200 / 300
    assert model.num_timesteps == 200 and model.meta_step_horizon == 300
    assert model.meta_optimizer is not None
    assert model.meta_optimizer.param_groups[0]["lr"] == pytest.approx(1 - 200 / 300)
    assert "learn" not in vars(model)
    # the saves made during learn() are plain models on the same schedule
    checkpoints = sorted(name for name in os.listdir(second.save_path) if name.startswith("rl_model_"))
    assert checkpoints and os.path.exists(os.path.join(second.save_path, "best_model.zip"))
    checkpoint = MOORL.load(os.path.join(second.save_path, checkpoints[-1]))
    assert checkpoint.num_timesteps > 100 and "learn" not in vars(checkpoint)

    # -i with --env, as RL Zoo users type it: the run goes on with the model's dataset, under its run name
    env_only = ["--env", "Pendulum-v1", "--eval-freq", "-1", "-f", str(tmp_path), *QUICK]
    third = run_train([*env_only, "-n", "20", *params, "-i", os.path.join(second.save_path, f"{second.env_name}.zip")])
    assert third is not None and third.dataset_id == "test/pendulum/random-v0"
    assert os.path.basename(third.save_path).startswith("Pendulum-v1__test-pendulum-random-v0_")


def test_continuing_keeps_the_subset_and_names_what_the_entry_changes(pendulum_dataset, tmp_path):
    """RL Zoo's -i loads the model with the entry's hyperparameters: said, not silent; the model's episodes are kept."""
    _, part = minari.split_dataset(pendulum_dataset, sizes=[2, 1], seed=0)
    first = MOORL("MlpPolicy", "Pendulum-v1", offline_dataset=part, inner_steps=2, learning_starts=10, batch_size=16)
    first.learn(20)
    first_model = str(tmp_path / "first" / "model.zip")
    first.save(first_model)
    params = ["-params", "learning_starts:10", "batch_size:16", "meta_horizon:100"]
    changed = r"differ from the model's: .*inner_steps=4 \(the model's: 2\).*To keep the model's, pass them with -params"
    with pytest.warns(UserWarning, match=changed) as said:
        manager = run_train(["-n", "20", "--eval-freq", "-1", "-f", str(tmp_path), *QUICK, *params, "-i", first_model])
    assert manager is not None
    message = next(str(warning.message) for warning in said if "differ from the model's" in str(warning.message))
    assert "batch_size" not in message and "target_entropy" not in message  # the same, and 'auto' as saved
    continued = MOORL.load(os.path.join(manager.save_path, f"{manager.env_name}.zip"))
    assert continued.inner_steps == 4 and continued.offline_dataset_id == "test/pendulum/random-v0"
    assert continued.offline_dataset_episodes == first.offline_dataset_episodes and part.total_episodes == 1


def test_continuing_an_online_only_run(tmp_path):
    """A model without a dataset (an environment's entry that names none) goes on without one."""
    common = ["--env", "Pendulum-v1", "-n", "20", "--eval-freq", "-1", "-f", str(tmp_path), *QUICK]
    params = ["-params", "learning_starts:10", "batch_size:16"]
    first = run_train([*common, *params])
    assert first is not None and first.dataset_id is None
    second = run_train([*common, "-i", os.path.join(first.save_path, f"{first.env_name}.zip"), *params])
    assert second is not None and MOORL.load(os.path.join(second.save_path, f"{second.env_name}.zip")).num_timesteps == 40


def test_eval_env_kwargs_go_on_top_of_the_training_ones(pendulum_dataset, tmp_path):
    """--eval-env-kwargs changes the evaluation environment, without dropping the task's arguments (RL Zoo replaces)."""
    common = ["--dataset", "test/pendulum/random-v0", "-n", "20", "-params", "learning_starts:10", "-f", str(tmp_path)]
    manager = run_train([*common, "--env-kwargs", "g:9.0", "--eval-env-kwargs", "max_episode_steps:100", *QUICK])
    assert manager is not None
    assert manager.env_kwargs == {"g": 9.0} and manager.eval_env_kwargs == {"g": 9.0, "max_episode_steps": 100}
    manager = run_train([*common, "--env-kwargs", "g:9.0", *QUICK])
    assert manager is not None and manager.eval_env_kwargs == {"g": 9.0}


def test_continuing_a_normalised_run_keeps_normalising(pendulum_dataset, tmp_path):
    """-i without `normalize` repeated: the continuation saves its VecNormalize statistics and records `normalize`."""
    common = ["--dataset", "test/pendulum/random-v0", "--eval-freq", "-1", "-f", str(tmp_path), *QUICK]
    params = ["-params", "learning_starts:20", "batch_size:16", "meta_horizon:100"]
    first = run_train([*common, "-n", "40", *params, "normalize:True"])
    assert first is not None and os.path.isfile(os.path.join(first.params_path, "vecnormalize.pkl"))
    second = run_train([*common, "-n", "20", *params, "-i", os.path.join(first.save_path, f"{first.env_name}.zip")])
    assert second is not None and second.normalize
    assert os.path.isfile(os.path.join(second.params_path, "vecnormalize.pkl"))
    with open(os.path.join(second.params_path, "config.yml")) as file:
        assert dict(yaml.load(file, Loader=yaml.UnsafeLoader))["normalize"] is True


# ---------------------------------------------------------------- registration and naming


def test_registration():
    register_moorl()
    assert ALGOS["moorl"] is MOORL
    hyperparams = HYPERPARAMS_SAMPLER["moorl"](optuna.trial.FixedTrial(_FIXED_TRIAL), 1, 1, {})
    assert hyperparams["batch_size"] == 64 and hyperparams["gamma"] == pytest.approx(0.99)
    assert hyperparams["policy_kwargs"] == {"net_arch": [256, 256]}
    assert hyperparams["meta_learning_rate"](1.0) == 0.5
    MOORL("MlpPolicy", "Pendulum-v1", **hyperparams)


_FIXED_TRIAL = {
    "inner_steps": 2,
    "learning_rate": 1e-3,
    "meta_lr_start": 0.5,
    "batch_size_pow": 6,
    "tau": 0.01,
    "one_minus_gamma": 0.01,
    "offline_ratio": 0.5,
    "net_arch": "medium",
}


def test_run_name():
    name = RunName("Hopper-v5", "mujoco/hopper/medium-v0")
    assert name == "Hopper-v5__mujoco-hopper-medium-v0" and name.gym_id == "Hopper-v5"
    assert RunName("ALE/Pong-v5") == "ALE-Pong-v5" and RunName("ALE/Pong-v5").gym_id == "ALE/Pong-v5"
    assert dataset_slug("D4RL/pen/expert-v2") == "D4RL-pen-expert-v2"


def test_experiment_from_dataset(pendulum_dataset):
    experiment = prepare_experiment(["--dataset", "test/pendulum/random-v0", "-n", "10"])
    assert experiment.env_id == "Pendulum-v1"  # recovered from the dataset
    assert experiment.entry_key == "Pendulum-v1"  # no entry for the dataset: the environment's
    assert experiment.hyperparams["offline_dataset"] == "test/pendulum/random-v0"
    assert experiment.argv[:2] == ["-n", "10"] and experiment.argv[-4:-2] == ["--env", "Pendulum-v1"]
    # Neither the dataset nor its environment has an entry: `default`
    env = gym.make("InvertedPendulum-v5", max_episode_steps=20)
    write_episodes("test/inverted/random-v0", rollout_episodes(env, 1), env.observation_space, env.action_space, env=env)
    assert prepare_experiment(["--dataset", "test/inverted/random-v0"]).entry_key == "default"
    # A dataset that is not stored locally: an error before RL Zoo makes a run folder (and before any advice to pass
    # --env for an id without an entry), unless training downloads it
    for dataset_id in ("D4RL/pen/expert-v2", "nobody/nothing/missing-v0"):
        with pytest.raises(FileNotFoundError, match=rf"'{dataset_id}' is not in the local.*check the id.*minari download"):
            prepare_experiment(["--dataset", dataset_id])
    with pytest.raises(FileNotFoundError, match=r"check the id, build it \(`python -m sb3_moorl\.datasets collect") as raised:
        prepare_experiment(["--dataset", "local/nothing/missing-v0"])
    assert "download" not in str(raised.value).replace("not downloaded", "")
    with pytest.raises(FileNotFoundError, match=r"check the id, build it"):  # not left to a download that cannot work
        prepare_experiment(["--dataset", "local/nothing/missing-v0", "-params", "download_dataset:True"])
    # downloading (-params, abbreviated as RL Zoo's parser allows): its entry gives its env
    for flag in ("-params", "--hyper"):
        with pytest.warns(UserWarning, match="not in the local Minari store"):
            download = ["--dataset", "D4RL/pen/expert-v2", flag, "download_dataset:True"]
            assert prepare_experiment(download).env_id == "AdroitHandPen-v1"


def test_a_continued_model_that_downloads_its_dataset(tmp_path):
    """-i on a model saved with download_dataset=True: its dataset may be missing, it is downloaded at learn()."""
    model = MOORL("MlpPolicy", "Pendulum-v1", offline_dataset="nobody/pendulum/missing-v0", download_dataset=True)
    model.save(tmp_path / "model.zip")
    experiment = prepare_experiment(["--env", "Pendulum-v1", "-i", str(tmp_path / "model.zip")])
    assert experiment.dataset_id == "nobody/pendulum/missing-v0" and experiment.dataset is None
    plain = MOORL("MlpPolicy", "Pendulum-v1", offline_dataset="nobody/pendulum/missing-v0")
    plain.save(tmp_path / "plain.zip")
    with pytest.raises(FileNotFoundError, match="not in the local Minari store"):
        prepare_experiment(["--env", "Pendulum-v1", "-i", str(tmp_path / "plain.zip")])


def test_a_model_path_of_i_that_is_no_model_is_named(tmp_path):
    """Not "give the experiment's --dataset" (the path was dropped), nor zipfile's traceback."""
    cases = ((tmp_path / "missing.zip", FileNotFoundError, "does not exist"), (tmp_path, ValueError, "is not a .zip"))
    for path, error, said in cases:
        with pytest.raises(error, match=rf"-i {re.escape(str(path))}: {said}.* RL Zoo continues a run from its model, e\.g\."):
            prepare_experiment(["-i", str(path)])
    (tmp_path / "garbage.zip").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=r"garbage\.zip is not a model saved by SB3: it is not a zip file"):
        prepare_experiment(["-i", str(tmp_path / "garbage.zip")])


def test_environment_arguments_from_dataset():
    """The agent acts in the dataset's evaluation environment (D4RL AntMaze: the task's goal), with its arguments."""
    env = gym.make("PointMaze_UMaze-v3")
    eval_env = gym.make("PointMaze_UMaze-v3", continuing_task=False, max_episode_steps=50)
    buffers = [EpisodeBuffer(id=0, **rollout_episodes(eval_env, 1)[0])]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # Minari's reminders of unset metadata
        minari.create_dataset_from_buffers("test/pointmaze/args-v0", buffers, env=env, eval_env=eval_env, data_format="hdf5")
    info = read_dataset_info("test/pointmaze/args-v0")
    assert info is not None and info.env_id == "PointMaze_UMaze-v3"
    assert info.env_kwargs == {"continuing_task": False, "max_episode_steps": 50}
    experiment = prepare_experiment(["--dataset", "test/pointmaze/args-v0", "--env-kwargs", "reward_type:'dense'"])
    assert experiment.entry_key == "PointMaze_UMaze-v3"  # the environment's entry: MultiInputPolicy (issue #15)
    assert experiment.hyperparams["policy"] == "MultiInputPolicy"
    assert experiment.hyperparams["env_kwargs"] == {"continuing_task": False, "max_episode_steps": 50, "reward_type": "dense"}
    # RL Zoo's -params env_kwargs replaces the entry's: refused where it would drop the dataset's task, named
    with pytest.raises(ValueError, match=r"would drop continuing_task, max_episode_steps of dataset.*--env-kwargs"):
        prepare_experiment(["--dataset", "test/pointmaze/args-v0", "-params", "env_kwargs:dict(reward_type='dense')"])
    given = "env_kwargs:dict(continuing_task=False, max_episode_steps=50, reward_type='dense')"
    prepare_experiment(["--dataset", "test/pointmaze/args-v0", "-params", given])  # all of them: not refused


def test_another_dataset_in_params_is_refused(pendulum_dataset, ref_dataset):
    """-params offline_dataset: the run would be named and scored after one dataset and train on another."""
    with pytest.raises(ValueError, match=rf"offline_dataset:'{REF_DATASET}' is not the experiment's dataset.*--dataset"):
        prepare_experiment(["--dataset", "test/pendulum/random-v0", "-params", f"offline_dataset:'{REF_DATASET}'"])
    with pytest.raises(ValueError, match=r"is not the experiment's dataset \(None\)"):
        prepare_experiment(["--env", "Pendulum-v1", "-params", f"offline_dataset:'{REF_DATASET}'"])
    same = prepare_experiment(["--dataset", REF_DATASET, "-params", f"offline_dataset:'{REF_DATASET}'"])
    assert same.dataset_id == REF_DATASET


@pytest.mark.parametrize(
    ("argv", "said"),
    [
        (["--dataset", "test/pendulum/random-v0", "--conf", "mine.yml"], "--conf abbreviates --conf-file, which moorl-train"),
        (["--env", "Pendulum-v1", "--d", "cuda"], "--d abbreviates --dataset"),  # RL Zoo's --device
        (["--dataset", "test/pendulum/random-v0", "--env-k", "g:9"], "--env-k abbreviates --env-kwargs"),
    ],
)
def test_abbreviations_of_the_options_read_here_are_refused(pendulum_dataset, capsys, argv, said):
    """RL Zoo would expand `--conf` and then read the -conf moorl-train hands it: the user's file silently unused."""
    with pytest.raises(SystemExit) as error:
        prepare_experiment(argv)
    assert error.value.code == 2 and said in capsys.readouterr().err
    with pytest.raises(SystemExit):
        run_enjoy(["--exp", "3", "--dataset", "test/pendulum/random-v0"])
    assert "--exp abbreviates --exp-id, which moorl-enjoy reads itself" in capsys.readouterr().err
    # RL Zoo's own options, in full or abbreviated, go to RL Zoo's parser
    args, rest = parse_own_arguments(
        build_enjoy_parser(), ["--exp-id", "3", "--no-render", "--env-kwargs", "g:9", "--dev", "cpu"]
    )
    assert args.exp_id == 3 and rest == ["--no-render", "--env-kwargs", "g:9", "--dev", "cpu"]


def test_help(capsys):
    with pytest.raises(SystemExit) as exit_info:
        run_train(["-h"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    assert "--dataset" in out and "--n-trials" in out


# ---------------------------------------------------------------- train -> saved model -> enjoy


def test_train_then_enjoy(ref_dataset, tmp_path, monkeypatch, capsys):
    manager = run_train(
        [
            "--dataset",
            REF_DATASET,
            *["-n", "300", "-params", "learning_starts:50", "batch_size:32", "policy_kwargs:dict(net_arch=[64, 64])"],
            *["--eval-freq", "150", "--eval-episodes", "1", "-f", str(tmp_path), *QUICK],
        ]
    )
    assert manager is not None
    run = os.path.join(str(tmp_path), "moorl", "Pendulum-v1__test-pendulum-ref-v0_1")
    assert manager.save_path == run
    assert os.path.isfile(os.path.join(run, "Pendulum-v1__test-pendulum-ref-v0.zip"))
    evaluations = np.load(os.path.join(run, "evaluations.npz"))
    assert evaluations["mean_normalized_scores"].shape == (2,)  # NormalizedScoreEvalCallback

    result = run_enjoy(["--dataset", REF_DATASET, "-f", str(tmp_path), "--no-render", "-n", "400", "--verbose", "0"])
    assert result is not None and result.dataset_id == REF_DATASET
    assert len(result.episode_returns) == 2
    # loaded for inference, as RL Zoo loads SAC: a one-row replay buffer, not the saved 1M
    assert isinstance(result.model, MOORL) and result.model.replay_buffer is not None
    assert result.model.replay_buffer.buffer_size == 1
    expected = 100 * (np.array(result.episode_returns) + 1400) / 1250
    np.testing.assert_allclose(result.normalized_scores, expected)

    # --env without --dataset, where every run of the env has a dataset: the error names the datasets
    with pytest.raises(SystemExit):
        run_enjoy(["--env", "Pendulum-v1", "-f", str(tmp_path), "--no-render", "-n", "10"])
    assert f"pass --dataset {REF_DATASET}" in capsys.readouterr().err
    # The run's own environment (its args.yml) comes before the dataset's
    other_env = DatasetInfo(REF_DATASET, env_id="CartPole-v1", env_kwargs={}, ref_min_score=None, ref_max_score=None)
    with monkeypatch.context() as patch:
        patch.setattr(sb3_moorl.zoo.enjoy, "read_dataset_info", lambda dataset_id: other_env)
        result = run_enjoy(["--dataset", REF_DATASET, "-f", str(tmp_path), "--no-render", "-n", "200", "--verbose", "0"])
    assert result is not None and result.model_path.startswith(run) and len(result.episode_returns) == 1

    # Without the dataset on disk: the environment comes from the run's saved arguments, no normalised score
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "empty"))
    result = run_enjoy(["--dataset", REF_DATASET, "-f", str(tmp_path), "--no-render", "-n", "200", "--verbose", "0"])
    assert result is not None and len(result.episode_returns) == 1 and result.normalized_scores is None


def _fake_run(folder, env_id: str, dataset_id: str, run_id: int) -> None:
    name = f"{env_id}__{dataset_slug(dataset_id)}"
    params = folder / "moorl" / f"{name}_{run_id}" / name
    params.mkdir(parents=True)
    (params / "args.yml").write_text(yaml.safe_dump({"env": env_id, "dataset": dataset_id}))


def test_enjoy_finds_the_environment_of_a_datasets_runs(tmp_path, capsys):
    """Run ids are numbered per environment: the runs of a dataset are grouped by environment before one is chosen."""
    for run_id in (1, 2, 3):
        _fake_run(tmp_path, "Pendulum-v1", "test/elsewhere-v0", run_id)
    _fake_run(tmp_path, "MountainCarContinuous-v0", "test/elsewhere-v0", 1)
    _fake_run(tmp_path, "Pendulum-v1", "test/alone-v0", 1)
    folder = str(tmp_path)
    assert saved_env_ids(folder, "moorl", "test/elsewhere-v0") == ["MountainCarContinuous-v0", "Pendulum-v1"]
    assert saved_env_ids(folder, "moorl", "test/alone-v0") == ["Pendulum-v1"]
    assert saved_env_ids(folder, "moorl", "test/none-v0") == []
    # not stored locally, runs on two environments: --env is asked for, before any model is looked for
    with pytest.raises(SystemExit):
        run_enjoy(["--dataset", "test/elsewhere-v0", "-f", folder, "--exp-id", "1", "--no-render"])
    assert "has runs on several environments (MountainCarContinuous-v0, Pendulum-v1): pass --env" in capsys.readouterr().err


# ---------------------------------------------------------------- hyperparameter search

# A tiny search: 100 steps (10 meta-iterations) per trial, one evaluation episode
BUDGET = ["-params", "learning_starts:90", "--eval-episodes", "1", "--n-evaluations", "1"]
BUDGET += ["--sampler", "random", "--pruner", "none"]
OPTIMIZE = ["-optimize", "-n", "100", *BUDGET, "--no-optim-plots"]


def test_optimize_two_trials(pendulum_dataset, tmp_path):
    storage = f"sqlite:///{tmp_path / 'optuna' / 'study.db'}"  # a folder that does not exist yet, as in docs/zoo.md
    args = ["--dataset", "test/pendulum/random-v0", *OPTIMIZE, "--storage", storage, "--study-name", "moorl-test"]
    run_train([*args, "--n-trials", "2", "-f", str(tmp_path), *QUICK])
    study = optuna.load_study(storage=storage, study_name="moorl-test")
    assert [trial.state for trial in study.trials] == [optuna.trial.TrialState.COMPLETE] * 2
    sampled = {"inner_steps", "learning_rate", "meta_lr_start", "batch_size_pow", "tau", "offline_ratio", "net_arch"}
    assert sampled <= set(study.best_params)
    reports = [name for name in os.listdir(tmp_path / "moorl") if name.startswith("report_Pendulum-v1__test-pendulum")]
    assert any(name.endswith(".csv") for name in reports)

    # Train with a trial's hyperparameters (RL Zoo's --trial-id, converted by HYPERPARAMS_CONVERTER["moorl"])
    trained = study.trials[1].params
    manager = run_train(
        [
            *["--dataset", "test/pendulum/random-v0", "-n", "100", "-params", "learning_starts:90", "--eval-freq", "-1"],
            *["--storage", storage, "--study-name", "moorl-test", "--trial-id", "1", "-f", str(tmp_path), *QUICK],
        ]
    )
    assert manager is not None
    model = MOORL.load(os.path.join(manager.save_path, f"{manager.env_name}.zip"))
    assert model.inner_steps == trained["inner_steps"] and model.batch_size == 2 ** trained["batch_size_pow"]


def test_the_search_refuses_another_meta_optimizer(pendulum_dataset, tmp_path):
    """The sampler's meta step is SGD's interpolation fraction: Adam would take 0.05 to 1 as its learning rate."""
    conf = tmp_path / "adam.yml"
    entry = {"policy": "MlpPolicy", "n_timesteps": 100, "meta_optimizer_class": "torch.optim.Adam"}
    conf.write_text(yaml.safe_dump({"Pendulum-v1": entry}))
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    args = ["--dataset", "test/pendulum/random-v0", *OPTIMIZE, "--storage", storage, "--study-name", "adam"]
    with pytest.raises(ValueError, match=r"sets meta_optimizer_class: Adam, which would take those values as its"):
        run_train([*args, "-conf", str(conf), "-f", str(tmp_path), *QUICK])
    assert optuna.get_all_study_names(storage) == []  # refused before any trial


def test_a_database_storage_needs_a_study_name(pendulum_dataset, tmp_path):
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    with pytest.raises(ValueError, match=r"needs --study-name: the workers of a search share a study by its name"):
        run_train(["--dataset", "test/pendulum/random-v0", *OPTIMIZE, "--storage", storage, "-f", str(tmp_path), *QUICK])
    assert optuna.get_all_study_names(storage) == []  # no study was created


@pytest.mark.slow
def test_two_workers_share_a_study(pendulum_dataset, tmp_path):
    """scripts/optuna_two_workers.sh: two `python -m sb3_moorl.train -optimize` processes, one SQLite study."""
    env = {
        **os.environ,
        "PYTHON": sys.executable,
        "DATASET": "test/pendulum/random-v0",
        "N_TIMESTEPS": "100",
        "TRIALS": "1",
        "STUDY_DB": str(tmp_path / "study.db"),
        "STUDY": "shared",
        "LOG_FOLDER": str(tmp_path / "logs"),
        "EXTRA_ARGS": " ".join(BUDGET),
    }
    done = subprocess.run(
        ["bash", os.path.join(REPO, "scripts", "optuna_two_workers.sh")], env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stdout + done.stderr
    study = optuna.load_study(storage=f"sqlite:///{tmp_path / 'study.db'}", study_name="shared")
    assert len(study.trials) == 2 and all(trial.state == optuna.trial.TrialState.COMPLETE for trial in study.trials)
    assert "2 trials" in done.stdout

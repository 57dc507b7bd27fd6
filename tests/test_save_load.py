"""save / load: same predictions, learned state survives, training goes on with the dataset re-attached."""

import io
import json
import re
import shutil
import zipfile

import gymnasium as gym
import minari
import numpy as np
import pytest
import torch as th
from conftest import dataset_path
from stable_baselines3 import SAC
from stable_baselines3.common.save_util import load_from_zip_file

from sb3_moorl import MOORL
from sb3_moorl.moorl.model_file import check_model_file

SMALL = dict(batch_size=16, learning_starts=20, policy_kwargs=dict(net_arch=[32, 32]), seed=0)


def _observations(model: MOORL) -> np.ndarray:
    return np.stack([model.observation_space.sample() for _ in range(10)])


def test_save_load_predict_and_state(pendulum_dataset, tmp_path):
    model = MOORL("MlpPolicy", "Pendulum-v1", offline_dataset="test/pendulum/random-v0", **SMALL)
    model.learn(100)
    observations = _observations(model)
    actions, _ = model.predict(observations, deterministic=True)
    model.save(tmp_path / "moorl")

    # Loading never reads the dataset: it loads even with the dataset gone from the store
    shutil.move(dataset_path("test/pendulum/random-v0"), tmp_path / "moved")
    loaded = MOORL.load(tmp_path / "moorl", env=model.get_env())
    assert loaded.offline_buffer is None and loaded._offline_dataset is None
    assert loaded.offline_dataset_id == "test/pendulum/random-v0"
    np.testing.assert_allclose(loaded.predict(observations, deterministic=True)[0], actions)

    # learned tensors and optimizer states survive
    assert th.equal(loaded.log_ent_coef, model.log_ent_coef)
    for name in ("meta_optimizer", "ent_coef_optimizer"):
        saved, restored = getattr(model, name).state_dict(), getattr(loaded, name).state_dict()
        assert saved["param_groups"][0]["lr"] == restored["param_groups"][0]["lr"]
        for key, state in saved["state"].items():
            for field, value in state.items():
                assert th.equal(th.as_tensor(value), th.as_tensor(restored["state"][key][field]))
    inner_saved = model.inner_critic.optimizer.state_dict()["state"]
    inner_loaded = loaded.inner_critic.optimizer.state_dict()["state"]
    assert all(th.equal(inner_saved[k]["exp_avg"], inner_loaded[k]["exp_avg"]) for k in inner_saved)
    # SB3's names for the optimizers still name the restored inner ones (issue #15)
    assert loaded.actor.optimizer is loaded.inner_actor.optimizer
    assert loaded.critic.optimizer is loaded.inner_critic.optimizer
    assert loaded._n_updates == model._n_updates and loaded._n_inner_updates == model._n_inner_updates
    assert loaded.inner_steps == model.inner_steps

    # without its dataset, learning says where to get it
    with pytest.raises(FileNotFoundError, match="minari download test/pendulum/random-v0"):
        loaded.learn(10)
    # with the dataset back in the store, training continues from the saved id
    shutil.move(tmp_path / "moved", dataset_path("test/pendulum/random-v0"))
    loaded.learn(50, reset_num_timesteps=False)
    assert loaded.offline_buffer is not None and loaded.offline_buffer.size == 600
    assert loaded.num_timesteps == 150


def test_load_with_other_dataset_and_replay_buffer(pendulum_dataset, tmp_path):
    model = MOORL("MlpPolicy", "Pendulum-v1", **SMALL)
    model.learn(60)
    model.save(tmp_path / "online")
    model.save_replay_buffer(tmp_path / "buffer")
    loaded = MOORL.load(tmp_path / "online", env=model.get_env(), offline_dataset=pendulum_dataset)
    assert loaded.offline_dataset_id == "test/pendulum/random-v0"
    loaded.load_replay_buffer(tmp_path / "buffer")
    assert loaded.replay_buffer.size() == model.replay_buffer.size() == 60  # type: ignore[union-attr]
    loaded.learn(30, reset_num_timesteps=False)
    assert loaded.offline_buffer is not None


def test_set_parameters(tmp_path):
    model = MOORL("MlpPolicy", "Pendulum-v1", **SMALL)
    model.learn(40)
    model.save(tmp_path / "model")
    other = MOORL("MlpPolicy", "Pendulum-v1", **{**SMALL, "seed": 1})
    observations = _observations(model)
    assert not np.allclose(
        other.predict(observations, deterministic=True)[0], model.predict(observations, deterministic=True)[0]
    )
    other.set_parameters(str(tmp_path / "model"))
    np.testing.assert_allclose(
        other.predict(observations, deterministic=True)[0], model.predict(observations, deterministic=True)[0]
    )


def test_broken_model_file(tmp_path):
    broken = tmp_path / "broken.zip"
    broken.write_bytes(b"this is not a zip file")
    with pytest.raises(ValueError, match=r"broken\.zip wasn't a zip-file"):
        MOORL.load(broken)


def _copy_without(model_file, part, copy):
    with zipfile.ZipFile(model_file) as archive, zipfile.ZipFile(copy, "w") as written:
        assert part in archive.namelist()
        for name in archive.namelist():
            if name != part:
                written.writestr(name, archive.read(name))


@pytest.mark.parametrize(
    "part",
    [
        "policy.pth",
        "inner_actor.optimizer.pth",
        "inner_critic.optimizer.pth",
        "meta_optimizer.pth",
        "ent_coef_optimizer.pth",
        "pytorch_variables.pth",
    ],
)
def test_a_model_file_without_one_of_its_parts_is_refused_by_name(part, tmp_path):
    """SB3 raised ``KeyError: 'policy.optimizer'`` (its DQN patch) or, without the temperature, loaded a reset one."""
    MOORL("MlpPolicy", "Pendulum-v1", **SMALL).save(tmp_path / "model.zip")
    _copy_without(tmp_path / "model.zip", part, tmp_path / "incomplete.zip")
    lacks = rf"incomplete\.zip lacks {re.escape(part)}, which MOORL\.save\(\) writes.*save the model"
    with pytest.raises(ValueError, match=lacks):
        MOORL.load(tmp_path / "incomplete.zip")
    with open(tmp_path / "incomplete.zip", "rb") as file, pytest.raises(ValueError, match=rf"lacks {re.escape(part)}"):
        MOORL.load(file)


def test_a_model_with_a_fixed_temperature_needs_no_temperature_optimizer(tmp_path):
    model = MOORL("MlpPolicy", "Pendulum-v1", ent_coef=0.3, **SMALL)
    model.save(tmp_path / "fixed")
    with zipfile.ZipFile(tmp_path / "fixed.zip") as archive:
        assert "ent_coef_optimizer.pth" not in archive.namelist()
    assert MOORL.load(tmp_path / "fixed").ent_coef_tensor.item() == pytest.approx(0.3)  # the path without ".zip"
    _copy_without(tmp_path / "fixed.zip", "pytorch_variables.pth", tmp_path / "no_temperature.zip")
    with pytest.raises(ValueError, match=r"no_temperature\.zip lacks pytorch_variables\.pth"):
        MOORL.load(tmp_path / "no_temperature.zip")


def test_a_model_file_cut_short_or_without_settings_is_refused(tmp_path):
    model = MOORL("MlpPolicy", "Pendulum-v1", **SMALL)
    model.save(tmp_path / "model.zip")
    whole = (tmp_path / "model.zip").read_bytes()
    # cut in half: the zip's own directory is gone, and zipfile finds a torch part's (a zip inside the zip)
    (tmp_path / "cut.zip").write_bytes(whole[: len(whole) // 2])
    with pytest.raises(ValueError, match=r"cut\.zip has no 'data' part.*not a model saved by save\(\).*or it was cut short"):
        MOORL.load(tmp_path / "cut.zip")
    _copy_without(tmp_path / "model.zip", "data", tmp_path / "no_data.zip")
    with pytest.raises(ValueError, match=r"no_data\.zip has no 'data' part"):
        MOORL.load(tmp_path / "no_data.zip")
    # a torch file (a zip too) passed for a model
    th.save(model.policy.state_dict(), tmp_path / "policy.pth")
    with pytest.raises(
        ValueError, match=r"policy\.pth has no 'data' part .*not a model saved by save\(\) \(a torch \.pth file"
    ):
        MOORL.load(tmp_path / "policy.pth")
    # settings that are not JSON, or not even text
    for name, settings in (("edited", b"{not json"), ("binary", b"\xff\xfe\x00")):
        with zipfile.ZipFile(tmp_path / "model.zip") as archive, zipfile.ZipFile(tmp_path / f"{name}.zip", "w") as written:
            for part in archive.namelist():
                written.writestr(part, settings if part == "data" else archive.read(part))
        with pytest.raises(ValueError, match=rf"{name}\.zip has a 'data' part that is not JSON .*edited or damaged"):
            MOORL.load(tmp_path / f"{name}.zip")


def test_checking_a_file_object_leaves_it_where_it_was(tmp_path):
    model = MOORL("MlpPolicy", "Pendulum-v1", **SMALL)
    buffer = io.BytesIO()
    model.save(buffer)
    buffer.seek(7)
    check_model_file(buffer)
    assert buffer.tell() == 7
    incomplete = io.BytesIO()
    _copy_without(io.BytesIO(buffer.getvalue()), "meta_optimizer.pth", incomplete)
    with pytest.raises(ValueError, match=r"^The model file lacks meta_optimizer\.pth"):  # no name: not "<_io.BytesIO ...>"
        MOORL.load(incomplete)
    buffer.seek(0)
    loaded = MOORL.load(buffer)
    observations = _observations(model)
    np.testing.assert_allclose(
        loaded.predict(observations, deterministic=True)[0], model.predict(observations, deterministic=True)[0]
    )


@pytest.mark.parametrize(
    ("saved", "given", "named"),
    [
        (dict(), dict(ent_coef=0.2), r"ent_coef=0\.2 \(saved with 'auto': only a learned one has an optimizer\)"),
        (dict(ent_coef=0.1), dict(ent_coef="auto"), r"ent_coef='auto' \(saved with 0\.1"),
        (dict(), dict(meta_update_networks="critic"), r"meta_update_networks='critic' \(saved with 'actor_critic'"),
        (dict(), dict(meta_optimizer_class=th.optim.Adam), r"meta_optimizer_class=Adam \(saved with SGD\)"),
    ],
)
def test_load_arguments_that_build_other_optimizers_are_refused(saved, given, named, tmp_path):
    """SB3 failed inside its DQN patch (``KeyError: 'policy.optimizer'``), or at the first meta step (``'betas'``)."""
    MOORL("MlpPolicy", "Pendulum-v1", **saved, **SMALL).save(tmp_path / "model")
    with pytest.raises(ValueError, match=rf"MOORL\.load\(\) was given {named}.*Load it without these arguments"):
        MOORL.load(tmp_path / "model", **given)
    # ... also as custom_objects, which replace what the file holds as kwargs do
    with pytest.raises(ValueError, match=rf"MOORL\.load\(\) was given {named}"):
        MOORL.load(tmp_path / "model", custom_objects=given)
    # the same optimizers: loaded
    same = dict(ent_coef="auto_0.5") if "ent_coef" in given and not saved else {}
    MOORL.load(tmp_path / "model", meta_update_networks="actor_critic", meta_optimizer_class=th.optim.SGD, **same)


def test_load_arguments_that_fit_the_saved_optimizers_are_taken(tmp_path):
    """A script's optimizer class is rebuilt as another object (compared by name), a fixed temperature is set (SB3
    restored the saved one over it), and a model saved before ``meta_update_networks`` existed has the default."""

    class ScriptSGD(th.optim.SGD):
        pass

    MOORL("MlpPolicy", "Pendulum-v1", ent_coef=0.1, meta_optimizer_class=ScriptSGD, **SMALL).save(tmp_path / "model.zip")
    loaded = MOORL.load(tmp_path / "model", meta_optimizer_class=ScriptSGD, ent_coef=0.2)
    assert loaded.ent_coef_tensor.item() == pytest.approx(0.2)
    with pytest.raises(TypeError, match=r"meta_optimizer_class must be a torch optimizer class.*for RL Zoo's YAML"):
        MOORL.load(tmp_path / "model", meta_optimizer_class="torch.optim.SGD")
    with zipfile.ZipFile(tmp_path / "model.zip") as archive, zipfile.ZipFile(tmp_path / "old.zip", "w") as written:
        for part in archive.namelist():
            content = archive.read(part)
            if part == "data":
                settings = json.loads(content)
                del settings["meta_update_networks"]
                content = json.dumps(settings).encode()
            written.writestr(part, content)
    assert MOORL.load(tmp_path / "old", meta_update_networks="actor_critic").meta_update_networks == "actor_critic"


def test_a_subclass_that_saves_other_parts_loads_them(tmp_path):
    """The parts check is MOORL's: a subclass with its own ``_get_torch_save_params`` is left to SB3's exact match."""

    class WithoutMetaOptimizer(MOORL):
        def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
            state_dicts, variables = super()._get_torch_save_params()
            return [name for name in state_dicts if name != "meta_optimizer"], variables

    WithoutMetaOptimizer("MlpPolicy", "Pendulum-v1", **SMALL).save(tmp_path / "subclass")
    assert isinstance(WithoutMetaOptimizer.load(tmp_path / "subclass"), WithoutMetaOptimizer)
    with pytest.raises(ValueError, match=r"lacks meta_optimizer\.pth"):
        MOORL.load(tmp_path / "subclass")


def test_model_of_other_algorithm(tmp_path):
    SAC("MlpPolicy", "Pendulum-v1").save(tmp_path / "sac")
    with pytest.raises(TypeError, match=r"MOORL needs a MOORLPolicy.*saved by another algorithm"):
        MOORL.load(tmp_path / "sac")


def test_split_dataset_recorded_as_its_episodes(pendulum_dataset, tmp_path):
    """A subset of a dataset (minari.split_dataset) is what training after load() reads, not the whole (issue #15)."""
    _, part = minari.split_dataset(pendulum_dataset, sizes=[2, 1], seed=0)
    model = MOORL("MlpPolicy", "Pendulum-v1", offline_dataset=part, meta_horizon=60, **SMALL)
    model.learn(30)
    assert model.offline_buffer is not None and model.offline_buffer.size == part.total_steps == 200
    model.save(tmp_path / "part")

    loaded = MOORL.load(tmp_path / "part", env=model.get_env())
    assert loaded.offline_dataset_id == "test/pendulum/random-v0"
    assert loaded.offline_dataset_episodes == [int(index) for index in part.episode_indices]
    loaded.learn(30, reset_num_timesteps=False)
    # the same transitions as before saving, in the same order
    assert loaded.offline_buffer is not None and loaded.offline_buffer.size == 200
    assert th.equal(loaded.offline_buffer.rewards, model.offline_buffer.rewards)
    # attaching the whole dataset again forgets the subset
    loaded.set_offline_dataset("test/pendulum/random-v0")
    assert loaded.offline_dataset_episodes is None


def test_dataset_outside_the_store_says_how_to_reattach(pendulum_dataset, tmp_path):
    shutil.copytree(dataset_path("test/pendulum/random-v0"), tmp_path / "copy")
    elsewhere = minari.MinariDataset(str(tmp_path / "copy" / "data"))
    with pytest.warns(UserWarning, match=r"not from the local Minari store.*MOORL\.load\(path, offline_dataset=dataset\)"):
        MOORL("MlpPolicy", "Pendulum-v1", offline_dataset=elsewhere, **SMALL)


def test_load_model_saved_before_the_counters_changed(tmp_path):
    model = MOORL("MlpPolicy", "Pendulum-v1", **SMALL).learn(30)
    n_updates, n_inner_updates = model._n_updates, model._n_inner_updates
    # the counters as models saved before issue #15 hold them: `_n_updates` counted inner steps
    model._n_meta_updates, model._n_updates = n_updates, n_inner_updates  # type: ignore[attr-defined]
    del model._n_inner_updates
    model.save(tmp_path / "old")
    loaded = MOORL.load(tmp_path / "old")
    assert loaded._n_updates == n_updates and loaded._n_inner_updates == n_inner_updates == 4 * n_updates
    assert not hasattr(loaded, "_n_meta_updates")


@pytest.mark.parametrize("with_dataset", [False, True])
def test_train_after_load_without_its_replay_buffer_says_to_load_it(pendulum_dataset, with_dataset, tmp_path):
    """Not numpy's "high <= 0", on the draws that picked the online buffer after others had moved the weights."""
    dataset = dict(offline_dataset="test/pendulum/random-v0", offline_ratio=0.5) if with_dataset else {}
    MOORL("MlpPolicy", "Pendulum-v1", meta_horizon=1000, **dataset, **SMALL).learn(30).save(tmp_path / "model")
    loaded = MOORL.load(tmp_path / "model")
    before = [parameter.clone() for parameter in loaded.policy.parameters()]
    with pytest.raises(ValueError, match=r"online replay buffer is empty.*model\.load_replay_buffer\(path\)"):
        loaded.train(gradient_steps=20, batch_size=16)
    assert all(th.equal(a, b) for a, b in zip(before, loaded.policy.parameters(), strict=True))  # before any step
    # all offline: nothing is drawn from the online buffer, so nothing to refuse
    if with_dataset:
        loaded.offline_ratio = 1.0
        loaded.train(gradient_steps=2, batch_size=16)
        assert not all(th.equal(a, b) for a, b in zip(before, loaded.policy.parameters(), strict=True))


def test_train_after_load_uses_the_offline_data(pendulum_dataset, tmp_path):
    """``train()`` called directly on a loaded model reads its dataset, as ``learn()`` does, and samples from it."""
    model = MOORL("MlpPolicy", "Pendulum-v1", offline_dataset="test/pendulum/random-v0", offline_ratio=1.0, **SMALL)
    model.learn(40)
    model.save(tmp_path / "moorl")
    model.save_replay_buffer(tmp_path / "buffer")
    loaded = MOORL.load(tmp_path / "moorl", env=model.get_env())
    loaded.load_replay_buffer(tmp_path / "buffer")
    assert loaded.offline_buffer is None  # load() never reads the dataset
    loaded.meta_horizon = 100  # train on past the first run's 40 steps
    sources: list[str] = []
    replay_sample = loaded.replay_buffer.sample  # type: ignore[union-attr]
    loaded.replay_buffer.sample = lambda *args, **kwargs: sources.append("online") or replay_sample(*args, **kwargs)  # type: ignore[union-attr,method-assign,func-returns-value]
    loaded.train(gradient_steps=3, batch_size=8)
    assert loaded.offline_buffer is not None and loaded.offline_buffer.size == 600
    assert sources == []  # offline_ratio=1: every iteration drew from the dataset, none from the replay buffer
    # SB3 has no logger before learn(): train() recorded into one that writes nothing, and learn() makes its own
    assert loaded.logger.name_to_value["train/offline_share"] == 1.0 and loaded.logger.output_formats == []
    loaded.tensorboard_log = str(tmp_path / "tb")
    loaded.learn(10, reset_num_timesteps=False)
    assert any(output.__class__.__name__ == "TensorBoardOutputFormat" for output in loaded.logger.output_formats)


@pytest.mark.parametrize("where", ["actor", "critic", "temperature", "fixed temperature"])
def test_a_model_with_weights_that_are_not_finite_is_refused_by_name(where, tmp_path):
    """A run that diverged saves NaN weights; loaded silently, its every action and update was NaN."""
    model = MOORL("MlpPolicy", "Pendulum-v1", **({"ent_coef": 0.2} if where == "fixed temperature" else {}), **SMALL)
    with th.no_grad():
        if where == "temperature":
            model.log_ent_coef.fill_(float("nan"))
        elif where == "fixed temperature":
            model.ent_coef_tensor.fill_(float("nan"))
        else:
            next(getattr(model, where).parameters())[0, 0] = float("inf" if where == "critic" else "nan")
    model.save(tmp_path / "diverged.zip")
    named = {"actor": r"policy\.actor\.latent_pi\.0\.weight", "critic": r"policy\.critic\.qf0\.0\.weight"}
    shown = named.get(where, "log_ent_coef" if where == "temperature" else "ent_coef_tensor")
    with pytest.raises(ValueError, match=rf"diverged\.zip holds NaN or infinite values \({shown}\).*diverged"):
        MOORL.load(tmp_path / "diverged.zip")
    with open(tmp_path / "diverged.zip", "rb") as file, pytest.raises(ValueError, match=r"diverged\.zip holds NaN"):
        MOORL.load(file)
    # The way the error gives to look inside: the settings and the tensors, as saved
    with pytest.raises(ValueError, match=r"To look inside it, stable_baselines3\.common\.save_util\.load_from_zip_file"):
        MOORL.load(tmp_path / "diverged.zip")
    data, params, variables = load_from_zip_file(tmp_path / "diverged.zip")
    assert data is not None and data["inner_steps"] == model.inner_steps and params is not None and variables is not None
    saved = {f"policy.{name}": value for name, value in params["policy"].items()} | variables
    assert not th.isfinite(saved[shown.replace("\\", "")]).all()


@pytest.mark.parametrize("with_dataset", [False, True])
def test_learn_after_load_without_an_environment_says_how_to_give_one(pendulum_dataset, with_dataset, tmp_path):
    """SB3 asserted "You must set the environment before calling _setup_learn()", an internal name."""
    dataset = dict(offline_dataset="test/pendulum/random-v0") if with_dataset else {}
    MOORL("MlpPolicy", "Pendulum-v1", **dataset, **SMALL).save(tmp_path / "model.zip")
    loaded = MOORL.load(tmp_path / "model.zip")
    with pytest.raises(
        ValueError, match=r"MOORL has no environment to learn in: it was loaded without one\. Pass env="
    ) as error:
        loaded.learn(30)
    recover = r"minari\.load_dataset\('test/pendulum/random-v0'\)\.recover_environment\(eval_env=True\)"
    assert bool(re.search(recover, str(error.value))) == with_dataset
    assert loaded.offline_buffer is None  # refused before the dataset is read
    loaded.set_env(gym.make("Pendulum-v1"))
    assert loaded.learn(30).num_timesteps == 30

"""
The parts of a saved MOORL model, a check of a model file before SB3 reads it and of the model it gave.

SB3's ``BaseAlgorithm.load`` restores whichever parts a zip holds. Without one of MOORL's optimizers it fails inside
its patch for old DQN models (``KeyError: 'policy.optimizer'``), and without ``pytorch_variables.pth`` a learned
entropy temperature comes back at its initial value, with no word. ``check_model_file`` names the missing parts first.
"""

from __future__ import annotations

import io
import json
import pathlib
import zipfile
from collections.abc import Mapping
from typing import Any

import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.save_util import json_to_data, open_path

from sb3_moorl.moorl.arguments import learns_temperature

# What ``save()`` writes beside the state dicts: the settings (JSON) and the torch variables (the temperature)
_DATA = "data"
_TORCH_VARIABLES = "pytorch_variables.pth"


def torch_save_params(learns_ent_coef: bool) -> tuple[list[str], list[str]]:
    """
    The state dicts and torch variables a MOORL model saves (its ``_get_torch_save_params``).

    :param learns_ent_coef: Whether the entropy temperature is learned (``ent_coef="auto..."``)
    :return: The names of the state dicts (one ``<name>.pth`` each in the zip) and of the torch variables
    """
    state_dicts = ["policy", "inner_actor.optimizer", "inner_critic.optimizer", "meta_optimizer"]
    if learns_ent_coef:
        return [*state_dicts, "ent_coef_optimizer"], ["log_ent_coef"]
    return state_dicts, ["ent_coef_tensor"]


def _overrides_that_do_not_fit(data: Mapping[str, Any], overrides: Mapping[str, Any]) -> list[str]:
    """``load()`` arguments that build other optimizers than those whose states were saved (SB3 then fails inside its
    DQN patch, ``KeyError: 'policy.optimizer'``, or at the first meta step, ``KeyError: 'betas'``)."""
    misfits = []
    saved_ent_coef = data.get("ent_coef")
    if "ent_coef" in overrides and learns_temperature(overrides["ent_coef"]) != learns_temperature(saved_ent_coef):
        learned = "only a learned one has an optimizer"
        misfits.append(f"ent_coef={overrides['ent_coef']!r} (saved with {saved_ent_coef!r}: {learned})")
    saved_networks = data.get("meta_update_networks", "actor_critic")  # saved before the option (fe77898): the default
    if "meta_update_networks" in overrides and overrides["meta_update_networks"] != saved_networks:
        misfits.append(
            f"meta_update_networks={overrides['meta_update_networks']!r} (saved with {saved_networks!r}: the meta "
            "optimizer's parameters)"
        )
    given_class = overrides.get("meta_optimizer_class")
    if isinstance(given_class, type) and "meta_optimizer_class" in data:  # not a class: the constructor's checks name it
        saved_class = _class_name(json_to_data(json.dumps({"saved": data["meta_optimizer_class"]})).get("saved"))
        if saved_class is not None and saved_class != _class_name(given_class):  # by name: a script's class is rebuilt
            misfits.append(f"meta_optimizer_class={given_class.__qualname__} (saved with {saved_class.split(':')[-1]})")
    return misfits


def _class_name(value: Any) -> str | None:
    """``module:qualname`` of a class, None for anything else (a saved class that could not be rebuilt)."""
    return f"{value.__module__}:{value.__qualname__}" if isinstance(value, type) else None


def check_model_file(path: str | pathlib.Path | io.BufferedIOBase, overrides: Mapping[str, Any] | None = None) -> None:
    """
    Refuse a MOORL model file that lacks a part ``save()`` writes (any of them: a file without one was cut short
    or edited), naming the parts and the fix, and ``load()`` arguments that build optimizers the saved states do
    not fit.

    A file that is not a zip, or a zip saved by another algorithm, is left to ``load()``, whose errors name it.
    A file object is left at its position.

    :param path: What ``MOORL.load`` was given: a path (``.zip`` may be left out) or a file object
    :param overrides: The attributes ``load()`` was given to change (its ``**kwargs``)
    """
    file = open_path(path, "r", verbose=0, suffix="zip")
    name = getattr(file, "name", None)  # the path opened, ".zip" added where it was left out
    start = file.tell()
    try:
        with zipfile.ZipFile(file) as archive:
            names = set(archive.namelist())
            data_bytes = archive.read(_DATA) if _DATA in names else None
    except zipfile.BadZipFile:
        return
    finally:
        if isinstance(path, io.BufferedIOBase):
            file.seek(start)
        else:
            file.close()
    where = "The model file" + (f" {name}" if isinstance(name, str) else "")
    fix = "load an intact copy (or an earlier checkpoint), or save the model again."
    if data_bytes is None:
        raise ValueError(
            f"{where} has no '{_DATA}' part (the algorithm's settings): it is not a model saved by save() (a torch "
            f".pth file is a zip too), or it was cut short. For a model cut short, {fix}"
        )
    try:
        data = json.loads(data_bytes.decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        not_json = f"{where} has a '{_DATA}' part that is not JSON ({error}): it was edited or damaged"
        raise ValueError(f"{not_json}; {fix}") from error
    if not isinstance(data, dict) or "inner_steps" not in data:
        return  # not a MOORL model: load() names the algorithm that saved it
    state_dicts, _ = torch_save_params(learns_temperature(data.get("ent_coef")))
    missing = [part for part in [*(f"{state_dict}.pth" for state_dict in state_dicts), _TORCH_VARIABLES] if part not in names]
    if missing:
        raise ValueError(f"{where} lacks {', '.join(missing)}, which MOORL.save() writes: it was cut short or edited; {fix}")
    misfits = _overrides_that_do_not_fit(data, overrides or {})
    if misfits:
        raise ValueError(
            f"MOORL.load() was given {'; '.join(misfits)}: the optimizer states saved in {name or 'the model file'} "
            "are for the model as it was saved. Load it without these arguments; to change them, train a new model."
        )


def check_weights_are_finite(model: BaseAlgorithm, path: str | pathlib.Path | io.BufferedIOBase) -> None:
    """
    Refuse a loaded model whose networks or entropy temperature hold NaN or infinite values (a run that diverged
    before it was saved): every action it predicts and every update it makes would be NaN.

    :param model: The model ``load()`` gave
    :param path: What ``load()`` was given, to name in the error
    """
    tensors = {f"policy.{name}": value for name, value in model.policy.state_dict().items()}
    tensors.update({name: getattr(model, name) for name in ("log_ent_coef", "ent_coef_tensor") if hasattr(model, name)})
    not_finite = [name for name, value in tensors.items() if isinstance(value, th.Tensor) and not th.isfinite(value).all()]
    if not_finite:
        name = path if isinstance(path, (str, pathlib.Path)) else getattr(path, "name", "the model file")
        shown = ", ".join(not_finite[:3]) + (f" and {len(not_finite) - 3} more" if len(not_finite) > 3 else "")
        raise ValueError(
            f"The model in {name} holds NaN or infinite values ({shown}): the run that saved it diverged. Load a "
            "checkpoint saved before it diverged, or train again (a lower learning rate, or a smaller meta_learning_rate). "
            "To look inside it, stable_baselines3.common.save_util.load_from_zip_file(path) returns its settings and "
            "tensors without building the model."
        )


def upgrade_saved_attributes(attributes: dict[str, Any]) -> None:
    """
    Rename, in place, the attributes of a model saved under older names, so that it trains on.

    :param attributes: The loaded model's ``__dict__``
    """
    if "_first_learn_total" in attributes:
        # Saved before issue #36, under the name of what the default horizon was then
        attributes["_run_horizon"] = attributes.pop("_first_learn_total")
    if "_n_meta_updates" in attributes:
        # Saved before issue #15: `_n_updates` counted inner steps, `_n_meta_updates` meta-iterations
        attributes["_n_inner_updates"] = attributes["_n_updates"]
        attributes["_n_updates"] = attributes.pop("_n_meta_updates")

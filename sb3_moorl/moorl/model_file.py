"""
The parts of a saved MOORL model, and a check of a model file before SB3 reads it.

SB3's ``BaseAlgorithm.load`` restores whichever parts a zip holds. Without one of MOORL's optimizers it fails inside
its patch for old DQN models (``KeyError: 'policy.optimizer'``), and without ``pytorch_variables.pth`` a learned
entropy temperature comes back at its initial value, with no word. ``check_model_file`` names the missing parts first.
"""

from __future__ import annotations

import io
import json
import pathlib
import zipfile

from stable_baselines3.common.save_util import open_path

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


def check_model_file(path: str | pathlib.Path | io.BufferedIOBase) -> None:
    """
    Refuse a MOORL model file that lacks a part ``save()`` writes (any of them: a file without one was cut short
    or edited), naming the parts and the fix.

    A file that is not a zip, or a zip saved by another algorithm, is left to ``load()``, whose errors name it.
    A file object is left at its position.

    :param path: What ``MOORL.load`` was given: a path (``.zip`` may be left out) or a file object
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

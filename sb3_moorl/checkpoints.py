"""
Resumable long runs: a folder of checkpoints, written so that an interruption at any moment leaves the last complete
one readable (issue #18: the learning benchmark's cells; issue #16: medium-replay training runs).

Layout: ``<folder>/step_<N>/`` holds what the run saves (an SB3 model, its replay buffer, ...) and ``state.json``;
``<folder>/latest`` names the newest complete checkpoint. It is replaced atomically once that checkpoint is
written, and the older checkpoints are removed after it.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from typing import Any

LATEST = "latest"
STATE = "state.json"


def read_checkpoint(folder: str) -> dict[str, Any] | None:
    """
    Read the latest complete checkpoint of a folder.

    :param folder: The checkpoint folder
    :return: Its ``state.json``, with ``path`` (the checkpoint's own folder) added; None if there is none
    """
    pointer = os.path.join(folder, LATEST)
    if not os.path.exists(pointer):
        return None
    with open(pointer) as file:
        path = os.path.join(folder, file.read().strip())
    with open(os.path.join(path, STATE)) as file:
        state = json.load(file)
    state["path"] = path
    return state


def write_checkpoint(folder: str, num_timesteps: int, save: Callable[[str], None], state: dict[str, Any]) -> str:
    """
    Write a checkpoint: ``save`` fills its folder, ``state.json`` follows, then ``latest`` points to it and the
    older checkpoints are removed.

    :param folder: The checkpoint folder
    :param num_timesteps: The run's step count, which names the checkpoint (``step_<N>``)
    :param save: Writes the run's files into the folder it is given
    :param state: JSON-serialisable state (``num_timesteps`` is added)
    :return: The new checkpoint's folder
    """
    name = f"step_{num_timesteps}"
    path = os.path.join(folder, name)
    os.makedirs(path, exist_ok=True)
    save(path)
    with open(os.path.join(path, STATE), "w") as file:
        json.dump({**state, "num_timesteps": num_timesteps}, file)
    with open(os.path.join(folder, LATEST + ".tmp"), "w") as file:
        file.write(name)
    os.replace(os.path.join(folder, LATEST + ".tmp"), os.path.join(folder, LATEST))  # now the checkpoint is complete
    for other in os.listdir(folder):
        if other.startswith("step_") and other != name:
            shutil.rmtree(os.path.join(folder, other), ignore_errors=True)
    return path

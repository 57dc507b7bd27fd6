"""Where the local Minari datasets are stored: one helper for the reader (offline/), the writer (datasets/) and RL Zoo."""

from __future__ import annotations

import os


def minari_store() -> str:
    """
    The local Minari store, as Minari resolves it (``minari.storage.get_dataset_path``), for messages.

    :return: ``MINARI_DATASETS_PATH``, or ``~/.minari/datasets`` when it is unset (``~`` not expanded)
    """
    return os.environ.get("MINARI_DATASETS_PATH", os.path.join("~", ".minari", "datasets"))


def make_minari_store_absolute() -> None:
    """
    Make a relative ``MINARI_DATASETS_PATH`` absolute (from the current directory) in this process's environment.

    Minari 0.5.4's ``MinariStorage.get_size`` joins a relative dataset folder to itself
    (``store/x/data/store/x/data/main_data.hdf5``), so writing a dataset fails after its data is written, and so
    does reading its size. The absolute path names the same folder.
    """
    path = os.environ.get("MINARI_DATASETS_PATH")
    if path and not os.path.isabs(path):
        os.environ["MINARI_DATASETS_PATH"] = os.path.abspath(path)


# The namespace of the datasets this project's collector builds (`local/hopper/medium-v0`): Minari's remote has none
LOCAL_NAMESPACE = "local"


def is_local_id(dataset_id: str) -> bool:
    """Whether a dataset id is in the namespace of the datasets built here (``local/...``)."""
    return dataset_id.split("/")[0] == LOCAL_NAMESPACE


def how_to_get(dataset_id: str) -> str:
    """
    How to put a dataset into the store, for messages: download it, or for a ``local/`` id, which no remote holds,
    build it or copy it.

    :param dataset_id: Minari dataset id
    :return: A clause that starts in lower case, e.g. "download it (`minari download mujoco/hopper/medium-v0`) or ..."
    """
    if is_local_id(dataset_id):
        return (
            f"build it (`python -m sb3_moorl.datasets collect ...`) or copy it from the machine that built it "
            f"({LOCAL_NAMESPACE}/ datasets are built, not downloaded)"
        )
    return f"download it (`minari download {dataset_id}`) or build it (`python -m sb3_moorl.datasets collect ...`)"

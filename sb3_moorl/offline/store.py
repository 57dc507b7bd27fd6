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

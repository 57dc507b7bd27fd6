"""Where the local Minari datasets are stored."""

from __future__ import annotations

import os


def minari_store() -> str:
    """
    The local Minari store, as Minari resolves it (``minari.storage.get_dataset_path``), for messages.

    :return: ``MINARI_DATASETS_PATH``, or ``~/.minari/datasets`` when it is unset (``~`` not expanded)
    """
    return os.environ.get("MINARI_DATASETS_PATH", os.path.join("~", ".minari", "datasets"))

"""Where the local Minari datasets are stored: defined in ``sb3_moorl.offline.store`` (the reader needs it too, and
does not import the package that builds datasets), re-exported here."""

from sb3_moorl.offline.store import make_minari_store_absolute, minari_store

__all__ = ["make_minari_store_absolute", "minari_store"]

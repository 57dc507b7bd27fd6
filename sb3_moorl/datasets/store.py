"""Where the local Minari datasets are stored: defined in ``sb3_moorl.offline.store`` (the reader needs it too, and
does not import the package that builds datasets), re-exported here."""

from sb3_moorl.offline.store import LOCAL_NAMESPACE, how_to_get, is_local_id, make_minari_store_absolute, minari_store

__all__ = ["LOCAL_NAMESPACE", "how_to_get", "is_local_id", "make_minari_store_absolute", "minari_store"]

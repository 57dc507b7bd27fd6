"""
Hyperparameter search on several machines: one Optuna study in a shared relational database (issue #17).

RL Zoo hands ``--storage`` to ``optuna.create_study`` as a URL. With a database server shared by workers that
start together, that has two gaps, closed here:

- the workers create Optuna's tables at the same moment and one of them dies
  (``psycopg.errors.UniqueViolation ... pg_type_typname_nsp_index``): the storage and the study are created
  first, retried with a random back-off, before any trial begins;
- a killed worker leaves its trial ``RUNNING`` for ever: the storage records a heartbeat per running trial, so
  that another worker marks a trial with a stale heartbeat ``FAIL`` and runs it again instead of losing it
  (``RetryHeartbeatStaleTrialCallback``; ``RetryFailedTrialCallback`` before optuna 4.9).
"""

import os
import random
import socket
import time
import warnings
from typing import Any

import optuna
from sqlalchemy.exc import SQLAlchemyError

# Optuna's defaults are 60 s / 120 s; a trial is marked failed after grace_period seconds without a heartbeat
DEFAULT_HEARTBEAT_INTERVAL = 60
# A failed (killed) trial is run again once with the same hyperparameters
MAX_RETRY = 1


def is_rdb_url(storage: Any) -> bool:
    """
    :param storage: an RL Zoo ``--storage`` value
    :return: whether it is an SQLAlchemy database URL (``sqlite:///``, ``postgresql://``, ``mysql://``, ...)
        rather than a journal file (``*.log``) or a storage object
    """
    return isinstance(storage, str) and "://" in storage and not storage.endswith(".log")


def _retry(action: Any, what: str, attempts: int, max_wait: float) -> Any:
    """Run ``action()``; on a database error wait a random time and try again, ``attempts`` times in all."""
    for attempt in range(1, attempts + 1):
        try:
            return action()
        except (SQLAlchemyError, optuna.exceptions.StorageInternalError) as error:
            if attempt == attempts:
                raise RuntimeError(
                    f"Could not {what} after {attempts} attempts: {error}. Check that the database server is reachable "
                    "and that the URL names an existing database."
                ) from error
            # Workers started together collide on the first CREATE TABLE: spread their next tries
            time.sleep(random.uniform(0.1, max_wait))
    raise AssertionError("unreachable")


def create_storage(
    url: str,
    heartbeat_interval: int = DEFAULT_HEARTBEAT_INTERVAL,
    attempts: int = 10,
    max_wait: float = 2.0,
) -> optuna.storages.RDBStorage:
    """
    Open an Optuna database storage, creating its tables if needed, safely when several workers do it at once.

    :param url: SQLAlchemy URL, e.g. ``postgresql://user:password@host:5432/optuna`` (needs the ``psycopg`` driver:
        ``pip install sb3_moorl[distributed]``)
    :param heartbeat_interval: seconds between the heartbeats of a running trial; a trial without a heartbeat for
        twice that long is marked failed by the next worker that starts a trial, and run again once
    :param attempts: how many times to try
    :param max_wait: the longest random wait between two tries, in seconds
    :return: the storage
    """

    def open_storage() -> optuna.storages.RDBStorage:
        with warnings.catch_warnings():
            # Heartbeats are "experimental" in Optuna since 2.8: this module relies on them on purpose
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            retry: dict[str, Any]
            if hasattr(optuna.storages, "RetryHeartbeatStaleTrialCallback"):  # optuna >= 4.9
                callback = optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=MAX_RETRY)
                retry = dict(heartbeat_stale_trial_callback=callback)
            else:
                retry = dict(failed_trial_callback=optuna.storages.RetryFailedTrialCallback(max_retry=MAX_RETRY))
            return optuna.storages.RDBStorage(
                url, heartbeat_interval=heartbeat_interval, grace_period=2 * heartbeat_interval, **retry
            )

    return _retry(open_storage, f"open the Optuna storage {url!r}", attempts, max_wait)


def create_study_safely(
    storage: optuna.storages.BaseStorage, study_name: str | None, attempts: int = 10, max_wait: float = 2.0
) -> optuna.Study:
    """
    Create the study (RL Zoo's: maximised), or load it if another worker did, retrying on database errors.

    :param storage: the storage
    :param study_name: the study's name (``--study-name``)
    :param attempts: how many times to try
    :param max_wait: the longest random wait between two tries, in seconds
    :return: the study
    """
    return _retry(
        lambda: optuna.create_study(storage=storage, study_name=study_name, load_if_exists=True, direction="maximize"),
        f"create the Optuna study {study_name!r}",
        attempts,
        max_wait,
    )


def worker_name() -> str:
    """:return: ``<host>:<pid>``, recorded on every trial (user attribute ``worker``) to tell who ran it"""
    return f"{socket.gethostname()}:{os.getpid()}"

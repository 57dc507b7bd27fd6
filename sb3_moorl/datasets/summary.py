"""A dataset's summary: size, returns of the collecting policy, normalised score, and the target it was made for."""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
from dataclasses import asdict, dataclass, field
from typing import Any

import minari
import numpy as np

from sb3_moorl.datasets.scoring import normalized_score, read_reference_scores
from sb3_moorl.datasets.store import how_to_get, minari_store
from sb3_moorl.datasets.writer import COLLECTION_METADATA_KEY, dataset_exists
from sb3_moorl.offline.loading import iterate_episodes, load_minari_dataset

# Entries of the collection metadata that are too long for the summary's "made with" line
_NOT_SUMMARISED = ("cut_episodes", "calibration", "sources", "target", "training")


@dataclass
class DatasetSummary:
    """
    Summary of a dataset: size, returns of the collecting policy and their normalised score.

    ``target_normalized_score`` is the normalised score a medium (or medium-replay) dataset was made for, and
    ``reached_normalized_score`` what the noise calibration (or the training's last evaluation) reached,
    measured on its own episodes; ``normalized_score`` is the dataset's.
    """

    dataset_id: str
    env_id: str | None
    n_episodes: int
    n_steps: int
    mean_return: float
    std_return: float
    n_scored_episodes: int
    ref_min_score: float | None = None
    ref_max_score: float | None = None
    normalized_score: float | None = None
    success_rate: float | None = None
    size_mb: float | None = None
    collection: dict[str, Any] = field(default_factory=dict)
    target_normalized_score: float | None = None
    reached_normalized_score: float | None = None
    fingerprint: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """:return: The summary as a JSON-serialisable dict"""
        return asdict(self)

    def __str__(self) -> str:
        lines = [
            f"dataset:          {self.dataset_id} ({self.env_id})",
            f"episodes / steps: {self.n_episodes} / {self.n_steps}",
            f"return:           {self.mean_return:.2f} +/- {self.std_return:.2f} (over {self.n_scored_episodes} episodes)",
        ]
        if self.normalized_score is not None:
            lines.append(
                f"normalized score: {self.normalized_score:.1f} "
                f"(ref_min_score {self.ref_min_score:.2f}, ref_max_score {self.ref_max_score:.2f})"
            )
        else:
            lines.append("normalized score: n/a (no reference scores)")
        target = self.collection.get("target")
        if self.target_normalized_score is not None and isinstance(target, dict):
            lines.append(
                f"target:           normalized score {self.target_normalized_score:.1f}; "
                f"the {target.get('reached_by', 'collection')} reached {self.reached_normalized_score:.1f}"
            )
        if self.success_rate is not None:
            lines.append(f"success rate:     {100 * self.success_rate:.1f}%")
        if self.size_mb is not None:
            lines.append(f"size on disk:     {self.size_mb:.2f} MB")
        if self.fingerprint is not None:
            lines.append(f"sha256:           {self.fingerprint}")
        made = {key: value for key, value in self.collection.items() if key not in _NOT_SUMMARISED}
        if made:
            lines.append(f"made with:        {json.dumps(made, default=str)}")
        return "\n".join(lines)


def _size_mb(folder: os.PathLike | str) -> float:
    # Not `MinariStorage.get_size`: Minari 0.5.4 joins a relative folder to itself there (a relative store)
    return sum(path.stat().st_size for path in pathlib.Path(folder).rglob("*") if path.is_file()) / 1e6


def _hash_array(digest: Any, name: str, value: Any) -> None:
    """Feed one field of an episode to ``digest``: its name, dtype and shape, then its bytes (dicts key by key)."""
    if isinstance(value, dict):
        for key in sorted(value):
            _hash_array(digest, f"{name}/{key}", value[key])
        return
    array = np.ascontiguousarray(value)
    digest.update(f"{name}:{array.dtype.str}:{array.shape};".encode())
    digest.update(array.tobytes())


def dataset_fingerprint(dataset: minari.MinariDataset) -> str:
    """
    The SHA-256 of a dataset's transitions: observations, actions, rewards, terminations and truncations of every
    episode in order, with their dtypes and shapes. Metadata (the collection's settings, times, reference scores)
    is left out, so two builds that hold the same episodes have the same fingerprint (issue #35: the same seed gives
    other episodes on another CPU, and a learning cell must not resume on those).

    :param dataset: A Minari dataset
    :return: The hex digest
    """
    digest = hashlib.sha256()
    for episode in iterate_episodes(dataset):
        _hash_episode(digest, episode)
    return digest.hexdigest()


def _hash_episode(digest: Any, episode: Any) -> None:
    """Feed one episode's transitions to ``digest`` (:func:`dataset_fingerprint`)."""
    digest.update(f"episode {episode.id};".encode())
    for name in ("observations", "actions", "rewards", "terminations", "truncations"):
        _hash_array(digest, name, getattr(episode, name))


def summarize_dataset(dataset: minari.MinariDataset | str) -> DatasetSummary:
    """
    Summarise a dataset: episodes, steps, mean return, normalised score, success rate and size.

    Episodes cut short by the collection's step budget (listed in the metadata) are left out of the returns. The
    summary's ``fingerprint`` is :func:`dataset_fingerprint`'s.

    :param dataset: A Minari dataset or a local dataset id
    :return: The summary
    """
    if isinstance(dataset, str):
        if not dataset_exists(dataset):
            raise FileNotFoundError(
                f"No local Minari dataset {dataset!r} in {minari_store()}: {how_to_get(dataset)}, or point "
                "MINARI_DATASETS_PATH at a folder that holds it."
            )
        dataset = load_minari_dataset(dataset)
    metadata = dataset.storage.metadata
    collection = dict(metadata.get(COLLECTION_METADATA_KEY) or {})
    cut = set(collection.get("cut_episodes", []))
    returns, successes = [], []
    digest = hashlib.sha256()  # the fingerprint, in the same pass over the episodes
    for episode in iterate_episodes(dataset):
        _hash_episode(digest, episode)
        if episode.id not in cut:
            returns.append(float(np.sum(episode.rewards)))
        if isinstance(episode.infos, dict) and "success" in episode.infos:
            successes.append(bool(np.any(episode.infos["success"])))
    if not returns:  # every episode was cut: score them anyway
        returns = [float(np.sum(episode.rewards)) for episode in iterate_episodes(dataset)]
    ref_scores = read_reference_scores(metadata)
    mean_return = float(np.mean(returns))
    score = None if ref_scores is None else float(normalized_score(mean_return, *ref_scores))
    target = collection.get("target")
    target = target if isinstance(target, dict) else {}
    return DatasetSummary(
        dataset_id=dataset.id,
        env_id=dataset.env_spec.id if dataset.env_spec is not None else None,
        n_episodes=dataset.total_episodes,
        n_steps=dataset.total_steps,
        mean_return=mean_return,
        std_return=float(np.std(returns)),
        n_scored_episodes=len(returns),
        ref_min_score=None if ref_scores is None else ref_scores[0],
        ref_max_score=None if ref_scores is None else ref_scores[1],
        normalized_score=score,
        success_rate=float(np.mean(successes)) if successes else None,
        size_mb=_size_mb(dataset.storage.data_path),
        collection=collection,
        target_normalized_score=target.get("normalized_score"),
        reached_normalized_score=target.get("reached_normalized_score"),
        fingerprint=digest.hexdigest(),
    )

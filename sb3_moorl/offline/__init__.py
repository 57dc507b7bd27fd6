"""From a Minari dataset to training batches: loading, checks against the environment, sampling."""

from sb3_moorl.offline.batches import concat_samples, interleave_samples, map_samples, split_samples
from sb3_moorl.offline.buffer import OfflineBuffer
from sb3_moorl.offline.loading import check_action_space, check_observation_space, load_minari_dataset

__all__ = [
    "OfflineBuffer",
    "check_action_space",
    "check_observation_space",
    "concat_samples",
    "interleave_samples",
    "load_minari_dataset",
    "map_samples",
    "split_samples",
]

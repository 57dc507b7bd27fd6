"""
Build D4RL-style Minari datasets locally (random, medium, expert, medium-expert, medium-replay) and score policies
as D4RL does.

Modules, one job each: ``envs`` (environment factory), ``teachers`` (data-collecting policies), ``maze`` (the
PointMaze controller), ``sb3_models`` (saved SB3 model files), ``rollouts`` (running a teacher, recording
episodes), ``scoring`` (normalised score, reference scores), ``calibration`` (the medium data's noise),
``replay`` (medium-replay training), ``collect`` (``collect_dataset``), ``from_replay_buffer`` (a saved SB3
replay buffer as a dataset), ``summary`` (``summarize_dataset``), ``writer`` (Minari's writer,
``combine_datasets``), ``store`` (the local Minari store).
"""

from sb3_moorl.datasets.calibration import (
    DEFAULT_CALIBRATION_GRID,
    NOISE_TYPES,
    Calibration,
    CalibrationError,
    CalibrationPoint,
    calibrate_noise,
)
from sb3_moorl.datasets.collect import QUALITIES, collect_dataset, default_dataset_id, make_teacher
from sb3_moorl.datasets.envs import ensure_env_registered, make_env
from sb3_moorl.datasets.from_replay_buffer import (
    DONES_AS,
    ReplayBufferEpisodes,
    dataset_from_replay_buffer,
    read_replay_buffer,
    replay_buffer_episodes,
)
from sb3_moorl.datasets.maze import MazeController, shortest_path
from sb3_moorl.datasets.replay import TargetNotReachedError, TransitionRecorder, train_to_score
from sb3_moorl.datasets.rollouts import episode_returns, evaluate_teacher, rollout
from sb3_moorl.datasets.sb3_models import guess_algo, load_sb3_model, read_model_data
from sb3_moorl.datasets.scoring import (
    REF_SEED,
    get_reference_scores,
    normalized_score,
    read_reference_scores,
    reference_scores,
)
from sb3_moorl.datasets.store import minari_store
from sb3_moorl.datasets.summary import DatasetSummary, dataset_fingerprint, summarize_dataset
from sb3_moorl.datasets.teachers import CallableTeacher, NoisyTeacher, RandomTeacher, SB3Teacher, Teacher
from sb3_moorl.datasets.writer import (
    COLLECTION_METADATA_KEY,
    DatasetExistsError,
    check_dataset_id,
    combine_datasets,
    dataset_exists,
    episode_to_buffer,
    read_episodes,
    write_dataset,
)

__all__ = [
    "COLLECTION_METADATA_KEY",
    "DEFAULT_CALIBRATION_GRID",
    "DONES_AS",
    "NOISE_TYPES",
    "QUALITIES",
    "REF_SEED",
    "Calibration",
    "CalibrationError",
    "CalibrationPoint",
    "CallableTeacher",
    "DatasetExistsError",
    "DatasetSummary",
    "MazeController",
    "NoisyTeacher",
    "RandomTeacher",
    "ReplayBufferEpisodes",
    "SB3Teacher",
    "TargetNotReachedError",
    "Teacher",
    "TransitionRecorder",
    "calibrate_noise",
    "check_dataset_id",
    "collect_dataset",
    "combine_datasets",
    "dataset_exists",
    "dataset_fingerprint",
    "dataset_from_replay_buffer",
    "default_dataset_id",
    "ensure_env_registered",
    "episode_returns",
    "episode_to_buffer",
    "evaluate_teacher",
    "get_reference_scores",
    "guess_algo",
    "load_sb3_model",
    "make_env",
    "make_teacher",
    "minari_store",
    "normalized_score",
    "read_episodes",
    "read_model_data",
    "read_reference_scores",
    "read_replay_buffer",
    "reference_scores",
    "replay_buffer_episodes",
    "rollout",
    "shortest_path",
    "summarize_dataset",
    "train_to_score",
    "write_dataset",
]

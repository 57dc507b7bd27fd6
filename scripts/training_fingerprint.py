"""Fingerprints of MOORL's training path, to check that a code change leaves it bit-identical (issues #35, #37).

The learning benchmark's long cells import their code when they start and resume from checkpoints across sessions:
a change that touches the training path may only land between two segments of a cell when it changes no number.
This script prints, for the code it imports:

* the SHA-256 of the policy's weights (and the entropy temperature) after a 400-step ``learn()`` on Pendulum-v1 with
  a 600-step random dataset built in a temporary Minari store, for MOORL's default, for SAC with symmetric sampling
  (``meta_update=False, sampling_mode="symmetric"``) and for online-only SAC steps (no dataset);
* with ``--dataset ID --env ENV``, the SHA-256 of the offline buffer's tensors built from that stored dataset (a
  change in how a dataset is read).

The runs are small (32 x 32 networks, batches of 32) so that the check is quick; ``--cells-scale`` takes the learning
cells' sizes (2 x 256 networks, batches of 256: the paper's), whose matrix products may take other kernels, for a
check of one machine against another (a cell resumed on another CPU).

Run it on both versions, on the same machine, and compare the lines (another CPU may give other numbers):

    git worktree add /tmp/base <base commit>
    PYTHONPATH=/tmp/base python scripts/training_fingerprint.py > before.txt
    python scripts/training_fingerprint.py > after.txt
    diff before.txt after.txt && echo bit-identical

(about 30 s on one core; ``--dataset local/halfcheetah/medium-v0 --env HalfCheetah-v5`` with
``MINARI_DATASETS_PATH=benchmarks/.minari`` adds a few seconds).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
import tempfile
import warnings
from collections.abc import Iterable

import torch as th

VARIANTS: dict[str, dict[str, object]] = {
    "moorl": {},
    "symmetric": {"meta_update": False, "sampling_mode": "symmetric"},
    "online-only": {"meta_update": False},
}


def digest(tensors: Iterable[tuple[str, th.Tensor]]) -> str:
    """The SHA-256 of named tensors, names and bytes in order."""
    sha = hashlib.sha256()
    for name, tensor in tensors:
        sha.update(name.encode())
        sha.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return sha.hexdigest()[:16]


def training_fingerprints(width: int = 32, batch_size: int = 32) -> list[str]:
    """
    One line per variant: its name, the weights' SHA-256 and the entropy temperature after a short learn().

    :param width: Units in each of the two hidden layers of the actor and the critics
    :param batch_size: Minibatch size of each gradient step
    """
    from sb3_moorl import MOORL
    from sb3_moorl.datasets import collect_dataset

    lines = []
    with tempfile.TemporaryDirectory() as store:
        previous = os.environ.get("MINARI_DATASETS_PATH")
        os.environ["MINARI_DATASETS_PATH"] = store
        try:
            collect_dataset(
                "Pendulum-v1", "random", n_steps=600, dataset_id="local/pendulum/fingerprint-v0", quality="random",
                ref_min_score=-1200.0, ref_max_score=-150.0, verbose=0, progress=False,
            )  # fmt: skip
            for name, options in VARIANTS.items():
                dataset = None if name == "online-only" else "local/pendulum/fingerprint-v0"
                model = MOORL(
                    "MlpPolicy", "Pendulum-v1", dataset, batch_size=batch_size, learning_starts=100, seed=0,
                    policy_kwargs={"net_arch": [width, width]}, **options,  # type: ignore[arg-type]
                )  # fmt: skip
                model.learn(400)
                assert model.log_ent_coef is not None
                weights = digest(sorted(model.policy.state_dict().items()))
                lines.append(f"{name}: weights {weights}, ent_coef {float(model.log_ent_coef.exp()):.9g}")
        finally:
            if previous is None:
                os.environ.pop("MINARI_DATASETS_PATH")
            else:
                os.environ["MINARI_DATASETS_PATH"] = previous
    return lines


def buffer_fingerprint(dataset_id: str, env_id: str) -> str:
    """The SHA-256 of the offline buffer's tensors built from a stored dataset (it is only read)."""
    import gymnasium as gym

    from sb3_moorl.offline import OfflineBuffer, load_minari_dataset

    env = gym.make(env_id)
    assert isinstance(env.action_space, gym.spaces.Box)
    buffer = OfflineBuffer.from_minari(load_minari_dataset(dataset_id), env.observation_space, env.action_space)
    observations = buffer.observations if isinstance(buffer.observations, dict) else {"": buffer.observations}
    parts = {f"observations{key}": values for key, values in sorted(observations.items())}
    parts.update(obs_index=buffer.obs_index, actions=buffer.actions, rewards=buffer.rewards, dones=buffer.dones)
    if buffer.ends is not None:
        parts["ends"] = buffer.ends
    return f"buffer {dataset_id}: {buffer.size} transitions, {digest(parts.items())}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dataset", default=None, help="also hash the offline buffer of this stored dataset")
    parser.add_argument("--env", default=None, help="the environment of --dataset (its spaces)")
    parser.add_argument("--cells-scale", action="store_true", help="2 x 256 networks and batches of 256, as the cells")
    args = parser.parse_args()
    if (args.dataset is None) != (args.env is None):
        parser.error("give --dataset and --env together")
    import sb3_moorl

    th.set_num_threads(1)  # one thread, as the cells run: the same reductions in the same order
    # To stderr: the lines on stdout are the ones to compare
    code = os.path.dirname(os.path.abspath(sb3_moorl.__file__))
    print(f"code: {code}, torch {th.__version__} ({th.backends.cpu.get_cpu_capability()})", file=sys.stderr)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # Minari's and gymnasium's reminders
        for line in training_fingerprints(width=256, batch_size=256) if args.cells_scale else training_fingerprints():
            print(line)
        if args.dataset is not None:
            print(buffer_fingerprint(args.dataset, args.env))


if __name__ == "__main__":
    main()

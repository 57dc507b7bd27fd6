"""
The demo: MOORL on Pendulum-v1 from a local expert dataset, with nothing to download.

1. writes a small Minari dataset of a scripted swing-up controller (the expert) with Minari's own writer;
2. trains MOORL with it (progress bar);
3. evaluates the trained policy against the random policy and the expert (D4RL-normalised score);
4. saves the model.

Run it with ``make demo`` or ``python -m sb3_moorl.demo [--timesteps N] [--output DIR]``.
"""

import argparse
import os
import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from sb3_moorl import MOORL
from sb3_moorl.datasets import Teacher, collect_dataset, get_reference_scores, normalized_score


class PendulumSwingUp(Teacher):
    """
    Scripted Pendulum-v1 expert: energy pumping (bang-bang torque along the angular velocity) until the pole
    is near the top, then a PD controller that balances it. Mean return about -140 (a trained SAC: about -150).
    """

    name = "pendulum-swing-up"

    def __call__(self, observation: Any) -> np.ndarray:
        cos_theta, sin_theta, theta_dot = observation
        theta = np.arctan2(sin_theta, cos_theta)
        if cos_theta > 0.85:
            torque = -(12.0 * theta + 2.5 * theta_dot)
        else:
            # mechanical energy, zero-potential at the pivot: E = I w^2 / 2 + m g (l / 2) cos(theta), I = m l^2 / 3
            energy = theta_dot**2 / 6.0 + 5.0 * cos_theta
            torque = 2.0 * np.sign(theta_dot * (5.0 - energy) + 1e-9)
        return np.clip([torque], -2.0, 2.0).astype(np.float32)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timesteps", type=int, default=5_000, help="environment steps of training")
    parser.add_argument("--dataset-steps", type=int, default=2_000, help="transitions in the expert dataset (10 episodes)")
    parser.add_argument("--output", default="demo_output", help="folder for the dataset store and the model")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-episodes", type=int, default=10)
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> None:
    args = parse_args(argv)
    th.set_num_threads(1)  # small networks: one thread is fastest on a CPU
    # A Minari store of the demo's own, inside the output folder: nothing is written to ~/.minari
    os.environ["MINARI_DATASETS_PATH"] = os.path.abspath(os.path.join(args.output, "minari"))

    dataset_id = "local/pendulum/scripted-expert-v0"
    print(f"== 1. Expert dataset '{dataset_id}' ({args.dataset_steps} steps of a scripted swing-up controller)")
    dataset = collect_dataset(
        "Pendulum-v1",
        policy=PendulumSwingUp(),
        n_steps=args.dataset_steps,
        dataset_id=dataset_id,
        seed=args.seed,
        quality="expert",
        ref_episodes=20,
        ref_random_episodes=20,
        overwrite=True,
    )
    ref_min, ref_max = get_reference_scores(dataset)

    print(f"\n== 2. MOORL, {args.timesteps} steps (K = 4 inner SAC steps + 1 Reptile meta-update per step)")
    model = MOORL("MlpPolicy", "Pendulum-v1", offline_dataset=dataset_id, seed=args.seed, verbose=0)
    start = time.perf_counter()
    model.learn(args.timesteps, progress_bar=True)
    elapsed = time.perf_counter() - start

    print(f"\n== 3. Evaluation ({args.eval_episodes} episodes, deterministic)")
    eval_env = Monitor(gym.make("Pendulum-v1"))
    eval_env.reset(seed=args.seed + 1000)
    mean_return, std_return = evaluate_policy(model, eval_env, n_eval_episodes=args.eval_episodes, deterministic=True)
    score = float(normalized_score(mean_return, ref_min, ref_max))
    print(f"   random policy   : {ref_min:9.1f}  (normalised score   0)")
    print(f"   expert (dataset): {ref_max:9.1f}  (normalised score 100)")
    print(f"   MOORL           : {mean_return:9.1f} +/- {std_return:.1f}  (normalised score {score:.0f})")
    print(f"   training took {elapsed:.0f} s ({1000 * elapsed / args.timesteps:.1f} ms per environment step)")

    path = os.path.join(args.output, "moorl_pendulum")
    model.save(path)
    print(f"\n== 4. Model saved to {path}.zip (load it with MOORL.load('{path}'))")


if __name__ == "__main__":
    main()

"""
Speed benchmark: MOORL against SB3's SAC and an RLPD-style configuration, side by side in one process.

Every configuration trains on Hopper-v5 (batch 256, 2 x 256 MLPs) from buffers pre-filled with 5,000 online
transitions, MOORL and RLPD-style also with a 50,000-transition offline dataset (synthetic data with Hopper's
spaces). Measurements are interleaved (SAC, MOORL, RLPD-style, SAC, ...) and repeated; each ratio is computed
within one repeat, and the table reports medians over repeats.

- gradient step: SAC's ``train(gradient_steps=1)`` against one MOORL inner SAC step (``train()`` time divided by
  the K inner steps, so it includes the step's share of sampling and of the meta-update)
- timestep: ``learn()`` time per environment step (collection + training): SAC at 1 gradient step per step,
  MOORL at one meta-iteration (K = 4 inner steps + meta-update), RLPD-style at 20 gradient steps with 10 critics
  and LayerNorm (symmetric sampling, no meta-update: the same code, configured as RLPD)
- profile: where a MOORL timestep goes (sampling, inner SAC steps, meta-update, target update, the rest: env step
  and SB3's collection loop)

    python benchmarks/speed.py [--repeats 7] [--threads 1] [--device cpu] [--output benchmarks/results]
"""

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.logger import configure
from torch import nn
from torch.nn import functional as F

from machine import cpu_model

import sb3_moorl.moorl.moorl as moorl_module
from sb3_moorl import MOORL
from sb3_moorl.datasets import dataset_exists, write_dataset

ENV_ID = "Hopper-v5"
DATASET_ID = "bench/hopper/synthetic-50000-v0"
PREFILL = 5_000


class LayerNormReLU(nn.Module):
    """LayerNorm (no affine parameters) then ReLU after each hidden layer: RLPD's critic layers, for the timing."""

    def forward(self, x: th.Tensor) -> th.Tensor:
        return F.relu(F.layer_norm(x, x.shape[-1:]))


def build_dataset() -> None:
    if dataset_exists(DATASET_ID):
        return
    rng = np.random.default_rng(0)
    env = gym.make(ENV_ID)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]  # type: ignore[index]
    episodes = [
        {
            "observations": rng.standard_normal((1001, obs_dim)),
            "actions": rng.uniform(-1, 1, (1000, act_dim)).astype(np.float32),
            "rewards": rng.standard_normal(1000),
            "terminations": np.zeros(1000, dtype=bool),
            "truncations": np.r_[np.zeros(999, dtype=bool), True],
        }
        for _ in range(50)
    ]
    write_dataset(DATASET_ID, episodes, env, description="synthetic speed benchmark data")


def make_models(device: str) -> dict[str, BaseAlgorithm]:
    common: dict[str, Any] = dict(batch_size=256, learning_starts=0, seed=0, device=device)
    # The paper's 300K-step horizon: the pre-fill's learn() call would otherwise set the meta step's horizon to
    # PREFILL, and the timed calls would all run past it at step size 0 (the same work, with a warning each)
    paper_horizon: dict[str, Any] = dict(meta_horizon=300_000)
    models: dict[str, BaseAlgorithm] = {
        "sac": SAC("MlpPolicy", ENV_ID, **common),
        "moorl": MOORL("MlpPolicy", ENV_ID, offline_dataset=DATASET_ID, **paper_horizon, **common),
        "rlpd": MOORL(
            "MlpPolicy",
            ENV_ID,
            offline_dataset=DATASET_ID,
            meta_update=False,
            sampling_mode="symmetric",
            inner_steps=20,
            policy_kwargs=dict(n_critics=10, activation_fn=LayerNormReLU),
            **common,
        ),
    }
    for model in models.values():
        model.set_logger(configure(None, []))
        # Pre-fill the online buffer (no training: learning starts after the pre-fill)
        model.learning_starts = PREFILL + 1  # type: ignore[attr-defined]
        model.learn(PREFILL)
        model.learning_starts = 0  # type: ignore[attr-defined]
    return models


def timed(function: Callable[[], Any], device: str) -> float:
    if device.startswith("cuda"):
        th.cuda.synchronize()
    start = time.perf_counter()
    function()
    if device.startswith("cuda"):
        th.cuda.synchronize()
    return time.perf_counter() - start


def measure(models: dict[str, BaseAlgorithm], repeats: int, device: str, timesteps: int) -> dict[str, list[float]]:
    """Interleaved measurements, in milliseconds; one list entry per repeat."""
    results: dict[str, list[float]] = defaultdict(list)
    sac, moorl = models["sac"], models["moorl"]
    inner_steps: int = moorl.inner_steps  # type: ignore[attr-defined]
    n_sac, n_moorl = 100, 100 // inner_steps

    def train(model: BaseAlgorithm, gradient_steps: int) -> Callable[[], None]:
        return lambda: model.train(gradient_steps=gradient_steps, batch_size=256)  # type: ignore[attr-defined]

    def learn(model: BaseAlgorithm) -> Callable[[], Any]:
        return lambda: model.learn(timesteps, reset_num_timesteps=False)

    for model in models.values():  # warm-up
        train(model, 5)()
    for _ in range(repeats):
        results["sac_gradient_step"].append(1e3 * timed(train(sac, n_sac), device) / n_sac)
        results["moorl_inner_step"].append(1e3 * timed(train(moorl, n_moorl), device) / (n_moorl * inner_steps))
        for name, model in models.items():
            results[f"{name}_timestep"].append(1e3 * timed(learn(model), device) / timesteps)
    return results


def profile_moorl(model: MOORL, timesteps: int) -> dict[str, float]:
    """Share of a MOORL timestep spent in each phase (wall-clock timers around the phases, CPU)."""
    totals: dict[str, float] = defaultdict(float)

    def wrap(owner: Any, name: str, phase: str) -> Callable[[], None]:
        original = getattr(owner, name)

        def wrapper(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                totals[phase] += time.perf_counter() - start

        setattr(owner, name, wrapper)
        return lambda: setattr(owner, name, original)

    restores = [
        wrap(model, "_sample_batches", "sampling"),
        wrap(model, "_inner_step", "inner SAC steps (forward, backward, optimizers)"),
        wrap(moorl_module, "reptile_update", "meta-update (Reptile)"),
        wrap(moorl_module, "copy_parameters", "copy meta -> inner weights"),
        wrap(model, "_update_target", "target EMA"),
    ]
    start = time.perf_counter()
    model.learn(timesteps, reset_num_timesteps=False)
    total = time.perf_counter() - start
    for restore in restores:
        restore()
    shares = {phase: seconds / total for phase, seconds in totals.items()}
    shares["environment step and SB3 collection loop (the rest)"] = 1.0 - sum(shares.values())
    return {phase: round(100 * share, 1) for phase, share in shares.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--timesteps", type=int, default=100, help="environment steps per timestep measurement")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (one per core is fastest for 2 processes)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--output", default=os.path.join(os.path.dirname(__file__), "results"))
    parser.add_argument("--tag", default="", help="suffix of the result files, e.g. 'gpu'")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    os.environ.setdefault("MINARI_DATASETS_PATH", os.path.join(tempfile.gettempdir(), "sb3_moorl_speed_benchmark"))
    build_dataset()

    models = make_models(args.device)
    raw = measure(models, args.repeats, args.device, args.timesteps)
    median = {key: statistics.median(values) for key, values in raw.items()}
    ratios = {
        "moorl_inner_step / sac_gradient_step": [
            m / s for m, s in zip(raw["moorl_inner_step"], raw["sac_gradient_step"], strict=True)
        ],
        "moorl_timestep / sac_timestep": [m / s for m, s in zip(raw["moorl_timestep"], raw["sac_timestep"], strict=True)],
        "rlpd_timestep / moorl_timestep": [r / m for r, m in zip(raw["rlpd_timestep"], raw["moorl_timestep"], strict=True)],
    }
    ratio_median = {key: statistics.median(values) for key, values in ratios.items()}
    profile = profile_moorl(models["moorl"], 4 * args.timesteps)  # type: ignore[arg-type]

    device_name = th.cuda.get_device_name() if args.device.startswith("cuda") else f"{cpu_model()} ({platform.machine()})"
    machine = (
        f"{device_name}, {os.cpu_count()} cores, torch {th.__version__}, {args.threads} torch thread(s), device {args.device}"
    )
    targets = {
        "moorl_inner_step / sac_gradient_step": ("<= 0.5", ratio_median["moorl_inner_step / sac_gradient_step"] <= 0.5),
        "moorl_timestep / sac_timestep": ("<= 2.5", ratio_median["moorl_timestep / sac_timestep"] <= 2.5),
        "rlpd_timestep / moorl_timestep": (">= 10", ratio_median["rlpd_timestep / moorl_timestep"] >= 10),
    }
    meta_share = profile.get("meta-update (Reptile)", 0.0)
    lines = [
        f"# Speed: MOORL against SB3 SAC and an RLPD-style configuration ({ENV_ID})",
        "",
        f"Machine: {machine}. Command: `python benchmarks/speed.py --repeats {args.repeats} --timesteps {args.timesteps}"
        f" --threads {args.threads} --device {args.device}`. Medians over {args.repeats} interleaved repeats.",
        "",
        "| measurement | ms |",
        "| --- | --- |",
        f"| SB3 SAC gradient step (`train(gradient_steps=1)`, batch 256) | {median['sac_gradient_step']:.2f} |",
        f"| MOORL inner SAC step (incl. its share of sampling and meta-update) | {median['moorl_inner_step']:.2f} |",
        f"| SB3 SAC timestep (1 gradient step) | {median['sac_timestep']:.2f} |",
        f"| MOORL timestep (K = 4 inner steps + meta-update) | {median['moorl_timestep']:.2f} |",
        f"| RLPD-style timestep (20 gradient steps, 10 critics, LayerNorm) | {median['rlpd_timestep']:.2f} |",
        "",
        "| ratio (median of per-repeat ratios) | value | target | met |",
        "| --- | --- | --- | --- |",
    ]
    for key, value in ratio_median.items():
        target, met = targets[key]
        lines.append(f"| {key} | {value:.2f} | {target} | {'yes' if met else 'no'} |")
    lines.append(
        f"| meta-update share of a MOORL timestep | {meta_share:.1f} % | < 10 % | {'yes' if meta_share < 10 else 'no'} |"
    )
    lines += ["", "Where a MOORL timestep goes (share of wall time):", "", "| phase | % |", "| --- | --- |"]
    lines += [f"| {phase} | {share} |" for phase, share in profile.items()]

    os.makedirs(args.output, exist_ok=True)
    suffix = f"_{args.tag}" if args.tag else ""
    with open(os.path.join(args.output, f"speed{suffix}.md"), "w") as file:
        file.write("\n".join(lines) + "\n")
    with open(os.path.join(args.output, f"speed{suffix}.json"), "w") as file:
        json.dump(
            {"machine": machine, "raw_ms": raw, "median_ms": median, "ratios": ratios, "profile_percent": profile},
            file,
            indent=2,
        )
    print("\n".join(lines))


if __name__ == "__main__":
    main()

"""
Cost of drawing one meta-iteration's K batches in each sampling mode (issue #14: per-batch mixing, ``symmetric``,
against the pre-#14 order, ``offline_then_online``, and one buffer, ``pick_buffer``).

    python benchmarks/sampling.py     # needs local/hopper/medium-v0 (python benchmarks/learning.py datasets)

Medians of interleaved repeats; written to ``benchmarks/results/sampling.md``.
"""

import argparse
import os
import platform
import time
from typing import Any

from machine import cpu_model

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_STORE = os.path.join(HERE, ".minari")
MODES: tuple[Any, ...] = ("symmetric", "offline_then_online", "pick_buffer")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--store", default=os.environ.get("MINARI_DATASETS_PATH", DEFAULT_STORE), help="Minari store")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--calls", type=int, default=200, help="meta-iterations' draws per repeat")
    args = parser.parse_args()
    os.environ["MINARI_DATASETS_PATH"] = os.path.abspath(args.store)

    import numpy as np
    import torch as th

    from sb3_moorl import MOORL

    th.set_num_threads(1)
    models = {
        mode: MOORL(
            "MlpPolicy",
            "Hopper-v5",
            offline_dataset="local/hopper/medium-v0",
            sampling_mode=mode,
            learning_starts=2000,
            seed=0,
        )
        for mode in MODES
    }
    for model in models.values():
        model.learn(2001)  # 2000 online transitions, then one train() call
    times: dict[str, list[float]] = {mode: [] for mode in MODES}
    for _ in range(args.repeats):
        for mode, model in models.items():
            start = time.perf_counter()
            for _ in range(args.calls):
                model._sample_batches(model.inner_steps, model.batch_size, offline=True)
            times[mode].append((time.perf_counter() - start) / args.calls * 1e3)
    lines = [
        "# Sampling cost per meta-iteration (K = 4 batches of 256, Hopper-v5, local/hopper/medium-v0)",
        "",
        f"`python benchmarks/sampling.py --repeats {args.repeats} --calls {args.calls}`; median of interleaved repeats, "
        f"torch {th.__version__}, 1 thread, {cpu_model()} ({platform.machine()}).",
        "",
        "| sampling_mode | ms per meta-iteration | ratio to offline_then_online |",
        "| --- | --- | --- |",
    ]
    reference = float(np.median(times["offline_then_online"]))
    for mode in MODES:
        median = float(np.median(times[mode]))
        lines.append(f"| `{mode}` | {median:.3f} | {median / reference:.2f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "sampling.md"), "w") as file:
        file.write(text)


if __name__ == "__main__":
    main()

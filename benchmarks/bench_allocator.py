"""Benchmark: the network's forward at 480x640 with and without glibc keeping freed memory.

:func:`evstereo.inference.allocator.keep_freed_memory` changes the whole process, so each measurement
runs in a process of its own, the two settings alternating; each process times 5 eval forwards of
the shipped ``small-synthetic`` model (BatchNorm folded, as ``predict`` runs it) on a random
480x640 input after a warm-up and prints the median. Prints every round, the medians and the
median of the per-round ratios:

    python benchmarks/bench_allocator.py [--rounds 3] [--threads 2 1]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys

from common import machine_description

WORKER = """
import statistics, sys, time, torch
if sys.argv[1] == "keep":
    from evstereo.inference.allocator import keep_freed_memory
    keep_freed_memory()
from evstereo.models import load_pretrained, random_batch
from evstereo.models.folding import fold_batchnorm
torch.set_num_threads(int(sys.argv[2]))
model = load_pretrained("small-synthetic")
fold_batchnorm(model)
batch = random_batch(1, 480, 640)
with torch.inference_mode():
    model(batch)
    times = []
    for _ in range(5):
        start = time.perf_counter()
        model(batch)
        times.append(time.perf_counter() - start)
print(statistics.median(times))
"""


def forward_seconds(setting: str, threads: int) -> float:
    result = subprocess.run(
        [sys.executable, "-c", WORKER, setting, str(threads)], capture_output=True, text=True, check=True
    )
    return float(result.stdout.split()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--threads", type=int, nargs="+", default=[2, 1])
    args = parser.parse_args()
    print(machine_description())
    for threads in args.threads:
        times: dict[str, list[float]] = {"keep": [], "default": []}
        for round_index in range(args.rounds):
            order = ("keep", "default") if round_index % 2 == 0 else ("default", "keep")
            for setting in order:
                times[setting].append(forward_seconds(setting, threads))
            print(
                f"{threads} threads, round {round_index + 1}: freed memory kept {times['keep'][-1]:.3f} s, "
                f"glibc's default {times['default'][-1]:.3f} s [load {os.getloadavg()[0]:.1f}]",
                flush=True,
            )
        ratios = [k / d for k, d in zip(times["keep"], times["default"])]
        print(
            f"{threads} threads: kept {statistics.median(times['keep']):.3f} s, default "
            f"{statistics.median(times['default']):.3f} s, kept / default = x{statistics.median(ratios):.2f}"
        )


if __name__ == "__main__":
    main()

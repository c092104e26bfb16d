"""Benchmark: the `small` model's eval forward in eager PyTorch against its ONNX export in onnxruntime.

For each size the freshly initialised `small` model (seed 0) is exported as ``evstereo export`` does
(gather formulation, verified against PyTorch: the largest difference is printed), then both
backends run the same random-event input alternately, ``--rounds`` times each, in one process with
``--threads`` threads; the medians, their ratio and the 1-minute load average are printed:

    python benchmarks/bench_onnx.py [--sizes 480x640 240x320] [--rounds 5] [--threads 2]
"""

from __future__ import annotations

import argparse
import importlib.metadata
import os
import statistics
import tempfile
import time
from pathlib import Path

import torch

from common import machine_description
from evstereo.data.config import RepresentationConfig
from evstereo.inference.onnx_export import export_model, verification_input
from evstereo.inference.onnx_runtime import OnnxDisparityModel
from evstereo.models import create_model


def timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def bench_size(height: int, width: int, rounds: int, folder: Path) -> None:
    torch.manual_seed(0)
    model = create_model("small").eval()
    representation = RepresentationConfig()
    result = export_model(model, representation, folder / f"small_{height}x{width}.onnx", height, width)
    onnx_model = OnnxDisparityModel(result.path)
    batch = verification_input(height, width, representation, seed=1)

    def eager():
        with torch.no_grad():
            model(batch)

    def onnxruntime():
        onnx_model(batch)

    eager(), onnxruntime()  # warm-up: numba compilation, onnxruntime's first-run allocations
    times = {"pytorch": [], "onnxruntime": []}
    for round_index in range(rounds):
        order = (("pytorch", eager), ("onnxruntime", onnxruntime))
        for name, fn in order if round_index % 2 == 0 else reversed(order):
            times[name].append(timed(fn))
    torch_s, ort_s = (statistics.median(times[name]) for name in ("pytorch", "onnxruntime"))
    print(
        f"{height}x{width}: eager PyTorch {torch_s:.3f} s, onnxruntime {ort_s:.3f} s "
        f"(x{ort_s / torch_s:.2f}); export {result.export_s:.0f} s, max difference "
        f"{result.max_difference_px:.2g} px [load {os.getloadavg()[0]:.1f}]",
        flush=True,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", nargs="+", default=["480x640", "240x320"], metavar="HxW")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(machine_description())
    print(
        f"torch {torch.__version__}, onnxruntime {importlib.metadata.version('onnxruntime')}, "
        f"{args.threads} threads, median of {args.rounds} alternating rounds"
    )
    with tempfile.TemporaryDirectory() as folder:
        for size in args.sizes:
            height, width = (int(v) for v in size.lower().split("x"))
            bench_size(height, width, args.rounds, Path(folder))


if __name__ == "__main__":
    main()

"""Where the network's time goes: milliseconds, GFLOP and GFLOP/s per stage of one forward, beside
the machine's own float32 matmul GFLOP/s measured in the same run (the ceiling a stage could reach).

A stage is a child module of the network (``eaa``, ``features``, ``mga``, ``aggregation``,
``refinement.0``, ``refinement.1``) or, for the work between them (the input stacking, the correlation
pyramid, the disparity estimates, the half-resolution frames, the unpadding), ``between the modules``:
the forward's time minus its stages'. Times are medians over ``repeats`` forwards after a warm-up, read
by forward hooks (eager CPU runs every op before returning, so a hook's clock brackets its stage).
FLOPs are ``torch.utils.flop_counter.FlopCounterMode``'s: matmuls and convolutions only, so the
numba kernels (correlation, deformable sampling) and elementwise work count 0 GFLOP and show their
time only.

Used by ``bench_predict.py --profile``; also on its own:

    python benchmarks/network_profile.py [--model small-synthetic] [--height 480 --width 640] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections import defaultdict
from collections.abc import Callable

import torch
from torch.utils.flop_counter import FlopCounterMode

from common import machine_description

OUTSIDE = "between the modules"


def matmul_gflops(size: int = 2048, repeats: int = 5) -> float:
    """float32 GFLOP/s of a (size x size) @ (size x size) matmul at the current thread count (median)."""
    a, b = torch.randn(size, size), torch.randn(size, size)
    torch.mm(a, b)
    seconds = []
    for _ in range(repeats):
        start = time.perf_counter()
        torch.mm(a, b)
        seconds.append(time.perf_counter() - start)
    return 2 * size**3 / statistics.median(seconds) / 1e9


def stage_names(model: torch.nn.Module) -> list[str]:
    """The stages: the network's children, a ``ModuleList``'s members one by one."""
    names = []
    for name, child in model.named_children():
        if isinstance(child, torch.nn.ModuleList):
            names += [f"{name}.{index}" for index in range(len(child))]
        else:
            names.append(name)
    return names


def stage_flops(model: torch.nn.Module, forward: Callable[[], object]) -> dict[str, float]:
    """GFLOP per stage of one ``forward()`` (and ``OUTSIDE``: the rest of the forward)."""
    counter = FlopCounterMode(display=False)
    with counter:
        forward()
    counts = counter.get_flop_counts()
    root = type(model).__name__
    total = sum(counts[root].values()) / 1e9
    flops = {}
    for stage in stage_names(model):
        flops[stage] = sum(counts.get(f"{root}.{stage}", {}).values()) / 1e9
    flops[OUTSIDE] = max(0.0, total - sum(flops.values()))  # rounding aside, no FLOP is counted outside
    return flops


def stage_seconds(model: torch.nn.Module, forward: Callable[[], object], repeats: int) -> dict[str, float]:
    """Median seconds per stage over ``repeats`` forwards after a warm-up (``OUTSIDE``: the rest)."""
    starts: dict[str, float] = {}
    runs: dict[str, list[float]] = defaultdict(list)
    handles = []
    modules = dict(model.named_modules())
    for stage in stage_names(model):

        def before(_module, _inputs, stage=stage):
            starts[stage] = time.perf_counter()

        def after(_module, _inputs, _output, stage=stage):
            runs[stage].append(time.perf_counter() - starts[stage])

        handles.append(modules[stage].register_forward_pre_hook(before))
        handles.append(modules[stage].register_forward_hook(after))
    try:
        forward()
        runs.clear()
        totals = []
        for _ in range(repeats):
            start = time.perf_counter()
            forward()
            totals.append(time.perf_counter() - start)
    finally:
        for handle in handles:
            handle.remove()
    per_forward = {stage: [sum(values[k::repeats]) for k in range(repeats)] for stage, values in runs.items()}
    outside = [totals[k] - sum(values[k] for values in per_forward.values()) for k in range(repeats)]
    seconds = {stage: statistics.median(values) for stage, values in per_forward.items()}
    seconds[OUTSIDE] = statistics.median(outside)
    seconds["forward"] = statistics.median(totals)
    return seconds


def profile_table(model: torch.nn.Module, batch: dict[str, torch.Tensor], repeats: int = 5) -> list[str]:
    """The printed profile of ``model(batch)`` (eval mode, no gradients), the matmul ceiling first."""
    ceiling = matmul_gflops()

    def forward():
        return model(batch)

    with torch.no_grad():
        flops = stage_flops(model, forward)
        seconds = stage_seconds(model, forward, repeats)
    lines = [
        f"float32 matmul 2048^3 at {torch.get_num_threads()} threads: {ceiling:.1f} GFLOP/s (the ceiling)",
        f"{'stage':<22} {'ms':>8} {'share':>6} {'GFLOP':>7} {'GFLOP/s':>8} {'of ceiling':>10}",
    ]
    total_flops = sum(flops.values())
    for stage in [*flops, "forward"]:
        gflop = total_flops if stage == "forward" else flops[stage]
        ms = 1000 * seconds[stage]
        rate = gflop / seconds[stage] if seconds[stage] > 0 else float("nan")
        share = seconds[stage] / seconds["forward"]
        lines.append(
            f"{stage:<22} {ms:8.1f} {100 * share:5.1f}% {gflop:7.2f} {rate:8.1f} {100 * rate / ceiling:9.1f}%"
        )
    return lines


def main() -> None:
    from evstereo.inference.predictor import Predictor, PredictorOptions
    from evstereo.models.example_input import random_batch

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="small-synthetic")
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    print(machine_description())
    model = Predictor(PredictorOptions(args.model)).model.network  # as predict runs it: BatchNorm folded
    batch = {
        key: value
        for key, value in random_batch(1, args.height, args.width, model.config.num_channels).items()
        if key.endswith(("_mes", "_motion"))
    }
    print(f"{args.model} at {args.height}x{args.width}, {torch.get_num_threads()} threads")
    print("\n".join(profile_table(model, batch, args.repeats)))


if __name__ == "__main__":
    main()

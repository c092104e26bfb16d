"""Benchmark: training and evaluation throughput of the engine, data loading included.

CPU: the `small` model on the synthetic `demo` preset exactly as `configs/demo.yaml` trains it
(DataLoader workers, int8 MES codes expanded on the device), against the same optimiser steps on
one batch held in memory (the compute alone: the ratio is what loading costs), and evaluation of
whole 144x192 frames. GPU (when there is one): the `paper` model on 432x576 crops, batch 4,
float32 and bfloat16 autocast, on random inputs (the GPU's speed, not the disk's).

    python benchmarks/bench_engine.py [--data DIR] [--steps 30] [--workers 1]

The demo data set is generated into --data when absent (about a minute).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import statistics
import time
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from common import machine_description
from evstereo.data import DsecStereo, expand_mes_batch
from evstereo.engine.demo import demo_config
from evstereo.engine.inference import autocast, predict_frames, to_device
from evstereo.losses import LossConfig, compute_loss
from evstereo.models import create_model, random_batch
from evstereo.synthetic import generate

WARMUP_STEPS = 3


def median_step_time(
    model, batches, steps: int, loss_config: LossConfig, device: torch.device, amp: str
) -> float:
    """Median seconds of one optimiser step over ``steps`` steps after the warm-up; batches are fetched inside."""
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)
    times = []
    for _ in range(steps + WARMUP_STEPS):
        if device.type == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        batch = to_device(next(batches), device)
        if "left_mes_code" in batch:
            batch = expand_mes_batch(batch, model.config.num_channels)
        with autocast(device, amp):
            loss, _ = compute_loss(model(batch), batch, loss_config, model.config.max_disparity)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if device.type == "cuda":
            torch.cuda.synchronize()
        times.append(time.perf_counter() - start)
    return statistics.median(times[WARMUP_STEPS:])


def train_throughput(config, steps: int, workers: int) -> dict:
    """Seconds per step with the DataLoader, and on one resident batch (compute only)."""
    train_set = DsecStereo.from_config(config.data, config.data.train_split, augment=True, compact_mes=True)
    train_set.augmentation_seed = 0
    loader = DataLoader(
        train_set, batch_size=config.train.batch_size, shuffle=True, num_workers=workers, drop_last=True
    )
    model = create_model(config.model).train()
    loss_config = config.loss
    cpu = torch.device("cpu")
    loaded = median_step_time(
        model, itertools.chain.from_iterable(itertools.repeat(loader)), steps, loss_config, cpu, "off"
    )
    resident = next(iter(loader))
    compute = median_step_time(model, itertools.repeat(resident), steps, loss_config, cpu, "off")
    return {
        "s_per_step": loaded,
        "compute_s_per_step": compute,
        "samples_per_s": config.train.batch_size / loaded,
    }


def eval_throughput(config, frames: int) -> dict:
    """Frames per second of ``predict_frames`` on ``frames`` whole test frames (loading included), after 2 warm-up frames."""
    test_set = DsecStereo.from_config(config.data, config.data.test_split, augment=False)
    model = create_model(config.model).eval()
    cpu = torch.device("cpu")
    for _ in predict_frames(model, test_set, cpu, indices=list(range(min(2, len(test_set))))):
        pass
    indices = list(range(min(frames, len(test_set))))
    start = time.perf_counter()
    for _ in predict_frames(model, test_set, cpu, indices=indices):
        pass
    return {
        "frames_per_s": len(indices) / (time.perf_counter() - start),
        "size": f"{test_set.height}x{test_set.width}",
    }


def gpu_throughput(steps: int) -> list[str]:
    """The ``paper`` model on 432x576 crops, batch 4, float32 and bfloat16 autocast, random inputs."""
    device = torch.device("cuda")
    model = create_model("paper").to(device).train()
    b, h, w = 4, 432, 576
    batch = random_batch(b, h, w, max_disparity=150.0, device=device)
    loss_config = LossConfig()
    lines = []
    for amp in ("off", "bf16"):
        torch.cuda.reset_peak_memory_stats()
        step = median_step_time(model, itertools.repeat(batch), steps, loss_config, device, amp)
        peak = torch.cuda.max_memory_allocated() / 2**30
        lines.append(
            f"paper 432x576 batch 4, amp={amp}: {1 / step:.2f} steps/s, {b / step:.1f} samples/s, peak {peak:.1f} GiB"
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("data/demo"), help="the demo data set")
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument(
        "--workers", type=int, default=None, help="DataLoader workers (default: the demo config's)"
    )
    parser.add_argument("--eval-frames", type=int, default=30)
    args = parser.parse_args()
    print(machine_description())
    if not (args.data / "meta.yaml").is_file():
        print(f"generating the demo data set into {args.data} ...")
        generate("demo", args.data, progress=False)
    config = demo_config()
    config = dataclasses.replace(config, data=dataclasses.replace(config.data, root=str(args.data)))
    workers = config.data.num_workers if args.workers is None else args.workers
    train = train_throughput(config, args.steps, workers)
    size = (
        "whole frames" if config.data.crop is None else "x".join(map(str, config.data.crop[::-1])) + " crops"
    )
    print(
        f"train, small, {size}, batch {config.train.batch_size}, {workers} workers: "
        f"{train['s_per_step']:.3f} s/step = {1 / train['s_per_step']:.2f} steps/s, {train['samples_per_s']:.1f} samples/s"
    )
    print(
        f"  same steps on one resident batch (compute only): {train['compute_s_per_step']:.3f} s/step; "
        f"loading costs x{train['s_per_step'] / train['compute_s_per_step']:.2f}"
    )
    evaluation = eval_throughput(config, args.eval_frames)
    print(
        f"evaluate, small, whole {evaluation['size']} frames, batch 1: {evaluation['frames_per_s']:.1f} frames/s"
    )
    if torch.cuda.is_available():
        for line in gpu_throughput(args.steps):
            print(line)
    else:
        print("no GPU on this machine: the paper-model GPU figures were not measured")


if __name__ == "__main__":
    main()

"""Benchmark: training and evaluation throughput of the engine, data loading included.

CPU: the `small` model on the synthetic `demo` preset exactly as `configs/demo.yaml` trains it
(DataLoader workers, int8 MES codes expanded on the device), against the same optimiser steps on
one batch held in memory (the compute alone: the ratio is what loading costs), and evaluation of
whole 144x192 frames. GPU (when there is one): the `paper` model on 432x576 crops, batch 4,
float32 and bfloat16 autocast, on random inputs (the GPU's speed, not the disk's).

    python benchmarks/bench_engine.py [--data DIR] [--steps 30] [--workers 1]

The demo data set is generated into --data when absent (about a minute).

``--compare REV`` times the training step of this checkout against git revision ``REV`` instead:
``REV`` is exported with ``git archive`` into a temporary folder and each round runs one process
per revision, alternately (the order flips every round), each importing its own ``evstereo``.
Each process builds ``_Trainer`` from its revision's ``configs/demo.yaml`` (so the same seed, the
same initial weights and the same batches; see ``train_step_worker.py``), takes the first ``--batches`` batches of its loader
into memory and times ``--steps`` calls of ``_Trainer._train_step`` after a warm-up, with
``--threads`` torch threads (also passed as ``EVSTEREO_NUM_THREADS``). The first step's loss parts
and gradients of the two revisions are compared. It prints every round, the medians, the median
of the per-round ratios, the machine and the load average:

    python benchmarks/bench_engine.py --compare cd86e8d [--rounds 5] [--steps 10] [--threads 1]

``--compare REV --defaults`` measures what a user gets instead: each process runs its revision's
whole ``train`` of ``configs/demo.yaml`` with a time budget of ``--budget`` seconds, as ``evstereo
demo`` does (its DataLoader worker, its thread policy, no ``EVSTEREO_NUM_THREADS``), one process
at a time, the revisions taking turns (the order flips every round). Speed: steps per second
between the first logged step at or after ``--skip`` and the last (both revisions log every step) (start-up, the first steps and
this checkout's thread trial left out), and over the whole run. It prints every round, the
medians and the median of the per-round ratios:

    python benchmarks/bench_engine.py --compare cd86e8d --defaults [--rounds 3] [--budget 90] [--skip 25]
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from common import export_revision, machine_description
from evstereo.apps.demo import demo_config
from evstereo.data import DsecStereo, expand_mes_batch
from evstereo.experiment.device import autocast, to_device
from evstereo.losses import LossConfig, compute_loss
from evstereo.models import create_model, random_batch
from evstereo.synthetic import generate
from evstereo.training.evaluation import predict_frames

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


class StepWorker:
    """A ``train_step_worker.py`` process for the revision under ``src``, stepped on request."""

    def __init__(self, src: Path, args, threads: int, first_step: Path):
        spec = {
            "src": str(src),
            "data": str(args.data.resolve()),
            "batches": args.batches,
            "threads": threads,
            "first_step": str(first_step),
        }
        env = {**os.environ, "EVSTEREO_NUM_THREADS": str(threads), "PYTHONPATH": str(src / "src")}
        worker = Path(__file__).with_name("train_step_worker.py")
        self.src = src
        self.process = subprocess.Popen(
            [sys.executable, str(worker), json.dumps(spec)],
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        self._expect("READY")

    def _expect(self, prefix: str) -> str:
        for line in self.process.stdout:
            if line.startswith(prefix):
                return line.removeprefix(prefix).strip()
        raise RuntimeError(f"the worker for {self.src} stopped (exit code {self.process.wait()})")

    def step(self) -> dict:
        self.process.stdin.write("step\n")
        self.process.stdin.flush()
        return json.loads(self._expect("STEP"))

    def close(self) -> None:
        if self.process.poll() is None:
            self.process.stdin.write("quit\n")
            self.process.stdin.close()
        self.process.wait()


def first_step_differences(baseline: Path, candidate: Path) -> tuple[float, float, float, str]:
    """How far the candidate's first step is from the baseline's, relative to the baseline's.

    Returns the loss's relative difference, that of the whole gradient (all parameters, L2), and
    the largest per-parameter one (L2) with its parameter's name; parameters whose gradient is
    float noise in exact arithmetic (below 1e-6 of the largest parameter's norm, e.g. the bias
    of a convolution that a BatchNorm follows) are left out of the last.
    """
    a, b = torch.load(baseline), torch.load(candidate)
    if a["grads"].keys() != b["grads"].keys():
        raise RuntimeError("the two revisions' models have different parameters")
    loss = abs(a["loss"] - b["loss"]) / max(abs(a["loss"]), 1e-12)
    norms = {name: float(grad.norm()) for name, grad in a["grads"].items()}
    differences = {name: float((grad - b["grads"][name]).norm()) for name, grad in a["grads"].items()}
    total = sum(d * d for d in differences.values()) ** 0.5 / sum(n * n for n in norms.values()) ** 0.5
    floor = 1e-6 * max(norms.values())
    worst, worst_name = 0.0, ""
    for name, norm in norms.items():
        if norm > floor and differences[name] / norm > worst:
            worst, worst_name = differences[name] / norm, name
    return loss, total, worst, worst_name


def compare(args) -> None:
    print(machine_description())
    if not (args.data / "meta.yaml").is_file():
        print(f"generating the demo data set into {args.data} ...")
        generate("demo", args.data, progress=False)
    here = Path(__file__).resolve().parent.parent
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "baseline").mkdir()
        commit = export_revision(args.compare, tmp / "baseline")
        sources = {f"baseline {commit}": tmp / "baseline", "this checkout": here}
        candidate_threads = args.threads if args.candidate_threads is None else args.candidate_threads
        threads = dict(zip(sources, (args.threads, candidate_threads)))
        print(
            f"demo training step (small, whole 144x192 frames, batch 2), torch threads: "
            f"{args.threads} baseline, {candidate_threads} this checkout; "
            f"{args.rounds} rounds of one process per revision, {args.steps} steps each after "
            f"{WARMUP_STEPS} warm-up, the two processes stepping alternately; "
            f"load average {os.getloadavg()[0]:.2f}"
        )
        times = {name: [] for name in sources}
        ratios, cpu_ratios = [], []
        for round_index in range(args.rounds):
            workers = {
                name: StepWorker(src, args, threads[name], tmp / f"first_step_{index}.pt")
                for index, (name, src) in enumerate(sources.items())
            }
            try:
                order = list(sources) if round_index % 2 == 0 else list(sources)[::-1]
                for index in range(WARMUP_STEPS + args.steps):
                    step = {name: workers[name].step() for name in order}
                    if index < WARMUP_STEPS:
                        continue
                    base, cand = (step[name] for name in sources)
                    for name in sources:
                        times[name].append(step[name])
                    ratios.append(base["s"] / cand["s"])
                    cpu_ratios.append(base["cpu_s"] / cand["cpu_s"])
            finally:
                for worker in workers.values():
                    worker.close()
            recent = ratios[-args.steps :]
            print(
                f"round {round_index + 1}: median per-step ratio x{statistics.median(recent):.2f} "
                f"(min x{min(recent):.2f}, max x{max(recent):.2f}); load {os.getloadavg()[0]:.2f}"
            )
        loss, grad, worst, worst_name = first_step_differences(
            tmp / "first_step_0.pt", tmp / "first_step_1.pt"
        )
    for name in sources:
        wall = statistics.median(t["s"] for t in times[name])
        cpu = statistics.median(t["cpu_s"] for t in times[name])
        print(
            f"{name}: median {wall * 1e3:.0f} ms per step = {1 / wall:.2f} steps/s (CPU {cpu * 1e3:.0f} ms)"
        )
    print(
        f"speed-up, median of the {len(ratios)} paired steps: x{statistics.median(ratios):.2f} wall, "
        f"x{statistics.median(cpu_ratios):.2f} CPU time; load average {os.getloadavg()[0]:.2f}"
    )
    print(
        f"first step, this checkout against the baseline: loss differs by {loss:.1e} (relative), the "
        f"gradient by {grad:.1e} (relative L2 over all parameters), at most {worst:.1e} for one "
        f"parameter ({worst_name})"
    )


def run_speed(metrics: Path, skip: int) -> dict:
    """Steps per second of a finished run from its ``metrics.jsonl``: after step ``skip`` (after the
    first half of the run's steps when it made fewer than ``skip + 2``), and overall."""
    records = [json.loads(line) for line in metrics.read_text().splitlines() if line.strip()]
    steps = [r for r in records if r.get("kind", "train") == "train" and "time_s" in r]
    if len(steps) < 4:
        raise RuntimeError(f"{metrics}: fewer than four logged steps: raise --budget")
    first = skip if steps[-1]["step"] >= skip + 2 else steps[-1]["step"] // 2
    later = [r for r in steps if r["step"] >= first]
    chosen = [r["threads"] for r in records if r.get("kind") == "threads"]
    return {
        "steady": (later[-1]["step"] - later[0]["step"]) / (later[-1]["time_s"] - later[0]["time_s"]),
        "overall": steps[-1]["step"] / steps[-1]["time_s"],
        "steps": steps[-1]["step"],
        "from_step": first,
        "threads": chosen[0] if chosen else None,
    }


def compare_defaults(args) -> None:
    """Whole time-budgeted demo runs of this checkout and of ``args.compare``, taking turns."""
    print(machine_description())
    if not (args.data / "meta.yaml").is_file():
        print(f"generating the demo data set into {args.data} ...")
        generate("demo", args.data, progress=False)
    here = Path(__file__).resolve().parent.parent
    worker = Path(__file__).with_name("train_run_worker.py")
    env = {key: value for key, value in os.environ.items() if key != "EVSTEREO_NUM_THREADS"}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "baseline").mkdir()
        commit = export_revision(args.compare, tmp / "baseline")
        sources = {f"baseline {commit}": tmp / "baseline", "this checkout": here}
        print(
            f"demo training at defaults (configs/demo.yaml, time budget {args.budget:.0f} s, no thread "
            f"override), {args.rounds} rounds of one run per revision, one at a time; steady speed "
            f"from step {args.skip}; load average {os.getloadavg()[0]:.2f}"
        )
        speeds = {name: [] for name in sources}
        for round_index in range(args.rounds):
            order = list(sources) if round_index % 2 == 0 else list(sources)[::-1]
            for name in order:
                run_dir = tmp / f"run_{round_index}_{len(speeds[name])}_{name.split()[0]}"
                spec = {
                    "src": str(sources[name]),
                    "data": str(args.data.resolve()),
                    "run_dir": str(run_dir),
                    "budget_s": args.budget,
                }
                subprocess.run(
                    [sys.executable, str(worker), json.dumps(spec)],
                    env={**env, "PYTHONPATH": str(sources[name] / "src")},
                    check=True,
                    stdout=subprocess.DEVNULL,
                )
                speeds[name].append(run_speed(run_dir / "metrics.jsonl", args.skip))
                speed = speeds[name][-1]
                print(
                    f"round {round_index + 1}, {name}: {speed['steady']:.2f} steps/s steady, "
                    f"(from step {speed['from_step']}), {speed['overall']:.2f} overall, {speed['steps']} steps, thread trial chose "
                    f"{speed['threads']}; load {os.getloadavg()[0]:.2f}",
                    flush=True,
                )
    base, cand = (speeds[name] for name in sources)
    for kind in ("steady", "overall"):
        ratios = [c[kind] / b[kind] for b, c in zip(base, cand)]
        print(
            f"{kind}: baseline {statistics.median(b[kind] for b in base):.2f} steps/s, this checkout "
            f"{statistics.median(c[kind] for c in cand):.2f}; ratio per round "
            f"{', '.join(f'x{r:.2f}' for r in ratios)}; median x{statistics.median(ratios):.2f}"
        )
    print(f"load average {os.getloadavg()[0]:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("data/demo"), help="the demo data set")
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument(
        "--workers", type=int, default=None, help="DataLoader workers (default: the demo config's)"
    )
    parser.add_argument("--eval-frames", type=int, default=30)
    parser.add_argument("--compare", metavar="REV", help="time the training step against git revision REV")
    parser.add_argument("--rounds", type=int, default=5, help="--compare: processes per revision")
    parser.add_argument("--batches", type=int, default=4, help="--compare: resident batches cycled through")
    parser.add_argument("--threads", type=int, default=1, help="--compare: torch threads in both revisions")
    parser.add_argument(
        "--candidate-threads", type=int, help="--compare: torch threads of this checkout, if not --threads"
    )
    parser.add_argument(
        "--defaults", action="store_true", help="--compare: whole demo runs at defaults (no thread override)"
    )
    parser.add_argument("--budget", type=float, default=90.0, help="--defaults: seconds of training per run")
    parser.add_argument("--skip", type=int, default=25, help="--defaults: steady speed from this step")
    args = parser.parse_args()
    if args.compare and args.defaults:
        compare_defaults(args)
        return
    if args.compare:
        args.steps = 10 if args.steps == parser.get_default("steps") else args.steps
        compare(args)
        return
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

"""The GPU check of issue 21: one script, under 8 minutes on one GPU; skips (exit 0) without CUDA.

    python benchmarks/gpu_check.py [--config configs/dsec.yaml] [--pairs 4] [--steps 4]

1. One training step of the config (random batches at its crop, ``--pairs`` stereo pairs: a GPU's
   share of batch 16 on 4 GPUs) in fp32 and under bf16 autocast: ``torch.cuda.max_memory_allocated``
   against ``evstereo plan``'s figure for one GPU, and training samples/s over ``--steps`` steps
   after a first one.
2. The ``paper`` model's inference at 480x640 (batch 1, eval mode) in fp32 and bf16: frames/s
   (goal: >= 20 Hz).
3. Where 2 GPUs exist: two NCCL processes train 3 DDP steps of the ``small`` model and must end with
   the same weights.

Prints a table and the machine. Nothing is downloaded; data are random batches in the model's contract.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import torch

from evstereo.experiment.config import load_experiment, resolve
from evstereo.experiment.device import autocast
from evstereo.losses import compute_loss
from evstereo.models import create_model, random_batch
from evstereo.training.memory_plan import GIB, estimate, probe_step

REPO = Path(__file__).resolve().parents[1]
INFERENCE_SIZE = (480, 640)
INFERENCE_FRAMES = 20
TARGET_HZ = 20.0


def machine() -> str:
    props = torch.cuda.get_device_properties(0)
    return (
        f"{props.name} ({props.total_memory / GIB:.1f} GiB, compute capability {props.major}.{props.minor}), "
        f"{torch.cuda.device_count()} GPU(s); torch {torch.__version__}, CUDA {torch.version.cuda}, "
        f"cuDNN {torch.backends.cudnn.version()}; {platform.processor() or platform.machine()}, {os.cpu_count()} CPU cores"
    )


def training_step(config, pairs: int, steps: int, precision: str) -> tuple[float | None, float | None]:
    """Peak GiB of the first step and samples/s of the next ``steps``; (None, None) on out of memory."""
    device = torch.device("cuda", 0)
    torch.manual_seed(0)
    model = create_model(config.model).to(device).train()
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4, fused=True)
    height, width = config.data.crop
    batch = random_batch(pairs, height, width, config.model.num_channels, max_disparity=150.0, device=device)
    amp = "bf16" if precision == "bf16" else "off"  # bf16 keeps float32's range: no loss scaling

    def step() -> None:
        with autocast(device, amp):
            loss, _ = compute_loss(model(batch), batch, config.loss, config.model.max_disparity)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    try:
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
        step()
        torch.cuda.synchronize()
        peak = torch.cuda.max_memory_allocated() / GIB
        start = time.perf_counter()
        for _ in range(steps):
            step()
        torch.cuda.synchronize()
        rate = pairs * steps / (time.perf_counter() - start)
    except torch.cuda.OutOfMemoryError:
        peak = rate = None
    return peak, rate


def inference_hz(precision: str) -> float:
    device = torch.device("cuda", 0)
    model = create_model("paper").to(device).eval()
    batch = random_batch(1, *INFERENCE_SIZE, device=device)
    amp = "bf16" if precision == "bf16" else "off"
    with torch.inference_mode(), autocast(device, amp):
        for _ in range(3):
            model(batch)
        torch.cuda.synchronize()
        start = time.perf_counter()
        for _ in range(INFERENCE_FRAMES):
            model(batch)
        torch.cuda.synchronize()
    return INFERENCE_FRAMES / (time.perf_counter() - start)


def _ddp_worker(rank: int, world: int, port: int, results) -> None:
    import torch.distributed as dist

    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.cuda.set_device(rank)
    dist.init_process_group("nccl", rank=rank, world_size=world)
    device = torch.device("cuda", rank)
    torch.manual_seed(0)
    model = torch.nn.SyncBatchNorm.convert_sync_batchnorm(create_model("small")).to(device).train()
    ddp = torch.nn.parallel.DistributedDataParallel(model, device_ids=[rank], broadcast_buffers=False)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    config = resolve(load_experiment(REPO / "configs" / "tiny.yaml"))
    for step in range(3):
        batch = random_batch(2, 96, 144, seed=10 * step + rank, device=device)
        loss, _ = compute_loss(ddp(batch), batch, config.loss, config.model.max_disparity)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    checksum = torch.stack([p.detach().double().sum() for p in model.parameters()]).sum().view(1)
    gathered = [torch.zeros_like(checksum) for _ in range(world)]
    dist.all_gather(gathered, checksum)
    results[rank] = all(torch.equal(g, gathered[0]) for g in gathered)
    dist.destroy_process_group()


def ddp_smoke() -> str:
    if torch.cuda.device_count() < 2:
        return f"skipped: {torch.cuda.device_count()} GPU"
    import torch.multiprocessing as mp

    manager = mp.Manager()
    results = manager.dict()
    start = time.perf_counter()
    mp.spawn(_ddp_worker, args=(2, 29511, results), nprocs=2, join=True)
    same = all(results.get(rank, False) for rank in range(2))
    return f"{'same weights on both' if same else 'WEIGHTS DIFFER'} after 3 steps ({time.perf_counter() - start:.0f} s)"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(REPO / "configs" / "dsec.yaml"))
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--pairs", type=int, default=4, help="stereo pairs per training step (default 4)")
    parser.add_argument(
        "--steps", type=int, default=4, help="timed training steps after the first (default 4)"
    )
    args = parser.parse_args(argv)
    if not torch.cuda.is_available():
        why = "this torch build has no CUDA" if torch.version.cuda is None else "no GPU is visible"
        print(
            f"gpu_check: skipped: CUDA is not available ({why}; torch {torch.__version__}, {platform.machine()})"
        )
        return 0
    began = time.perf_counter()
    print(f"machine: {machine()}")
    config = resolve(load_experiment(args.config, args.overrides))
    height, width = config.data.crop
    probe = probe_step(config)
    rows = []
    for precision in ("fp32", "bf16"):
        planned = estimate(probe, height, width, args.pairs, 1, precision, config.model.checkpoint_mga).total
        peak, rate = training_step(config, args.pairs, args.steps, precision)
        torch.cuda.empty_cache()
        measured = "out of memory" if peak is None else f"{peak:.2f} GiB"
        ratio = "" if peak is None else f"{peak / planned:.2f}"
        speed = "" if rate is None else f"{rate:.2f}"
        rows.append(
            (
                f"train {Path(args.config).name} {args.pairs}x{height}x{width} {precision}",
                f"plan {planned:.2f} GiB",
                measured,
                ratio,
                speed,
            )
        )
    for precision in ("fp32", "bf16"):
        hz = inference_hz(precision)
        verdict = "meets" if hz >= TARGET_HZ else "below"
        rows.append(
            (
                f"infer paper {INFERENCE_SIZE[0]}x{INFERENCE_SIZE[1]} {precision}",
                "",
                f"{hz:.1f} Hz",
                f"{verdict} {TARGET_HZ:g} Hz",
                "",
            )
        )
    rows.append(("DDP 2 x NCCL, small model", "", ddp_smoke(), "", ""))
    header = ("what", "planned", "measured", "measured/plan", "train samples/s")
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    for row in [header, tuple("-" * w for w in widths), *rows]:
        print(" | ".join(str(cell).ljust(w) for cell, w in zip(row, widths)))
    print(
        f"total {time.perf_counter() - began:.0f} s; command: python benchmarks/gpu_check.py {' '.join(sys.argv[1:])}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

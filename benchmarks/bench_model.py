"""Benchmark: EV-MGDispNet on CPU: parameters, FLOPs, latency, peak memory; the deformable attention.

Parts (``--parts``, comma-separated, all by default):

- ``params``: parameters per module, ``paper`` and ``small``, with and without MGA.
- ``flops``: ``torch.utils.flop_counter.FlopCounterMode`` per module, ``paper`` at 480x640 and
  ``small`` at the demo size. It counts matrix products and convolutions only: not ``grid_sample``
  (deformable convolution sampling, warping), ``embedding_bag`` (the attention's gather), other
  gathers, BatchNorm / LayerNorm, activations, softmax, interpolation, pooling or elementwise work.
- ``paper``: eval forward (batch 1, 480x640, ``torch.inference_mode``) of ``paper`` and of ``paper``
  without MGA, the time of each stage, and a large float32 matmul for the machine's reference rate.
- ``mga_depth``: the MGA of ``configs/dsec.yaml`` (6 encoder layers, FFN 1024, Deformable DETR's
  sizes) against the ``paper`` preset's (1 layer, FFN 256): eval forward at 480x640 as ``paper``,
  the MGA stage's time, FLOPs and parameters.
- ``small``: ``small`` eval forward (batch 1, 144x192) and a training step (batch 4, 96x128:
  forward, loss, backward, Adam step), with and without MGA.
- ``attention``: multi-scale deformable attention at the MGA shapes of a 480x640 input (six levels
  160x214, 80x107, 40x54 twice; d_model 128, 8 heads, 4 points; every token a query) against the
  straightforward formulation (per level ``grid_sample``, stack, weight, sum, as Deformable DETR's
  PyTorch core), forward and forward + backward, with the largest difference of their outputs.

The machine is shared, so timings compare configurations within one process: the baseline and
the candidate run alternately, ``--repeats`` rounds after one warm-up round each, and the report
gives the median wall time of each and the median of the per-round ratios (with the process CPU
time, which contention inflates less). Peak memory comes from a fresh subprocess per configuration:
its peak resident set size (``VmHWM``) minus its resident size just before the run (inputs and
model already built), i.e. what the computation itself allocates.

    python benchmarks/bench_model.py [--parts params,flops,paper,mga_depth,small,attention] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

import torch
import torch.nn.functional as F

from common import machine_description
from evstereo.losses import LossConfig, compute_loss
from evstereo.models import create_model, random_batch
from evstereo.models.ops import ms_deform_attn

PAPER_SIZE = (480, 640)
DEMO_EVAL_SIZE = (144, 192)
DEMO_TRAIN = (4, 96, 128)
ATTENTION_SHAPES = [(160, 214), (80, 107), (40, 54)] * 2
ATTENTION_CHANNELS, ATTENTION_HEADS, ATTENTION_POINTS = 128, 8, 4
GIB = 2**30


def rss_bytes() -> int:
    """Current resident set size of this process."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def peak_rss_bytes() -> int:
    """Peak resident set size of this process image (``VmHWM``; unlike ``ru_maxrss`` it does not
    inherit the resident size of the parent that forked it)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("no VmHWM in /proc/self/status")


def straightforward_ms_deform_attn(value, spatial_shapes, sampling_locations, attention_weights):
    """Deformable DETR's PyTorch core: per level grid_sample, stack, weight, sum. Shapes as ms_deform_attn."""
    n, _, heads, head_dim = value.shape
    _, num_queries, _, levels, points, _ = sampling_locations.shape
    value_levels = value.split([h * w for h, w in spatial_shapes], dim=1)
    grids = 2 * sampling_locations - 1
    samples = []
    for level, (h, w) in enumerate(spatial_shapes):
        planes = value_levels[level].flatten(2).transpose(1, 2).reshape(n * heads, head_dim, h, w)
        grid = grids[:, :, :, level].transpose(1, 2).flatten(0, 1)
        samples.append(
            F.grid_sample(planes, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
        )
    weights = attention_weights.transpose(1, 2).reshape(n * heads, 1, num_queries, levels * points)
    out = (torch.stack(samples, dim=-2).flatten(-2) * weights).sum(-1).view(n, heads * head_dim, num_queries)
    return out.transpose(1, 2).contiguous()


def attention_inputs(seed: int = 0):
    """Values, locations (reference points plus offsets of a few pixels) and softmax weights, batch 1."""
    gen = torch.Generator().manual_seed(seed)
    heads, points, levels = ATTENTION_HEADS, ATTENTION_POINTS, len(ATTENTION_SHAPES)
    tokens = sum(h * w for h, w in ATTENTION_SHAPES)
    head_dim = ATTENTION_CHANNELS // heads
    value = torch.randn(1, tokens, heads, head_dim, generator=gen)
    references = []
    for h, w in ATTENTION_SHAPES:
        y, x = torch.meshgrid((torch.arange(h) + 0.5) / h, (torch.arange(w) + 0.5) / w, indexing="ij")
        references.append(torch.stack((x, y), dim=-1).reshape(-1, 2))
    references = torch.cat(references).view(1, tokens, 1, 1, 1, 2)
    size = torch.tensor([(w, h) for h, w in ATTENTION_SHAPES], dtype=torch.float32).view(
        1, 1, 1, levels, 1, 2
    )
    offsets = torch.randn(1, tokens, heads, levels, points, 2, generator=gen) * 2
    locations = references + offsets / size
    logits = torch.randn(1, tokens, heads, levels * points, generator=gen)
    weights = logits.softmax(-1).view(1, tokens, heads, levels, points)
    return value, locations, weights


def peak_of(run) -> dict:
    """Memory one call of ``run()`` adds at its peak, and the process's peak (fresh process only)."""
    before = rss_bytes()
    run()
    return {"peak_bytes": peak_rss_bytes() - before, "process_peak_bytes": peak_rss_bytes()}


def interleaved_times(runs: dict, repeats: int) -> dict:
    """Wall and CPU seconds of each ``runs[name]()``, the runs alternating, after a warm-up round."""
    for run in runs.values():
        run()
    times = {name: {"wall": [], "cpu": []} for name in runs}
    for _ in range(repeats):
        for name, run in runs.items():
            wall, cpu = time.perf_counter(), time.process_time()
            run()
            times[name]["wall"].append(time.perf_counter() - wall)
            times[name]["cpu"].append(time.process_time() - cpu)
    return times


def model_run(spec: dict):
    """A callable running one forward (eval) or training step of a configuration, and its stage timer."""
    torch.manual_seed(0)
    model = create_model(spec["preset"], **spec["overrides"])
    batch = random_batch(spec["batch"], spec["height"], spec["width"])
    if spec["mode"] == "eval":
        model.eval()
        stages: dict[str, float] = {}
        modules = {"eaa": model.eaa, "features": model.features, "aggregation": model.aggregation}
        modules.update({f"refinement_{i}": r for i, r in enumerate(model.refinement)})
        if model.mga is not None:
            modules["mga"] = model.mga
        for name, module in modules.items():
            module.register_forward_pre_hook(
                lambda m, a, name=name: stages.__setitem__(name, -time.perf_counter())
            )
            module.register_forward_hook(
                lambda m, a, o, name=name: stages.__setitem__(name, stages[name] + time.perf_counter())
            )

        def run():
            with torch.inference_mode():
                model(batch)

        return run, stages

    model.train()
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)
    loss_config = LossConfig()

    def step():
        total, _ = compute_loss(model(batch), batch, loss_config, model.config.max_disparity)
        optimizer.zero_grad()
        total.backward()
        optimizer.step()

    return step, {}


def attention_run(implementation: str, direction: str):
    value, locations, weights = attention_inputs()
    function = ms_deform_attn if implementation == "package" else straightforward_ms_deform_attn
    if direction == "forward":

        def run():
            with torch.no_grad():
                function(value, ATTENTION_SHAPES, locations, weights)

        return run
    inputs = [t.clone().requires_grad_() for t in (value, locations, weights)]
    upstream = torch.randn(1, value.shape[1], ATTENTION_CHANNELS)

    def run_with_backward():
        out = function(inputs[0], ATTENTION_SHAPES, inputs[1], inputs[2])
        torch.autograd.grad(out, inputs, upstream)

    return run_with_backward


def worker_model_times(spec: dict) -> dict:
    runs, stage_timers = {}, {}
    for label, config in spec["configs"].items():
        runs[label], stage_timers[label] = model_run(config)
    times = interleaved_times(runs, spec["repeats"])
    return {"times": times, "stages": {label: dict(t) for label, t in stage_timers.items()}}


def worker_model_peak(spec: dict) -> dict:
    run, _ = model_run(spec["config"])
    return peak_of(run)


def worker_attention_times(spec: dict) -> dict:
    runs = {impl: attention_run(impl, spec["direction"]) for impl in ("straightforward", "package")}
    return {"times": interleaved_times(runs, spec["repeats"])}


def worker_attention_peak(spec: dict) -> dict:
    return peak_of(attention_run(spec["implementation"], spec["direction"]))


def worker_attention_difference(spec: dict) -> dict:
    value, locations, weights = attention_inputs()
    with torch.no_grad():
        fast = ms_deform_attn(value, ATTENTION_SHAPES, locations, weights)
        slow = straightforward_ms_deform_attn(value, ATTENTION_SHAPES, locations, weights)
    difference = (fast - slow).abs()
    return {"max_abs": difference.max().item(), "max_abs_output": slow.abs().max().item()}


WORKERS = {
    "model_times": worker_model_times,
    "model_peak": worker_model_peak,
    "attention_times": worker_attention_times,
    "attention_peak": worker_attention_peak,
    "attention_difference": worker_attention_difference,
}


def in_subprocess(kind: str, threads: int | None, **spec) -> dict:
    """Run one measurement in a fresh interpreter; its last stdout line is the JSON result."""
    command = [sys.executable, __file__, "--worker", json.dumps({"kind": kind, "threads": threads, **spec})]
    completed = subprocess.run(command, capture_output=True, text=True, check=False)
    if completed.returncode != 0:
        raise RuntimeError(f"worker {kind} {spec} failed:\n{completed.stderr}")
    return json.loads(completed.stdout.strip().splitlines()[-1])


def count_parameters(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def part_params() -> None:
    print("\n## Parameters per module")
    for preset in ("paper", "small"):
        for overrides in ({}, {"use_mga": False}):
            model = create_model(preset, **overrides)
            label = preset + (" without MGA" if overrides else "")
            modules = {name: count_parameters(child) for name, child in model.named_children()}
            details = ", ".join(f"{name} {count / 1e6:.3f} M" for name, count in modules.items())
            print(f"{label:20s} total {count_parameters(model) / 1e6:.3f} M: {details}")


def flops_per_module(preset: str, b: int, h: int, w: int, **overrides) -> dict[str, int]:
    from torch.utils.flop_counter import FlopCounterMode

    model = create_model(preset, **overrides).eval()
    batch = random_batch(b, h, w)
    counter = FlopCounterMode(display=False, depth=3)
    with torch.inference_mode(), counter:
        model(batch)
    counts = {name: sum(ops.values()) for name, ops in counter.get_flop_counts().items()}
    per_module = {"total": counts["Global"]}
    for name, child in model.named_children():
        if isinstance(child, torch.nn.ModuleList):  # not called itself: add up its members
            per_module[name] = sum(counts.get(f"EVMGDispNet.{name}.{i}", 0) for i in range(len(child)))
        else:
            per_module[name] = counts.get(f"EVMGDispNet.{name}", 0)
    return per_module


def part_flops() -> None:
    print("\n## FLOPs (FlopCounterMode: matmuls and convolutions only; see the module docstring)")
    for preset, (b, h, w) in (("paper", (1, *PAPER_SIZE)), ("small", (1, *DEMO_EVAL_SIZE))):
        for overrides in ({}, {"use_mga": False}):
            counts = flops_per_module(preset, b, h, w, **overrides)
            label = f"{preset}{' without MGA' if overrides else ''} {h}x{w}"
            details = ", ".join(f"{k} {v / 1e9:.1f}" for k, v in counts.items() if k != "total")
            print(f"{label:28s} {counts['total'] / 1e9:7.1f} GFLOP ({details})")


def matmul_rate(threads: int | None) -> float:
    if threads:
        torch.set_num_threads(threads)
    a, b = torch.randn(4096, 4096), torch.randn(4096, 4096)
    a @ b
    times = []
    for _ in range(3):
        start = time.perf_counter()
        a @ b
        times.append(time.perf_counter() - start)
    return 2 * 4096**3 / min(times) / 1e9


def load() -> str:
    return f"[load {os.getloadavg()[0]:.1f}]"


def summary(times: dict) -> str:
    runs = ", ".join(f"{t:.2f}" for t in times["wall"])
    return f"{statistics.median(times['wall']):.3f} s wall (runs {runs}), {statistics.median(times['cpu']):.2f} s CPU"


def memory(peak: dict) -> str:
    return f"peak +{peak['peak_bytes'] / GIB:.2f} GiB (process {peak['process_peak_bytes'] / GIB:.2f} GiB)"


def median_ratio(numerator: dict, denominator: dict, key: str = "wall") -> float:
    return statistics.median(n / d for n, d in zip(numerator[key], denominator[key]))


def compare_models(title: str, configs: dict, repeats: int, threads: int | None, with_stages: bool) -> dict:
    """Interleaved timings of ``configs`` (label -> spec) and each one's peak memory; prints and returns times."""
    print(title)
    result = in_subprocess("model_times", threads, configs=configs, repeats=repeats)
    for label, config in configs.items():
        peak = in_subprocess("model_peak", threads, config=config)
        line = f"  {label:24s} {summary(result['times'][label])}, {memory(peak)} {load()}"
        if with_stages:
            stages = ", ".join(f"{k} {v:.2f}" for k, v in result["stages"][label].items())
            line += f"\n  {'':24s} stages of the last run (s): {stages}"
        print(line)
    return result["times"]


def part_paper(repeats: int, threads: int | None) -> None:
    print(f"\n## paper, eval forward, batch 1, {PAPER_SIZE[0]}x{PAPER_SIZE[1]} {load()}")
    print(f"large float32 matmul: {matmul_rate(threads):.0f} GFLOP/s")
    spec = dict(preset="paper", batch=1, height=PAPER_SIZE[0], width=PAPER_SIZE[1], mode="eval")
    configs = {
        "paper without MGA": dict(spec, overrides={"use_mga": False}),
        "paper": dict(spec, overrides={}),
    }
    times = compare_models("", configs, repeats, threads, with_stages=True)
    ratio = median_ratio(times["paper"], times["paper without MGA"])
    cpu_ratio = median_ratio(times["paper"], times["paper without MGA"], "cpu")
    print(f"MGA adds {100 * (ratio - 1):.0f} % to the forward time ({100 * (cpu_ratio - 1):.0f} % CPU time)")


#: The MGA of configs/dsec.yaml (the GPU-scale choice of docs/model.md).
DSEC_MGA = {"mga_layers": 6, "mga_ffn_channels": 1024}


def part_mga_depth(repeats: int, threads: int | None) -> None:
    h, w = PAPER_SIZE
    print(f"\n## MGA depth and width: paper eval forward, batch 1, {h}x{w} {load()}")
    spec = dict(preset="paper", batch=1, height=h, width=w, mode="eval")
    configs = {
        "paper (MGA 1 x FFN 256)": dict(spec, overrides={}),
        "dsec.yaml (MGA 6 x FFN 1024)": dict(spec, overrides=DSEC_MGA),
    }
    result = in_subprocess("model_times", threads, configs=configs, repeats=repeats)
    for label, config in configs.items():
        overrides = config["overrides"]
        stage = result["stages"][label]["mga"]
        mga_flops = flops_per_module("paper", 1, h, w, **overrides)["mga"]
        params = count_parameters(create_model("paper", **overrides).mga)
        print(
            f"  {label:30s} {summary(result['times'][label])}; MGA stage {stage:.2f} s, "
            f"{mga_flops / 1e9:.1f} GFLOP, {params / 1e6:.3f} M parameters {load()}"
        )
    labels = list(configs)
    ratio = median_ratio(result["times"][labels[1]], result["times"][labels[0]])
    cpu_ratio = median_ratio(result["times"][labels[1]], result["times"][labels[0]], "cpu")
    print(f"  forward time x{ratio:.2f} ({cpu_ratio:.2f} in CPU time)")


def part_small(repeats: int, threads: int | None) -> None:
    h, w = DEMO_EVAL_SIZE
    b, th, tw = DEMO_TRAIN
    for mode, (batch, height, width), title in (
        ("eval", (1, h, w), f"\n## small, eval forward, batch 1, {h}x{w}"),
        (
            "train",
            (b, th, tw),
            f"\n## small, training step (forward, loss, backward, Adam), batch {b}, {th}x{tw}",
        ),
    ):
        spec = dict(preset="small", batch=batch, height=height, width=width, mode=mode)
        configs = {
            "small without MGA": dict(spec, overrides={"use_mga": False}),
            "small": dict(spec, overrides={}),
        }
        times = compare_models(title, configs, repeats, threads, with_stages=False)
        ratio = median_ratio(times["small"], times["small without MGA"])
        print(f"  MGA adds {100 * (ratio - 1):.0f} %")


def part_attention(repeats: int, threads: int | None) -> None:
    tokens = sum(h * w for h, w in ATTENTION_SHAPES)
    print(
        f"\n## multi-scale deformable attention: {tokens} queries over levels {ATTENTION_SHAPES}, "
        f"d_model {ATTENTION_CHANNELS}, {ATTENTION_HEADS} heads, {ATTENTION_POINTS} points"
    )
    for direction in ("forward", "forward+backward"):
        times = in_subprocess("attention_times", threads, direction=direction, repeats=repeats)["times"]
        peaks = {
            impl: in_subprocess("attention_peak", threads, implementation=impl, direction=direction)
            for impl in ("straightforward", "package")
        }
        for impl in ("straightforward", "package"):
            print(f"  {direction:17s} {impl:16s} {summary(times[impl])}, {memory(peaks[impl])} {load()}")
        speed = median_ratio(times["straightforward"], times["package"])
        cpu_speed = median_ratio(times["straightforward"], times["package"], "cpu")
        share = peaks["package"]["peak_bytes"] / peaks["straightforward"]["peak_bytes"]
        print(
            f"  {direction:17s} package: {speed:.1f}x faster ({cpu_speed:.1f}x less CPU time), "
            f"{100 * share:.0f} % of the peak memory"
        )
    difference = in_subprocess("attention_difference", threads)
    print(
        f"  largest |package - straightforward| {difference['max_abs']:.2e} "
        f"(outputs up to {difference['max_abs_output']:.2f})"
    )


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--parts", default="params,flops,paper,mga_depth,small,attention")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's choice)")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        spec = json.loads(args.worker)
        if spec.get("threads"):
            torch.set_num_threads(spec["threads"])
        print(json.dumps(WORKERS[spec.pop("kind")](spec)))
        return 0
    if args.threads:
        torch.set_num_threads(args.threads)
    print(machine_description())
    print("[load N]: the 1-minute load average of this shared machine when a figure was printed")
    parts = args.parts.split(",")
    unknown = set(parts) - {"params", "flops", "paper", "mga_depth", "small", "attention"}
    if unknown:
        parser.error(f"unknown parts: {', '.join(sorted(unknown))}")
    if "params" in parts:
        part_params()
    if "flops" in parts:
        part_flops()
    if "paper" in parts:
        part_paper(args.repeats, args.threads)
    if "mga_depth" in parts:
        part_mga_depth(args.repeats, args.threads)
    if "small" in parts:
        part_small(args.repeats, args.threads)
    if "attention" in parts:
        part_attention(args.repeats, args.threads)
    return 0


if __name__ == "__main__":
    sys.exit(main())

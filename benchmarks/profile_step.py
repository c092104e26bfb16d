"""Profile: where one training step of the demo goes, stage by stage, forward and backward.

The ``small`` model of ``configs/demo.yaml`` (whole 144x192 frames, batch 2, the demo's loss and
Adam) on a fixed random batch. ``torch.profiler`` records ``--steps`` steps after a warm-up; each
stage's forward is the span of its module (hooks open a ``record_function`` range around it) and
its backward is the time of the autograd nodes created inside that span (matched by the
profiler's sequence numbers). The table gives milliseconds per step and the share of the step.
It also lists the most expensive operators and counts the ``copy_`` calls.

    python benchmarks/profile_step.py [--threads 1] [--steps 5] [--amp off|bf16] [--top 25]

``--compile`` measures ``torch.compile`` of the model instead (inductor; the numba kernels are
``torch.library`` operators, so they stay in the graph): the first compiled step (compilation
included), then eager and compiled steps of two copies of the same model taking turns, their
medians, and the steps after which the compilation has paid for itself:

    python benchmarks/profile_step.py --compile [--threads 1] [--steps 5]
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import os
import statistics
import sys
import time
from collections import defaultdict

import torch
from torch.profiler import ProfilerActivity, profile, record_function

from common import machine_description
from evstereo.apps.demo import demo_config
from evstereo.experiment.device import autocast
from evstereo.losses import compute_loss
from evstereo.models import create_model, random_batch
from evstereo.models import evmgdispnet as network_module

DEMO_BATCH, DEMO_HEIGHT, DEMO_WIDTH = 2, 144, 192
STAGES = ("EAA", "features", "MGA", "cost", "aggregation", "disparity", "refinement", "loss")
BACKWARD_PREFIX = "autograd::engine::evaluate_function: "


def stage_hooks(model) -> list:
    """Open a ``record_function`` range named after its stage around each stage module's forward."""
    modules = {
        "EAA": [model.eaa],
        "features": [model.features],
        "MGA": [model.mga] if model.mga is not None else [],
        "aggregation": [model.aggregation],
        "refinement": list(model.refinement),
    }
    handles = []
    for name, stage_modules in modules.items():
        for module in stage_modules:
            ranges = []

            def enter(_module, _inputs, name=name, ranges=ranges):
                ranges.append(record_function(f"stage::{name}"))
                ranges[-1].__enter__()

            def leave(_module, _inputs, _output, ranges=ranges):
                ranges.pop().__exit__(None, None, None)

            handles.append(module.register_forward_pre_hook(enter))
            handles.append(module.register_forward_hook(leave))
    return handles


@contextlib.contextmanager
def ranged_functions():
    """Wrap the correlation pyramid and the disparity estimators of the network in stage ranges."""
    saved = network_module.correlation_pyramid, network_module.estimator

    def ranged(name, function):
        def call(*args, **kwargs):
            with record_function(f"stage::{name}"):
                return function(*args, **kwargs)

        return call

    network_module.correlation_pyramid = ranged("cost", saved[0])
    network_module.estimator = lambda *args, **kwargs: ranged("disparity", saved[1](*args, **kwargs))
    try:
        yield
    finally:
        network_module.correlation_pyramid, network_module.estimator = saved


def make_step(model, batch, loss_config, amp: str):
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4, weight_decay=1e-4, fused=True)
    device = torch.device("cpu")

    def step():
        with autocast(device, amp):
            with record_function("step::forward"):
                outputs = model(batch)
            with record_function("stage::loss"):
                loss, _ = compute_loss(outputs, batch, loss_config, model.config.max_disparity)
        optimizer.zero_grad(set_to_none=True)
        with record_function("step::backward"):
            loss.backward()
        with record_function("step::optimiser"):
            optimizer.step()

    return step


def stage_table(events, steps: int) -> list[tuple[str, float, float]]:
    """(stage, forward ms per step, backward ms per step) from the profiler's function events."""
    by_id = {}
    forward_ms = defaultdict(float)
    sequence_stage = {}
    for event in events:
        by_id[event.id] = event
    for event in events:
        if event.name.startswith("stage::"):
            stage = event.name.removeprefix("stage::")
            forward_ms[stage] += event.cpu_time_total / 1e3
    # Attribute each forward op (with a sequence number) to the innermost stage range containing it.
    for event in events:
        if event.sequence_nr < 0 or event.name.startswith(BACKWARD_PREFIX):
            continue
        parent = event.cpu_parent
        while parent is not None and not parent.name.startswith("stage::"):
            parent = parent.cpu_parent
        if parent is not None:
            sequence_stage.setdefault(event.sequence_nr, parent.name.removeprefix("stage::"))
    backward_ms = defaultdict(float)
    for event in events:
        if event.name.startswith(BACKWARD_PREFIX):
            stage = sequence_stage.get(event.sequence_nr, "other")
            backward_ms[stage] += event.cpu_time_total / 1e3
    names = [*STAGES, "other"]
    return [(name, forward_ms[name] / steps, backward_ms[name] / steps) for name in names]


def timed(step) -> float:
    start = time.perf_counter()
    step()
    return time.perf_counter() - start


def compare_compiled(model, batch, loss_config, args) -> None:
    """Eager against ``torch.compile`` of a copy of ``model``, steps taking turns after the compilation."""
    compiled_model = copy.deepcopy(model)
    eager = make_step(model, batch, loss_config, args.amp)
    compiled = make_step(torch.compile(compiled_model), batch, loss_config, args.amp)
    first_eager = timed(eager)
    compile_s = timed(compiled)
    print(f"first step: eager {first_eager:.1f} s, compiled {compile_s:.1f} s (compilation included)")
    for _ in range(2):
        eager(), compiled()
    times = {"eager": [], "compiled": []}
    for _ in range(args.steps):
        times["eager"].append(timed(eager))
        times["compiled"].append(timed(compiled))
    medians = {name: statistics.median(values) for name, values in times.items()}
    ratios = [e / c for e, c in zip(times["eager"], times["compiled"])]
    print(
        f"median step: eager {medians['eager'] * 1e3:.0f} ms, compiled {medians['compiled'] * 1e3:.0f} ms; "
        f"speed-up x{statistics.median(ratios):.2f} (median of {len(ratios)} paired steps); "
        f"load average {os.getloadavg()[0]:.2f}"
    )
    saved = medians["eager"] - medians["compiled"]
    if saved > 0:
        print(f"compilation paid back after {(compile_s - medians['compiled']) / saved:.0f} steps")
    else:
        print("compiled steps are not faster: the compilation never pays back")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--amp", choices=("off", "bf16"), default="off")
    parser.add_argument("--top", type=int, default=25, help="operators listed by self time")
    parser.add_argument("--compile", action="store_true", help="time torch.compile against eager instead")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(machine_description(), f"load average {os.getloadavg()[0]:.2f}", sep="; ")
    config = demo_config()
    torch.manual_seed(config.seed)
    model = create_model(config.model).train()
    loss_config = config.loss
    batch = random_batch(DEMO_BATCH, DEMO_HEIGHT, DEMO_WIDTH, max_disparity=40.0)
    if args.compile:
        compare_compiled(model, batch, loss_config, args)
        return 0
    step = make_step(model, batch, loss_config, args.amp)
    for _ in range(3):
        step()
    start = time.perf_counter()
    for _ in range(args.steps):
        step()
    plain_ms = (time.perf_counter() - start) / args.steps * 1e3

    handles = stage_hooks(model)
    with ranged_functions(), profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(args.steps):
            step()
    for handle in handles:
        handle.remove()
    events = prof.events()
    totals = {
        name: sum(e.cpu_time_total for e in events if e.name == f"step::{name}") / 1e3 / args.steps
        for name in ("forward", "backward", "optimiser")
    }
    profiled_ms = totals["forward"] + totals["backward"] + totals["optimiser"]
    profiled_ms += sum(e.cpu_time_total for e in events if e.name == "stage::loss") / 1e3 / args.steps
    print(
        f"demo step, small, {DEMO_BATCH}x{DEMO_HEIGHT}x{DEMO_WIDTH}, amp={args.amp}, {args.threads} thread(s): "
        f"{plain_ms:.0f} ms per step without the profiler, {profiled_ms:.0f} ms with it"
    )
    rows = stage_table(events, args.steps)
    print(f"\n{'stage':<12} {'forward ms':>10} {'backward ms':>11} {'total ms':>9} {'share':>6}")
    for name, fwd, bwd in rows:
        print(f"{name:<12} {fwd:>10.1f} {bwd:>11.1f} {fwd + bwd:>9.1f} {(fwd + bwd) / profiled_ms:>6.1%}")
    print(
        f"{'optimiser':<12} {totals['optimiser']:>10.1f} {'':>11} {totals['optimiser']:>9.1f} "
        f"{totals['optimiser'] / profiled_ms:>6.1%}"
    )
    print(f"(forward {totals['forward']:.1f} ms, backward {totals['backward']:.1f} ms per step)")
    copies = sum(1 for e in events if e.name == "aten::copy_") / args.steps
    print(f"aten::copy_ calls per step: {copies:.0f}")
    print()
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=args.top))
    return 0


if __name__ == "__main__":
    sys.exit(main())

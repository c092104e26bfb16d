"""The table of docs/gpu.md: ``evstereo plan`` of the packaged configs on 24, 40 and 80 GB cards.

    python benchmarks/plan_table.py

One CPU measurement per config (``probe_step``), then the plan for each card; prints a markdown table
and the machine. CPU-only configs train on whole frames (``data.crop: null``): planned at the frame
size of their synthetic preset (144x192).
"""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

from evstereo.experiment.config import load_experiment, resolve
from evstereo.training.memory_plan import format_plan, plan_memory, probe_step

REPO = Path(__file__).resolve().parents[1]
CARDS = (24, 40, 80)
ROWS = (
    ("dsec.yaml", 4, ()),
    ("dsec.yaml", 1, ()),
    ("dsec.yaml", 4, ("model.mga_layers=6", "model.mga_ffn_channels=1024")),
    ("demo.yaml", 1, ("data.crop=[144,192]",)),
)


def cell(plan) -> str:
    fits = [p for p in ("bf16", "fp32") if plan.fits(plan.current[p])]
    if fits:
        return ", ".join(f"{p} {plan.current[p].total:.1f}" for p in fits)
    options = [(change, o) for change, o in plan.suggestions if "GPUs" not in change]
    if not options:
        return "does not fit"
    change, option = min(options, key=lambda item: (item[1].precision != "bf16", -item[1].pairs_per_gpu))
    return f"{option.precision} with `{change}`: {option.total:.1f}"


def main() -> None:
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPU cores; {time.strftime('%Y-%m-%d')}"
    )
    header = (
        "| config | GPUs | pairs per GPU | fp32 GiB | bf16 GiB | "
        + " | ".join(f"{c} GB card" for c in CARDS)
        + " |"
    )
    lines = [header, "|" + "---|" * (5 + len(CARDS))]
    for name, gpus, overrides in ROWS:
        config = resolve(load_experiment(REPO / "configs" / name, list(overrides)))
        probe = probe_step(config)
        plans = [plan_memory(config, gpus, card, probe) for card in CARDS]
        current = plans[0].current
        label = name + (f" `{' '.join('--set ' + o for o in overrides)}`" if overrides else "")
        lines.append(
            f"| {label} | {gpus} | {current['fp32'].pairs_per_gpu} | {current['fp32'].total:.1f} | "
            f"{current['bf16'].total:.1f} | " + " | ".join(cell(p) for p in plans) + " |"
        )
        print(format_plan(plans[0], label), flush=True)
    print("\n".join(lines))


if __name__ == "__main__":
    main()

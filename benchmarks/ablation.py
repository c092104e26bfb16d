"""The paper's ablation study (Tables 2 and 4) on the synthetic `demo` set.

Four rows, as in paper Table 2, each trained with `configs/demo.yaml` for the same number of
optimiser steps (an equal step budget, as the paper's equal epochs: a time budget would hand the
cheaper ablations more steps and make every row depend on how busy the machine is) and for several
seeds, then evaluated on the held-out synthetic test sequences:

    full                       EV-MGDispNet
    w/o census                 census_weight = 0
    w/o EAA, census            use_eaa = false, census_weight = 0
    w/o MGA, EAA, census       use_mga = false, use_eaa = false, census_weight = 0

    python benchmarks/ablation.py --steps 1000 --seeds 0 1 --out ablation_runs [--data data/demo]

Prints (and writes to OUT/ablation.md / OUT/ablation.json) a Table 2-like table of MAE, RMSE, 1PE,
2PE (mean ± half the spread between seeds) and a Table 4-like table of PSNR / SSIM of E_EAA.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from pathlib import Path

import torch

from common import machine_description
from evstereo.apps.demo import demo_config
from evstereo.apps.report import consistency_summary
from evstereo.config import apply_overrides
from evstereo.data import DsecStereo
from evstereo.experiment.loading import load_trained_model
from evstereo.io_utils import json_text
from evstereo.synthetic import generate, read_meta
from evstereo.training.evaluation import evaluate_model
from evstereo.training.trainer import TrainingDiverged, train

ROWS = {
    "EV-MGDispNet": [],
    "w/o census loss": ["loss.census_weight=0"],
    "w/o EAA, census loss": ["loss.census_weight=0", "model.use_eaa=false"],
    "w/o MGA, EAA, census loss": ["loss.census_weight=0", "model.use_eaa=false", "model.use_mga=false"],
}
METRICS = ("mae", "rmse", "1pe", "2pe")


def run_name(row: str, seed: int) -> str:
    """The run directory's name of one row and seed, e.g. ``wo_census_loss_seed0``."""
    return f"{row.replace('/', '').replace(',', '').replace(' ', '_')}_seed{seed}"


def train_to_completion(config, run_dir: Path) -> tuple[int, float]:
    """Train ``run_dir`` to ``config.train.max_steps``, resuming an interrupted run.

    Returns the steps trained and the training seconds of all segments of the run (the seconds of a
    segment killed before it finished are not known and not counted).
    """
    seconds_file = run_dir / "train_seconds.json"
    # a run that stopped (even before its first checkpoint) continues; a new one starts
    result = train(config, run_dir, resume=(run_dir / "config.yaml").is_file())
    seconds = (json.loads(seconds_file.read_text()) if seconds_file.is_file() else 0.0) + result.train_seconds
    seconds_file.write_text(json.dumps(seconds))
    return result.steps, seconds


def run_row(name: str, overrides: list[str], seed: int, steps: int, data: Path, out: Path) -> dict:
    """Train (or finish training) and evaluate one row with one seed."""
    run_dir = out / run_name(name, seed)
    settings = [
        f"data.root={data}",
        f"seed={seed}",
        "train.device=cpu",
        f"train.max_steps={steps}",
        "train.progress=false",
    ]
    config = apply_overrides(demo_config(), [*overrides, *settings])
    record = {"row": name, "seed": seed}
    try:
        record["steps"], seconds = train_to_completion(config, run_dir)
    except TrainingDiverged as error:
        return {**record, "diverged": str(error), **dict.fromkeys((*METRICS, "psnr", "ssim"), math.nan)}
    model, trained, _ = load_trained_model(run_dir / "checkpoints" / "last.pt")
    test_set = DsecStereo.from_config(trained.data, trained.data.test_split, augment=False)
    result = evaluate_model(model, test_set, torch.device("cpu"))
    pooled = result.table.overall()["pooled"].as_dict()
    consistency = consistency_summary(result.consistency).get("All", {})
    return {
        **record,
        "train_minutes": seconds / 60,
        **{k: pooled[k] for k in METRICS},
        "psnr": consistency.get("psnr", math.nan),
        "ssim": consistency.get("ssim", math.nan),
    }


def mean_spread(values: list[float]) -> str:
    """``mean ± half the range`` of the seeds' values (``nan`` if a run diverged)."""
    mean = statistics.fmean(values)
    half = (max(values) - min(values)) / 2
    return f"{mean:.3f} ± {half:.3f}"


def tables(results: list[dict]) -> str:
    """The Table 2-like and Table 4-like markdown of the rows that were run."""
    names = list(dict.fromkeys(r["row"] for r in results))
    lines = [
        "| Ablation | MAE (px) | RMSE (px) | 1PE (%) | 2PE (%) | train min/run |",
        "|---|---|---|---|---|---|",
    ]
    for name in names:
        rows = [r for r in results if r["row"] == name]
        cells = [mean_spread([r[m] for r in rows]) for m in METRICS]
        minutes = [r["train_minutes"] for r in rows if "train_minutes" in r]
        cells.append(f"{statistics.fmean(minutes):.1f}" if minutes else "diverged")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += ["", "| Left-right consistency of E_EAA | PSNR (dB) | SSIM |", "|---|---|---|"]
    for name in names:
        rows = [r for r in results if r["row"] == name]
        lines.append(
            f"| {name} | {mean_spread([r['psnr'] for r in rows])} | {mean_spread([r['ssim'] for r in rows])} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000, help="optimiser steps of every run")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--data", type=Path, default=Path("data/demo"))
    parser.add_argument("--out", type=Path, default=Path("ablation_runs"))
    parser.add_argument("--rows", nargs="+", choices=list(ROWS), default=list(ROWS))
    args = parser.parse_args()
    print(machine_description())
    if not (args.data / "meta.yaml").is_file():
        generate("demo", args.data, progress=False)
    elif read_meta(args.data).config.name != "demo":
        raise SystemExit(
            f"{args.data} holds the synthetic preset {read_meta(args.data).config.name!r}, not 'demo'"
        )
    results = []
    start = time.perf_counter()
    for seed in args.seeds:
        for name in args.rows:
            result = run_row(name, ROWS[name], seed, args.steps, args.data, args.out)
            results.append(result)
            print(json_text(result), flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "ablation.json").write_text(json_text(results, indent=2))
    text = tables(results)
    (args.out / "ablation.md").write_text(text + "\n")
    print(text)
    print(
        f"{len(results)} runs of {args.steps} steps each, {(time.perf_counter() - start) / 60:.0f} min in all"
    )


if __name__ == "__main__":
    main()

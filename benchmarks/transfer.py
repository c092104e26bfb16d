"""Transfer between the synthetic scene families: train on one family (or a mixture), test on every family.

Every run trains the preset's experiment config (`configs/demo.yaml` for `demo`, the `small`
EV-MGDispNet) for the same number of optimiser steps (an equal step budget), on one training set:

    only F                  the training sequences of family F            (first seed)
    mixture                 the training sequences of all the families     (every seed)
    mixture without F       all the families but F                         (first seed)

and each trained model is evaluated on the test sequences of every family, and the "without F"
models also on the test sequences of the families they were trained on. Beside them, on the same
frames: StereoSGBM on event count images (its own pixels, with its density, and hole-filled;
settings tuned once on training frames of the mixture) and the constant median disparity of
those frames. The targets: the model trained without F beats hole-filled SGBM on F's test frames,
and its MAE there is at most 1.5x its MAE on the test frames of the families it was trained on.

    python benchmarks/transfer.py --steps 2000 --seeds 0 1 --out transfer_runs [--data data/demo]
    python benchmarks/transfer.py --preset tiny --steps 3 --families planes indoor --out /tmp/transfer

Resumable: a finished run (its last checkpoint at the step budget) and its evaluations are reused;
an interrupted run resumes from its last checkpoint; rows that train on the same sequences with the
same seed share one run. Writes OUT/transfer.json and OUT/transfer.md.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from pathlib import Path

import torch

from ablation import train_to_completion
from common import data_provenance, machine_description
from evstereo.apps.demo import baseline_tables, demo_config, tune_baselines
from evstereo.config import apply_overrides
from evstereo.data import DsecStereo
from evstereo.experiment.loading import load_trained_model
from evstereo.synthetic import FAMILIES, generate, read_meta
from evstereo.training.evaluation import evaluate_model
from evstereo.training.trainer import TrainingDiverged

METRICS = ("mae", "1pe")
BASELINES = ("sgbm", "sgbm_filled", "median")


def training_sets(families: list[str], seeds: list[int]) -> list[tuple[str, str, int]]:
    """(row name, training split, seed) of every run."""
    everything = "train:" + "+".join(families)
    runs = [(f"only {f}", f"train:{f}", seeds[0]) for f in families]
    runs += [("mixture", everything, seed) for seed in seeds]
    runs += [
        (f"mixture without {f}", "train:" + "+".join(g for g in families if g != f), seeds[0])
        for f in families
        if len(families) > 1
    ]
    return runs


def run_directory(out: Path, train_split: str, seed: int) -> Path:
    """One directory per training set and seed: rows that train on the same sequences share it
    (with two families, "only planes" is "mixture without indoor")."""
    return out / f"{train_split.replace(':', '_').replace('+', '-')}_seed{seed}"


def pooled(table) -> dict:
    errors = table.overall()["pooled"].as_dict()
    return {key: errors[key] for key in ("mae", "rmse", "1pe", "2pe", "density", "num_pixels", "num_images")}


def evaluate_run(run_dir: Path, test_splits: dict[str, str], device: torch.device) -> dict:
    """Metrics of the run's last checkpoint on every test split (cached in the run directory)."""
    cache_file = run_dir / "transfer_evaluation.json"
    checkpoint = run_dir / "checkpoints" / "last.pt"
    cached = json.loads(cache_file.read_text()) if cache_file.is_file() else {}
    stamp = checkpoint.stat().st_mtime_ns
    if cached.get("checkpoint_mtime_ns") != stamp:
        cached = {"checkpoint_mtime_ns": stamp, "splits": {}}
    missing = {name: split for name, split in test_splits.items() if name not in cached["splits"]}
    if missing:
        model, trained, _ = load_trained_model(checkpoint, device)
        for name, split in missing.items():
            dataset = DsecStereo.from_config(trained.data, split, augment=False)
            cached["splits"][name] = pooled(evaluate_model(model, dataset, device).table)
        cache_file.write_text(json.dumps(cached, indent=2))
    return cached["splits"]


def baseline_metrics(config, test_splits: dict[str, str], out: Path) -> dict:
    """SGBM and median metrics on every test split (settings tuned on the mixture's training frames)."""
    cache_file = out / "baselines.json"
    if cache_file.is_file():
        cached = json.loads(cache_file.read_text())
        if set(cached["splits"]) >= set(test_splits):
            return cached
    train_set = DsecStereo.from_config(config.data, config.data.train_split, augment=False)
    max_disparity = config.model.resolved().max_disparity
    baselines = tune_baselines(train_set, max_disparity)
    result = {"sgbm_params": baselines.info["sgbm_params"], "median_px": baselines.median_px, "splits": {}}
    for name, split in test_splits.items():
        test_set = DsecStereo.from_config(config.data, split, augment=False)
        tables = baseline_tables(test_set, baselines, max_disparity)
        result["splits"][name] = {method: pooled(table) for method, table in tables.items()}
    out.mkdir(parents=True, exist_ok=True)
    cache_file.write_text(json.dumps(result, indent=2))
    return result


def cell(values: list[dict], metric: str) -> str:
    numbers = [v[metric] for v in values]
    if any(math.isnan(n) for n in numbers):
        return "n/a"
    if len(numbers) == 1:
        return f"{numbers[0]:.2f}"
    return f"{statistics.fmean(numbers):.2f} ± {(max(numbers) - min(numbers)) / 2:.2f}"


def matrix_markdown(results: list[dict], baselines: dict, families: list[str]) -> str:
    header = "| Training set | " + " | ".join(f"{f}: MAE / 1PE" for f in families) + " |"
    lines = [header, "|---" * (len(families) + 1) + "|"]
    for row in dict.fromkeys(r["row"] for r in results):
        runs = [r for r in results if r["row"] == row]
        label = row if len(runs) == 1 else f"{row} ({len(runs)} seeds)"
        if any("diverged" in r for r in runs):
            lines.append(f"| {label} | " + " | ".join("diverged" for _ in families) + " |")
            continue
        cells = []
        for family in families:
            values = [r["test"][family] for r in runs]
            marker = " (held out)" if row == f"mixture without {family}" else ""
            cells.append(f"{cell(values, 'mae')} / {cell(values, '1pe')}{marker}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    names = {
        "sgbm": "SGBM, its own pixels",
        "sgbm_filled": "SGBM, holes filled",
        "median": "median predictor",
    }
    for method in BASELINES:
        cells = []
        for family in families:
            e = baselines["splits"][family][method]
            density = f" ({100 * e['density']:.0f} %)" if method == "sgbm" else ""
            cells.append(f"{e['mae']:.2f} / {e['1pe']:.2f}{density}")
        lines.append(f"| {names[method]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def targets_markdown(results: list[dict], baselines: dict, families: list[str]) -> str:
    lines = [
        "| Held-out family | MAE held out | MAE in family | ratio (<= 1.5) | SGBM filled | beats SGBM filled |",
        "|---|---|---|---|---|---|",
    ]
    for family in families:
        runs = [r for r in results if r["row"] == f"mixture without {family}" and "diverged" not in r]
        if not runs:
            continue
        held = runs[0]["test"][family]["mae"]
        in_family = runs[0]["test"]["in_family"]["mae"]
        filled = baselines["splits"][family]["sgbm_filled"]["mae"]
        lines.append(
            f"| {family} | {held:.2f} | {in_family:.2f} | {held / in_family:.2f} | {filled:.2f} | "
            f"{'yes' if held < filled else 'no'} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--preset", default="demo", choices=("demo", "tiny"), help="synthetic preset and its config"
    )
    parser.add_argument(
        "--data", type=Path, help="the data set (generated there if absent; default data/<preset>)"
    )
    parser.add_argument("--families", nargs="+", choices=FAMILIES, default=list(FAMILIES))
    parser.add_argument("--steps", type=int, default=2000, help="optimiser steps of every run")
    parser.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=[0, 1],
        help="seeds of the mixture row (the first for the others)",
    )
    parser.add_argument("--out", type=Path, default=Path("transfer_runs"))
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    print(machine_description())
    data = args.data or Path("data") / args.preset
    if not (data / "meta.yaml").is_file():
        generate(args.preset, data, progress=False)
    meta = read_meta(data)
    if meta.config.name != args.preset:
        raise SystemExit(f"{data} holds the synthetic preset {meta.config.name!r}, not {args.preset!r}")
    present = {s["family"] for s in meta.sequences}
    if not set(args.families) <= present:
        raise SystemExit(
            f"{data} has no sequences of {sorted(set(args.families) - present)} (it has {sorted(present)})"
        )
    device = torch.device(args.device)
    test_splits = {family: f"test:{family}" for family in args.families}
    settings = [f"data.root={data}", "data.val_split=", "train.progress=false", f"train.device={args.device}"]
    base = apply_overrides(demo_config(args.preset), settings)
    mixture = "+".join(args.families)
    baselines = baseline_metrics(
        apply_overrides(base, [f"data.train_split=train:{mixture}"]), test_splits, args.out
    )
    results = []
    start = time.perf_counter()
    for row, train_split, seed in training_sets(args.families, args.seeds):
        run_dir = run_directory(args.out, train_split, seed)
        config = apply_overrides(
            base,
            [
                f"data.train_split={train_split}",
                f"data.test_split=test:{mixture}",
                f"seed={seed}",
                f"train.max_steps={args.steps}",
            ],
        )
        record = {"row": row, "seed": seed, "train_split": train_split}
        try:
            record["steps"], seconds = train_to_completion(config, run_dir)
        except TrainingDiverged as error:
            results.append({**record, "diverged": str(error)})
            print(json.dumps(results[-1]), flush=True)
            continue
        splits = dict(test_splits)
        if row.startswith("mixture without"):
            splits["in_family"] = train_split.replace("train:", "test:", 1)
        record["train_minutes"] = seconds / 60
        record["test"] = evaluate_run(run_dir, splits, device)
        results.append(record)
        print(json.dumps({k: v for k, v in record.items() if k != "test"}), flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    content = {
        "preset": args.preset,
        **data_provenance(data),
        "steps": args.steps,
        "baselines": baselines,
        "runs": results,
    }
    (args.out / "transfer.json").write_text(json.dumps(content, indent=2))
    text = "\n\n".join(
        [
            f"Transfer matrix ({args.steps} steps per run, MAE in px / 1PE in %, pooled over each family's test frames):",
            matrix_markdown(results, baselines, args.families),
            "Targets (the model trained on the other families, on the held-out family):",
            targets_markdown(results, baselines, args.families),
        ]
    )
    (args.out / "transfer.md").write_text(text + "\n")
    print(text)
    print(f"{len(results)} runs of {args.steps} steps, {(time.perf_counter() - start) / 60:.1f} min in all")


if __name__ == "__main__":
    main()

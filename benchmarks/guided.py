"""Guided stereo on the synthetic `demo` set: the three ways of reading hints, and the hint sources.

Every row trains `configs/demo.yaml` (the `small` network, `indoor` held out) for the same number of
optimiser steps and seeds; the guided rows train with `data.hints` (half the samples hinted, half of
those by the proxy labels of their own events, the rest by a simulated LiDAR):

    unguided            no hints (the demo's recipe)
    (a) cost            hint_cost: a Gaussian around each hint added to every correlation volume
    (b) refinement      hint_refinement: hints and their confidence as inputs of both refinements
    (c) hallucination   hint_hallucination: a pattern written into both cameras' stacks
    (a)+(b), (a)+(b)+(c)

Each trained row is evaluated on the in-family test split (`test:-indoor`) and the held-out one
(`test:indoor`) with each hint source: none, `proxy` (self-guided: no ground truth), and the
simulated LiDAR `gt:0.01:0.5` and `gt:0.05:0.5` (1 % and 5 % of the pixels, 0.5 px noise: these use
the ground truth). Reference rows need no training of their own: the proxies alone (on their
pixels), the proxies pasted into the unguided row's map, StereoSGBM on its pixels and hole-filled.

    python benchmarks/guided.py --steps 1000 --seeds 0 1 --out guided_runs [--data data/demo]

Prints (and writes to OUT/guided.md, OUT/guided.json) one table per test split, mean ± half the
spread between seeds.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from ablation import train_to_completion
from common import machine_description
from evstereo.apps.demo import baseline_tables, demo_config, tune_baselines
from evstereo.config import apply_overrides
from evstereo.data import DsecStereo
from evstereo.experiment.loading import load_trained_model
from evstereo.guidance import ProxyHints, hint_source_from_spec, precompute_proxies
from evstereo.io_utils import json_text
from evstereo.metrics import MetricsTable, image_errors
from evstereo.synthetic import generate, read_meta
from evstereo.training.evaluation import evaluate_model

HINT_TRAINING = ["data.hints.probability=0.5", "data.hints.proxy_share=0.5"]
ROWS = {
    "unguided": [],
    "(a) cost": ["model.hint_cost=true", *HINT_TRAINING],
    "(b) refinement": ["model.hint_refinement=true", *HINT_TRAINING],
    "(c) hallucination": ["model.hint_hallucination=true", *HINT_TRAINING],
    "(a)+(b)": ["model.hint_cost=true", "model.hint_refinement=true", *HINT_TRAINING],
    "(a)+(b)+(c)": [
        "model.hint_cost=true",
        "model.hint_refinement=true",
        "model.hint_hallucination=true",
        *HINT_TRAINING,
    ],
}
SOURCES = ("none", "proxy", "gt:0.01:0.5", "gt:0.05:0.5")
SPLITS = {"in-family": "test:-indoor", "held-out indoor": "test:indoor"}
METRICS = ("mae", "1pe", "2pe", "density")


def run_name(row: str, seed: int) -> str:
    cleaned = "".join(c if c.isalnum() else "_" for c in row).strip("_")
    return f"{cleaned}_seed{seed}"


def pooled(table: MetricsTable) -> dict:
    errors = table.overall()["pooled"].as_dict()
    return {key: errors[key] for key in METRICS}


class Frames:
    """A test split with its proxies computed once, shared by every row."""

    def __init__(self, config, split: str):
        self.dataset = DsecStereo.from_config(config.data, split, augment=False)
        self.max_disparity = int(config.model.resolved().max_disparity)
        requests = [self.dataset.hint_request(i) for i in range(len(self.dataset))]
        self.proxies = precompute_proxies(requests, self.max_disparity, threads=2)

    def source(self, spec: str, seed: int):
        if spec == "proxy":
            return ProxyHints(self.max_disparity, stored=self.proxies)
        return hint_source_from_spec(spec, self.max_disparity, seed)

    def truth(self, index: int) -> tuple[np.ndarray, str, int]:
        number, frame = self.dataset.locate(index)
        sequence = self.dataset.sequences[number]
        return sequence.disparity(frame), sequence.name, int(sequence.timestamps[frame])


def evaluate_row(model, frames: Frames, sources: tuple[str, ...], seed: int) -> dict:
    """Pooled metrics of ``model`` with each hint source; for ``none`` also the proxies pasted
    into its map."""
    results = {}
    for spec in sources:
        frames.dataset.hint_source = frames.source(spec, seed)
        pasted = MetricsTable()

        def paste(frame, spec=spec, pasted=pasted):
            if spec != "none":
                return
            stored = frames.proxies[(frame.sequence, frame.timestamp_us)].maps()
            merged = np.where(stored.confidence > 0, stored.disparity, frame.disparity)
            pasted.add(
                image_errors(
                    torch.from_numpy(merged),
                    torch.from_numpy(frame.target),
                    torch.from_numpy(frame.valid),
                    frame.sequence,
                    frame.timestamp_us,
                )
            )

        result = evaluate_model(model, frames.dataset, torch.device("cpu"), on_frame=paste)
        results[spec] = pooled(result.table)
        if spec == "none":
            results["proxies pasted"] = pooled(pasted)
    frames.dataset.hint_source = None
    return results


def reference_rows(config, frames: dict[str, Frames]) -> dict:
    """The proxies alone and SGBM (tuned on the training frames), per split."""
    train_set = DsecStereo.from_config(config.data, config.data.train_split, augment=False)
    max_disparity = int(config.model.resolved().max_disparity)
    baselines = tune_baselines(train_set, max_disparity)
    rows = {}
    for name, split in frames.items():
        proxies = MetricsTable()
        for index in range(len(split.dataset)):
            truth, sequence, timestamp = split.truth(index)
            stored = split.proxies[(sequence, timestamp)].maps()
            answered = torch.from_numpy(stored.confidence > 0)
            proxies.add(
                image_errors(
                    torch.from_numpy(stored.disparity),
                    torch.from_numpy(truth),
                    torch.from_numpy(truth > 0),
                    sequence,
                    timestamp,
                    answered,
                )
            )
        tables = baseline_tables(split.dataset, baselines, max_disparity)
        rows[name] = {
            "proxies alone (their pixels)": pooled(proxies),
            "SGBM (its pixels)": pooled(tables["sgbm"]),
            "SGBM hole-filled": pooled(tables["sgbm_filled"]),
        }
    return rows


def mean_spread(values: list[float]) -> str:
    if len(values) == 1:
        return f"{values[0]:.3f}"
    mean = statistics.fmean(values)
    return f"{mean:.3f} ± {(max(values) - min(values)) / 2:.3f}"


def tables(results: list[dict], references: dict) -> str:
    lines = []
    for split in SPLITS:
        lines += [
            f"### {split} (`{SPLITS[split]}`)",
            "",
            "| row | hints at inference | MAE (px) | 1PE (%) | 2PE (%) | density (%) |",
            "|---|---|---|---|---|---|",
        ]
        for row in ROWS:
            runs = [r for r in results if r["row"] == row]
            if not runs:
                continue
            for spec in runs[0]["splits"][split]:
                cells = [mean_spread([r["splits"][split][spec][m] for r in runs]) for m in METRICS[:3]]
                density = 100 * statistics.fmean(r["splits"][split][spec]["density"] for r in runs)
                lines.append(f"| {row} | {spec} | " + " | ".join(cells) + f" | {density:.1f} |")
        for name, values in references[split].items():
            cells = [f"{values[m]:.3f}" for m in METRICS[:3]]
            lines.append(f"| {name} | — | " + " | ".join(cells) + f" | {100 * values['density']:.1f} |")
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000, help="optimiser steps of every run")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--data", type=Path, default=Path("data/demo"))
    parser.add_argument("--out", type=Path, default=Path("guided_runs"))
    parser.add_argument("--rows", nargs="+", choices=list(ROWS), default=list(ROWS))
    args = parser.parse_args()
    print(machine_description(), flush=True)
    if not (args.data / "meta.yaml").is_file():
        generate("demo", args.data, progress=False)
    elif read_meta(args.data).config.name != "demo":
        raise SystemExit(f"{args.data} holds the synthetic preset {read_meta(args.data).config.name!r}")
    base = apply_overrides(demo_config(), [f"data.root={args.data}"])
    start = time.perf_counter()
    frames = {name: Frames(base, split) for name, split in SPLITS.items()}
    references = reference_rows(base, frames)
    print(json_text(references), flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    results = []
    for seed in args.seeds:
        for row in args.rows:
            run_dir = args.out / run_name(row, seed)
            settings = [
                f"data.root={args.data}",
                f"seed={seed}",
                "train.device=cpu",
                f"train.max_steps={args.steps}",
                "train.progress=false",
            ]
            config = apply_overrides(demo_config(), [*ROWS[row], *settings])
            steps, seconds = train_to_completion(config, run_dir)
            model, _, _ = load_trained_model(run_dir / "checkpoints" / "last.pt")
            sources = SOURCES if config.model.resolved().uses_hints else ("none",)
            record = {"row": row, "seed": seed, "steps": steps, "train_minutes": seconds / 60, "splits": {}}
            for name, split in frames.items():
                record["splits"][name] = evaluate_row(model, split, sources, seed)
            results.append(record)
            print(json_text(record), flush=True)
            (args.out / "guided.json").write_text(
                json_text({"runs": results, "references": references}, indent=2)
            )
    text = tables(results, references)
    (args.out / "guided.md").write_text(text + "\n")
    print(text)
    print(f"{len(results)} runs of {args.steps} steps, {(time.perf_counter() - start) / 60:.0f} min in all")


if __name__ == "__main__":
    main()

"""Adaptation without ground truth, per synthetic family: the model before and after ``evstereo adapt``
on the family's events, beside SGBM, the proxy labels alone and the median.

For each family F and seed: the model is adapted to the events of ``test:F`` (transductive: the
recordings it is then evaluated on, their ground truth never read by the adaptation), then the
ground truth of ``test:F`` scores the model before and after, SGBM on its own pixels and hole-filled
(settings tuned on the training frames of the other families), the median disparity of those
frames, and the proxy labels on their own pixels; a hint-trained model, which adapts self-guided
(``docs/adapt.md``), is also scored self-guided before and after. Finished runs are reused
(``OUT/F_seedS/``).

    python benchmarks/adapt.py --data DATA --checkpoint small-synthetic --minutes 3 --seeds 0 1 --out OUT

``--compare-speed REV`` measures instead how many steps ``evstereo adapt`` makes in ``--minutes`` on
this machine: one run of git revision ``REV`` (exported with ``git archive``) and one of this
checkout, each in its own process with the defaults a user gets, on the events of
``test:FAMILY`` (the first of ``--families``), and prints both runs' steps, thread counts and
stage times, and the ratio:

    python benchmarks/adapt.py --data DATA --compare-speed 42343bf --minutes 3 --families indoor --out OUT
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from common import export_revision, machine_description
from evstereo.apps.adapt import AdaptJob, AdaptTarget, adapt
from evstereo.apps.demo import baseline_tables, evaluate_with_maps, tune_baselines
from evstereo.apps.self_guided import self_guided_tables
from evstereo.data import DsecStereo
from evstereo.events import event_count_images
from evstereo.experiment.loading import load_trained_model
from evstereo.io_utils import atomic_write_text, json_text
from evstereo.metrics import MetricsTable, image_errors
from evstereo.models.pretrained import shipped_names, shipped_path
from evstereo.proxy import proxy_labels

METHODS = ("before", "after", "sgbm", "sgbm_filled", "proxies", "median")


def proxy_table(test_set: DsecStereo, max_disparity: int) -> MetricsTable:
    """The proxy labels of every frame of ``test_set`` scored on their own pixels."""
    table = MetricsTable()
    for index in range(len(test_set)):
        number, frame = test_set.locate(index)
        sequence = test_set.sequences[number]
        timestamp = int(sequence.timestamps[frame])
        left, right = sequence.source.windows(timestamp, test_set.config.representation)
        size = (test_set.height, test_set.width)
        labels = proxy_labels(
            event_count_images(left, *size), event_count_images(right, *size), max_disparity
        )
        target = torch.from_numpy(sequence.disparity(frame))
        prediction = torch.from_numpy(np.nan_to_num(labels.disparity))
        table.add(
            image_errors(
                prediction, target, target > 0, sequence.name, timestamp, torch.from_numpy(labels.valid)
            )
        )
    return table


def pooled(table: MetricsTable) -> dict:
    return table.overall()["pooled"].as_dict()


def family_baselines(model, config, root: str, family: str, device) -> dict:
    """Model before adaptation, SGBM, median and proxies on ``test:family``."""
    data = dataclasses.replace(config.data, root=root)
    test_set = DsecStereo.from_config(data, f"test:{family}")
    train_set = DsecStereo.from_config(data, f"train:-{family}")
    max_disparity = int(config.model.max_disparity)
    before, maps = evaluate_with_maps(model, test_set, device)
    baselines = tune_baselines(train_set, max_disparity)
    tables = baseline_tables(test_set, baselines, max_disparity, maps)
    guided = {}
    if config.model.uses_hints:
        guided["before_self_guided"] = pooled(
            self_guided_tables(model, test_set, device, max_disparity)["self_guided"]
        )
    return {
        "before": pooled(before.table),
        **guided,
        "sgbm": pooled(tables["sgbm"]),
        "sgbm_filled": pooled(tables["sgbm_filled"]),
        "median": pooled(tables["median"]),
        "proxies": pooled(proxy_table(test_set, max_disparity)),
        "frames": len(test_set),
    }


def proxy_comparison(config, root: str, family: str) -> dict:
    """The proxies and SGBM (settings tuned on the other families) on their own pixels of ``test:family``."""
    data = dataclasses.replace(config.data, root=root)
    test_set = DsecStereo.from_config(data, f"test:{family}")
    max_disparity = int(config.model.max_disparity)
    baselines = tune_baselines(DsecStereo.from_config(data, f"train:-{family}"), max_disparity)
    tables = baseline_tables(test_set, baselines, max_disparity)
    return {
        "sgbm": pooled(tables["sgbm"]),
        "proxies": pooled(proxy_table(test_set, max_disparity)),
        "frames": len(test_set),
    }


def adapted(
    checkpoint: str, root: str, family: str, seed: int, minutes: float, out: Path, device, overrides=()
) -> dict:
    """Adapt to the events of ``test:family`` and score the adapted model on its ground truth."""
    job = AdaptJob(
        checkpoint,
        AdaptTarget(root=root, split=f"test:{family}"),
        str(out),
        minutes,
        (f"adapt.seed={seed}", *overrides),
        str(device),
        progress=False,
    )
    result = adapt(job)
    model, config, _ = load_trained_model(out / "checkpoints" / "last.pt", device)
    test_set = DsecStereo.from_config(dataclasses.replace(config.data, root=root), f"test:{family}")
    evaluation, _ = evaluate_with_maps(model, test_set, device)
    guided = {}
    if config.model.uses_hints:  # it adapted self-guided, as predict --hints proxy runs it
        tables = self_guided_tables(model, test_set, device, int(config.model.max_disparity))
        guided["after_self_guided"] = pooled(tables["self_guided"])
    return {
        "after": pooled(evaluation.table),
        **guided,
        "steps": result.steps,
        "adapt_seconds": result.seconds,
        "proxy_density_train": result.proxy_density,
        "agreement_before": result.before,
        "agreement_after": result.after,
    }


def adapt_run(src: Path, checkpoint: str, root: str, family: str, minutes: float, out: Path) -> dict:
    """One ``evstereo adapt`` of the package at ``src`` in a process of its own: its steps and time."""
    command = [sys.executable, "-m", "evstereo", "adapt", checkpoint, "--data", str(root)]
    command += ["--split", f"test:{family}", "--minutes", str(minutes), "--out", str(out), "--no-progress"]
    subprocess.run(command, env={**os.environ, "PYTHONPATH": str(src)}, check=True, capture_output=True)
    records = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    after = next(r for r in records if r["kind"] == "after")
    steps = after.get("step", max(r["step"] for r in records if r["kind"] == "train"))
    proxies = next(r for r in records if r["kind"] == "proxies")
    return {
        "steps": steps,
        "seconds": after.get("seconds"),
        "threads": after.get("threads"),
        "proxy_density": proxies.get("density"),
    }


def compare_speed(revision: str, checkpoint: str, root: str, family: str, minutes: float, out: Path) -> None:
    """Steps of ``revision``'s adapt against this checkout's in the same minutes (see the module doc)."""
    here = Path(__file__).resolve().parents[1] / "src"
    checkpoint = str(
        shipped_path(checkpoint) if checkpoint in shipped_names() else Path(checkpoint).resolve()
    )
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        commit = export_revision(revision, Path(tmp))
        for name, src in ((commit, Path(tmp) / "src"), ("this checkout", here)):
            results[name] = adapt_run(
                src, checkpoint, root, family, minutes, out / f"speed_{name.replace(' ', '_')}"
            )
            print(f"{name}: {json.dumps(results[name])} [load {os.getloadavg()[0]:.1f}]", flush=True)
    ratio = results["this checkout"]["steps"] / results[commit]["steps"]
    print(f"adapt steps in {minutes:g} min on test:{family}: this checkout / {commit} = x{ratio:.2f}")
    atomic_write_text(
        out / "speed.json", json_text({"revision": commit, **results, "ratio": ratio}, indent=2)
    )


def _row(name: str, errors: dict) -> str:
    return f"| {name} | {errors['mae']:.3f} | {errors['1pe']:.1f} | {100 * errors['density']:.1f} % |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, help="the synthetic demo set (evstereo synth --preset demo)")
    parser.add_argument("--checkpoint", default="small-synthetic")
    parser.add_argument("--families", nargs="+", default=["indoor", "planes", "flying", "driving"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    parser.add_argument("--minutes", type=float, default=3.0)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--proxies-only", action="store_true", help="only the proxy labels against SGBM")
    parser.add_argument("--compare-speed", metavar="REV", help="adapt's steps against this git revision's")
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], help="adapt.KEY=VALUE for every run"
    )
    args = parser.parse_args()
    if args.compare_speed:
        print(f"machine: {machine_description()}")
        args.out.mkdir(parents=True, exist_ok=True)
        compare_speed(
            args.compare_speed, args.checkpoint, args.data, args.families[0], args.minutes, args.out
        )
        return
    device = torch.device(args.device)
    model, config, _ = load_trained_model(args.checkpoint, device)
    args.out.mkdir(parents=True, exist_ok=True)
    print(f"machine: {machine_description()}")
    lines = []
    if args.proxies_only:
        lines += [
            "| family | proxies: density | MAE px | 1PE % | SGBM: density | MAE px | 1PE % |",
            "|---|---|---|---|---|---|---|",
        ]
        for family in args.families:
            result = proxy_comparison(config, args.data, family)
            atomic_write_text(args.out / f"{family}_proxies.json", json_text(result, indent=2))
            p, g = result["proxies"], result["sgbm"]
            lines.append(
                f"| {family} | {100 * p['density']:.1f} % | {p['mae']:.3f} | {p['1pe']:.1f} | "
                f"{100 * g['density']:.1f} % | {g['mae']:.3f} | {g['1pe']:.1f} |"
            )
            print(lines[-1], flush=True)
        atomic_write_text(args.out / "proxies.md", "\n".join(lines) + "\n")
        return
    for family in args.families:
        cached = args.out / f"{family}_baselines.json"
        if cached.is_file():
            base = json.loads(cached.read_text())
        else:
            start = time.perf_counter()
            base = family_baselines(model, config, args.data, family, device)
            base["seconds"] = time.perf_counter() - start
            atomic_write_text(cached, json_text(base, indent=2))
        runs = []
        for seed in args.seeds:
            result_path = args.out / f"{family}_seed{seed}.json"
            if result_path.is_file():
                runs.append(json.loads(result_path.read_text()))
                continue
            run = adapted(
                args.checkpoint,
                args.data,
                family,
                seed,
                args.minutes,
                args.out / f"{family}_seed{seed}",
                device,
                args.overrides,
            )
            atomic_write_text(result_path, json_text(run, indent=2))
            runs.append(run)
        lines += [
            f"### {family} ({base['frames']} test frames)",
            "",
            "| method | MAE px | 1PE % | density |",
            "|---|---|---|---|",
        ]
        lines.append(_row("model before adaptation", base["before"]))
        for seed, run in zip(args.seeds, runs):
            lines.append(
                _row(
                    f"model after adaptation, seed {seed} ({run['steps']} steps, {run['adapt_seconds'] / 60:.1f} min)",
                    run["after"],
                )
            )
        lines += [
            _row("StereoSGBM, its own pixels", base["sgbm"]),
            _row("StereoSGBM, holes filled", base["sgbm_filled"]),
            _row("proxy labels, their own pixels", base["proxies"]),
            _row("constant median", base["median"]),
            "",
        ]
        print("\n".join(lines[-(len(runs) + 9) :]), flush=True)
    atomic_write_text(args.out / "table.md", "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()

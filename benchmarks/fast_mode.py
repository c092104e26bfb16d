"""What the fast mode costs in accuracy: a model's exact and fast modes (``predict --fast``) on the test
frames of a synthetic data set, through the Predictor as ``predict`` runs them, scored against the
ground truth (MAE and 1PE pooled over the pixels with ground truth) per split, with the fast mode's
ratio to the exact one; and how far the exact mode's disparity lies from the PyTorch formulation's
(every compiled kernel off, :func:`evstereo.models.ops.compiled.disabled`) on the same frames. The
speed of both at 480x640 is ``bench_predict.py --fast``'s.

    python benchmarks/fast_mode.py --model small-synthetic --data data/demo \\
        [--splits test:indoor test:-indoor] [--set events_per_pixel=1.085 --set num_events=null]

``--set KEY=VALUE`` changes the checkpoint's representation (``data.representation.KEY``), as
``predict --set`` does.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch
import yaml

from common import data_provenance, machine_description
from evstereo.data import DsecStereo
from evstereo.inference.predictor import Predictor, PredictorOptions
from evstereo.metrics import MetricsTable, image_errors
from evstereo.models.ops import compiled

MODES = {"exact": False, "fast": True}


def split_table(predictor: Predictor, dataset: DsecStereo) -> tuple[MetricsTable, list[np.ndarray]]:
    """The predictor's frames of every sample of ``dataset`` scored against their ground truth, and
    the disparities (H, W)."""
    table, disparities = MetricsTable(), []
    with torch.no_grad():
        for index in range(len(dataset)):
            number, frame = dataset.locate(index)
            sequence = dataset.sequences[number]
            timestamp = int(sequence.timestamps[frame])
            prediction = predictor.predict(sequence.source, timestamp, f"{sequence.name} at {timestamp} us")
            target = torch.from_numpy(sequence.disparity(frame))
            table.add(
                image_errors(
                    torch.from_numpy(prediction.disparity), target, target > 0, sequence.name, timestamp
                )
            )
            disparities.append(prediction.disparity)
    return table, disparities


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="small-synthetic")
    parser.add_argument("--data", required=True, help="a synthetic data set in the DSEC layout")
    parser.add_argument("--splits", nargs="+", default=["test:indoor", "test:-indoor"])
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--out", help="also write the figures as JSON")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    changes = {}
    for item in args.set:
        key, _, value = item.partition("=")
        changes[key] = yaml.safe_load(value)
    print(machine_description())
    print(f"{args.model} on {args.data}, representation changes {changes or 'none'}")
    results = {"model": args.model, "representation_changes": changes, **data_provenance(args.data)}
    for split in args.splits:
        dataset = DsecStereo(args.data, split, augment=False)
        rows, maps = {}, {}
        for mode, fast in MODES.items():
            predictor = Predictor(PredictorOptions(args.model, representation=changes, fast=fast))
            start = time.perf_counter()
            table, maps[mode] = split_table(predictor, dataset)
            errors = table.overall()["pooled"].as_dict()
            seconds = (time.perf_counter() - start) / len(dataset)
            rows[mode] = {"mae": errors["mae"], "1pe": errors["1pe"], "s_per_frame": seconds}
        with compiled.disabled():
            _, reference = split_table(
                Predictor(PredictorOptions(args.model, representation=changes)), dataset
            )
        differences = np.concatenate([np.abs(a - b).ravel() for a, b in zip(maps["exact"], reference)])
        rows["exact"]["max_px_from_pytorch_formulation"] = float(differences.max())
        ratio = rows["fast"]["mae"] / rows["exact"]["mae"]
        print(f"\n{split} ({len(dataset)} frames at {dataset.height}x{dataset.width}):")
        for mode, row in rows.items():
            print(
                f"  {mode:<6} MAE {row['mae']:.3f} px, 1PE {row['1pe']:.1f} %, {row['s_per_frame']:.3f} s per frame"
            )
        print(f"  fast / exact MAE: x{ratio:.2f}")
        print(f"  exact mode against the PyTorch formulation: {differences.max():.5f} px at most")
        results[split] = {**rows, "fast_over_exact_mae": ratio}
    if args.out:
        with open(args.out, "w") as file:
            json.dump(results, file, indent=2)


if __name__ == "__main__":
    main()

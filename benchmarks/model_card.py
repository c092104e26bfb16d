"""The figures of a model card (docs/weights.md): a checkpoint on every synthetic test split, beside SGBM.

For the checkpoint (a path or a shipped model's name) and a synthetic data set in the DSEC layout,
evaluates the model on the test sequences of every scene family, of the training families together
and of the held-out families together, and on each the baselines of the demo (SGBM tuned on the
training frames, on its own pixels and hole-filled; the median training disparity) and the model on
exactly SGBM's pixels; for a hint-trained model also self-guided (the proxy labels of each frame's
own events as its hints) beside the proxy labels alone on their pixels. Where the real-data fixtures (``$EVSTEREO_SHARED_DATA``, by default ``../shared/data``)
hold the real Prophesee Gen3 recording, the model
also predicts from it given as both the left and the right camera, where every disparity is 0: its
disparity there, over every pixel and over the pixels with an event in the window, says how far it
strays on real events. Prints a markdown table and writes the figures as JSON:

    python benchmarks/model_card.py small-synthetic --data data/demo [--out card.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch

from common import data_provenance, machine_description, shared_data_dir
from evstereo.apps.demo import baseline_tables, evaluate_with_maps, tune_baselines
from evstereo.apps.self_guided import self_guided_tables
from evstereo.data import DsecStereo
from evstereo.data.splits import split_families
from evstereo.experiment.loading import load_trained_model
from evstereo.inference.predictor import Predictor, PredictorOptions
from evstereo.synthetic.config import FAMILIES

METHODS = {
    "model": "model",
    "self_guided": "model, self-guided (its proxy labels as hints)",
    "proxies": "proxy labels, their own pixels",
    "model_on_sgbm_pixels": "model on SGBM's pixels",
    "sgbm": "SGBM, its own pixels",
    "sgbm_filled": "SGBM, holes filled",
    "median": "median training disparity",
}


def pooled(table) -> dict:
    errors = table.overall()["pooled"].as_dict()
    return {key: errors[key] for key in ("mae", "rmse", "1pe", "2pe", "density", "num_pixels", "num_images")}


def test_splits(train_split: str, families_present: list[str]) -> dict[str, str]:
    """Names -> test splits: each family, the training families, the held-out ones."""
    _, excluded = split_families(train_split)
    trained = [f for f in families_present if f not in excluded]
    splits = {family: f"test:{family}" for family in families_present}
    splits["training families"] = "test:" + "+".join(trained)
    if excluded:
        splits["held-out families"] = "test:" + "+".join(f for f in excluded if f in families_present)
    return splits


def families_in(root: Path) -> list[str]:
    present = []
    for family in FAMILIES:
        try:
            DsecStereo(root, f"test:{family}", augment=False)
        except ValueError:
            continue
        present.append(family)
    return present


REAL_RECORDING = shared_data_dir() / "real_gen3_vga" / "events.h5"


def identical_views(checkpoint: str, frames: int = 8) -> dict | None:
    """The model's disparity on the real recording given as both cameras (true disparity: 0)."""
    if not REAL_RECORDING.is_file():
        return None
    predictor = Predictor(PredictorOptions(checkpoint))
    rep = predictor.representation
    source = predictor.open_recording(REAL_RECORDING, REAL_RECORDING)
    first, last = source.common_range
    values, with_events = [], []
    with torch.no_grad():
        for k in range(frames):
            timestamp = first + (last - first) * (k + 1) // frames
            if source.window_inside(timestamp, rep):
                disparity = predictor.predict(source, timestamp, "real").disparity
                values.append(disparity.ravel())
                left_mes = source.network_input(timestamp, rep)["left_mes"]
                with_events.append(disparity[(left_mes[0] != 0).any(dim=0).numpy()])
    source.close()
    if not values:
        return None

    def stats(d: np.ndarray) -> dict:
        return {
            "pixels": d.size,
            "mean_px": float(d.mean()),
            "median_px": float(np.median(d)),
            "above_1px": float((d > 1).mean()),
        }

    return {
        "frames": len(values),
        "all": stats(np.concatenate(values)),
        "with_events": stats(np.concatenate(with_events)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", help="a checkpoint or a shipped model's name")
    parser.add_argument("--data", required=True, type=Path, help="the synthetic data set (evstereo synth)")
    parser.add_argument("--out", type=Path, help="write the figures as JSON here")
    args = parser.parse_args()
    print(machine_description())
    start = time.perf_counter()
    device = torch.device("cpu")
    model, config, _ = load_trained_model(args.checkpoint, device)
    data_config = dataclasses.replace(config.data, root=str(args.data))
    train_set = DsecStereo.from_config(data_config, data_config.train_split, augment=False)
    max_disparity = config.model.max_disparity
    baselines = tune_baselines(train_set, max_disparity)
    results = {}
    for name, split in test_splits(data_config.train_split, families_in(args.data)).items():
        test_set = DsecStereo.from_config(data_config, split, augment=False)
        evaluation, maps = evaluate_with_maps(model, test_set, device)
        tables = baseline_tables(test_set, baselines, max_disparity, maps)
        results[name] = {"split": split, "model": pooled(evaluation.table)}
        if config.model.uses_hints:
            guided = self_guided_tables(model, test_set, device, int(max_disparity))
            results[name].update({method: pooled(table) for method, table in guided.items()})
        results[name].update({method: pooled(table) for method, table in tables.items()})
    print(f"\n{args.checkpoint} on {args.data} (trained on {data_config.train_split!r}), MAE px / 1PE %:\n")
    names = list(results)
    print("| | " + " | ".join(names) + " |")
    print("|---" * (len(names) + 1) + "|")
    for method, label in METHODS.items():
        if method not in results[names[0]]:
            continue
        cells = []
        for name in names:
            e = results[name][method]
            density = f" ({100 * e['density']:.0f} %)" if method in ("sgbm", "proxies") else ""
            cells.append(f"{e['mae']:.2f} / {e['1pe']:.1f}{density}")
        print(f"| {label} | " + " | ".join(cells) + " |")
    same = identical_views(args.checkpoint)
    if same is not None:
        print(
            f"\nreal Gen3 recording as both cameras ({same['frames']} frames at 480x640, true disparity 0):"
        )
        for name, label in (("all", "every pixel"), ("with_events", "pixels with an event in the window")):
            e = same[name]
            print(
                f"  {label} ({100 * e['pixels'] / same['all']['pixels']:.0f} %): mean {e['mean_px']:.2f} px, "
                f"median {e['median_px']:.2f} px, {100 * e['above_1px']:.1f} % above 1 px"
            )
    print(f"\n{time.perf_counter() - start:.0f} s")
    if args.out is not None:
        content = {
            "checkpoint": str(args.checkpoint),
            **data_provenance(args.data),
            "train_split": data_config.train_split,
            "sgbm_params": baselines.info["sgbm_params"],
            "median_px": baselines.median_px,
            "splits": results,
            "real_recording_as_both_cameras": same,
        }
        args.out.write_text(json.dumps(content, indent=2))


if __name__ == "__main__":
    main()

"""Where a trained model's disparity errors are: depth-discontinuity bands vs the rest, by disparity.

    python benchmarks/demo_errors.py CHECKPOINT [--data DIR] [--split test] [--inference soft|wta]

A pixel is in the discontinuity band when it lies within 3 px (a 7x7 neighbourhood) of a
ground-truth disparity step of more than 1 px between neighbouring pixels. Prints the MAE inside
and outside the band, the share of the absolute error each carries, the share carried by errors
above 5 px, and the MAE per ground-truth disparity range (docs/demo.md).
"""

from __future__ import annotations

import argparse
import dataclasses

import cv2
import numpy as np
import torch

from evstereo.data import DsecStereo
from evstereo.experiment.loading import load_trained_model
from evstereo.training.evaluation import predict_frames

STEP_PX = 1.0
BAND_RADIUS = 3
LARGE_ERROR_PX = 5.0
DISPARITY_RANGES = ((0, 8), (8, 16), (16, 30), (30, 50))


def discontinuity_band(disparity: np.ndarray) -> np.ndarray:
    """(H, W) bool: within ``BAND_RADIUS`` px of a step of more than ``STEP_PX`` in ``disparity`` (H, W)."""
    steps_x = np.abs(np.diff(disparity, axis=1, prepend=disparity[:, :1])) > STEP_PX
    steps_y = np.abs(np.diff(disparity, axis=0, prepend=disparity[:1])) > STEP_PX
    kernel = np.ones((2 * BAND_RADIUS + 1,) * 2, np.uint8)
    return cv2.dilate((steps_x | steps_y).astype(np.uint8), kernel) > 0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--data", help="data root (default: the one the model was trained on)")
    parser.add_argument("--split", default="test")
    parser.add_argument(
        "--inference", choices=["soft", "wta"], help="override how disparity is read from the cost"
    )
    args = parser.parse_args()
    model, config, _ = load_trained_model(args.checkpoint, inference=args.inference)
    data = config.data if args.data is None else dataclasses.replace(config.data, root=args.data)
    dataset = DsecStereo.from_config(data, args.split, augment=False)
    errors, in_band, truth = [], [], []
    for frame in predict_frames(model, dataset, torch.device("cpu")):
        errors.append(np.abs(frame.disparity - frame.target)[frame.valid])
        in_band.append(discontinuity_band(frame.target)[frame.valid])
        truth.append(frame.target[frame.valid])
    error, band, target = (np.concatenate(a) for a in (errors, in_band, truth))
    total = error.sum()
    print(f"{len(errors)} frames, {error.size} valid pixels; MAE {error.mean():.3f} px")
    print(
        f"discontinuity band: {band.mean():.1%} of the pixels, MAE {error[band].mean():.3f} px, "
        f"{error[band].sum() / total:.1%} of the absolute error; elsewhere MAE {error[~band].mean():.3f} px"
    )
    print(f"errors above {LARGE_ERROR_PX:g} px carry {error[error > LARGE_ERROR_PX].sum() / total:.1%} of it")
    for low, high in DISPARITY_RANGES:
        chosen = (target >= low) & (target < high)
        if chosen.any():
            print(
                f"ground truth {low}-{high} px: {chosen.mean():.1%} of the pixels, MAE {error[chosen].mean():.3f} px"
            )


if __name__ == "__main__":
    main()

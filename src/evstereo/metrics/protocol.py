"""MVSEC's own evaluation protocol (Tulyakov et al., ICCV 2019), printed beside the package's metrics.

As ``dense_deep_event_stereo/trainer.py`` of tlkvstepan/event_stereo_ICCV2019 computes them (with
``compute_absolute_error`` and ``compute_n_pixels_error`` of its practical_deep_stereo), per frame
over the pixels with ground truth, then averaged over the frames:

* mean and median depth error, metres: ``|f b / (d_est + 1e-7) - f b / d_gt|``;
* mean disparity error, pixels: ``|d_est - d_gt|``;
* one-pixel accuracy, percent: ``100 - 1PE``, 1PE being the share of pixels with ``|d_est - d_gt| > 1``.

A frame without ground truth counts 0 for each, as in that code.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: What the protocol adds to an estimated disparity before dividing by it.
DEPTH_EPSILON = 1e-7
PROTOCOL_KEYS = (
    "mean_depth_error_m",
    "median_depth_error_m",
    "mean_disparity_error_px",
    "one_pixel_accuracy_pct",
)


@dataclass(frozen=True)
class ProtocolFrame:
    """The protocol's four values of one frame."""

    sequence: str
    timestamp_us: int
    mean_depth_error_m: float
    median_depth_error_m: float
    mean_disparity_error_px: float
    one_pixel_accuracy_pct: float


def mvsec_frame(
    prediction: np.ndarray,
    target: np.ndarray,
    valid: np.ndarray,
    focal_baseline: float,
    sequence: str = "",
    timestamp_us: int = 0,
) -> ProtocolFrame:
    """The protocol's values of one frame: ``prediction``, ``target`` float (H, W) pixels, ``valid`` bool (H, W)."""
    valid = np.asarray(valid, bool)
    if not valid.any():
        return ProtocolFrame(sequence, int(timestamp_us), 0.0, 0.0, 0.0, 0.0)
    estimate = np.asarray(prediction, np.float64)[valid]
    truth = np.asarray(target, np.float64)[valid]
    depth_error = np.abs(focal_baseline / (estimate + DEPTH_EPSILON) - focal_baseline / truth)
    disparity_error = np.abs(estimate - truth)
    return ProtocolFrame(
        sequence,
        int(timestamp_us),
        float(depth_error.mean()),
        float(_lower_median(depth_error)),
        float(disparity_error.mean()),
        float(100.0 - 100.0 * np.mean(disparity_error > 1.0)),
    )


def _lower_median(values: np.ndarray) -> float:
    """torch's ``median()``: the lower of the two middle values for an even count."""
    return float(np.partition(values, (len(values) - 1) // 2)[(len(values) - 1) // 2])


def mvsec_summary(frames: list[ProtocolFrame]) -> dict:
    """The mean over ``frames`` of each protocol value, and the number of frames."""
    summary = {
        key: float(np.mean([getattr(f, key) for f in frames])) if frames else float("nan")
        for key in PROTOCOL_KEYS
    }
    summary["frames"] = len(frames)
    return summary


def mvsec_markdown(summary: dict) -> str:
    """The protocol's table (depth errors in cm, as the papers print them)."""
    return (
        "MVSEC protocol (Tulyakov et al., ICCV 2019; mean of per-frame values)\n\n"
        "| frames | mean depth error [cm] | median depth error [cm] | mean disparity error [px] | 1PA [%] |\n"
        "|---:|---:|---:|---:|---:|\n"
        f"| {summary['frames']} | {100 * summary['mean_depth_error_m']:.2f} | {100 * summary['median_depth_error_m']:.2f} "
        f"| {summary['mean_disparity_error_px']:.3f} | {summary['one_pixel_accuracy_pct']:.2f} |\n"
    )

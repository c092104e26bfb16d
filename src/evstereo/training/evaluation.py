"""Running a model over a data set: batches to the device, predictions cropped back, metrics collected."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Subset

from evstereo.data.errors import DatasetError
from evstereo.experiment.device import autocast, to_device
from evstereo.metrics import ImageErrors, MetricsTable, consistency_scores, image_errors
from evstereo.models.warp import warp_right_to_left
from evstereo.padding import Padding, unpad
from evstereo.training.distributed import DistInfo, gather_objects, together


@dataclass
class FramePrediction:
    """One frame's outputs, on the CPU, cropped to the frame size (H, W)."""

    sequence: str
    timestamp_us: int
    file_index: int
    disparity: np.ndarray
    eaa_left: np.ndarray | None
    eaa_right: np.ndarray | None
    left_motion: np.ndarray
    left_mes: np.ndarray
    target: np.ndarray | None = None
    valid: np.ndarray | None = None


@torch.no_grad()
def predict_frames(
    model: torch.nn.Module,
    dataset: Dataset,
    device: torch.device,
    batch_size: int = 1,
    num_workers: int = 0,
    amp: str = "off",
    indices: list[int] | None = None,
) -> Iterator[FramePrediction]:
    """Yield a :class:`FramePrediction` for each sample (``indices`` of ``dataset``, default all)."""
    was_training = model.training
    model.eval()
    subset = dataset if indices is None else Subset(dataset, indices)
    loader = DataLoader(subset, batch_size=batch_size, shuffle=False, num_workers=num_workers)
    try:
        for batch in loader:
            padding = Padding.from_tensor(batch["padding"])
            with autocast(device, amp):
                outputs = model(to_device(batch, device))
            disparity = unpad(outputs["disparity"].float(), padding).cpu().numpy()
            eaa_left = _optional(outputs, "eaa_left", padding)
            eaa_right = _optional(outputs, "eaa_right", padding)
            motion = unpad(batch["left_motion"], padding).numpy()
            mes = unpad(batch["left_mes"], padding).numpy()
            target = unpad(batch["disparity"], padding).numpy() if "disparity" in batch else None
            valid = unpad(batch["valid"], padding).numpy() if "valid" in batch else None
            for i in range(disparity.shape[0]):
                yield FramePrediction(
                    sequence=batch["sequence"][i],
                    timestamp_us=int(batch["timestamp_us"][i]),
                    file_index=int(batch["file_index"][i]),
                    disparity=disparity[i, 0],
                    eaa_left=None if eaa_left is None else eaa_left[i, 0],
                    eaa_right=None if eaa_right is None else eaa_right[i, 0],
                    left_motion=motion[i, 0],
                    left_mes=mes[i],
                    target=None if target is None else target[i, 0],
                    valid=None if valid is None else valid[i, 0],
                )
    finally:
        model.train(was_training)


def _optional(outputs: dict, key: str, padding: Padding) -> np.ndarray | None:
    if key not in outputs or outputs[key] is None:
        return None
    return unpad(outputs[key].float(), padding).cpu().numpy()


@dataclass
class ConsistencyScore:
    """PSNR / SSIM of one frame's left E_EAA against the warped right one."""

    sequence: str
    timestamp_us: int
    psnr: float
    ssim: float


@dataclass
class EvaluationResult:
    """Per-frame disparity errors and E_EAA consistency of a data set."""

    table: MetricsTable = field(default_factory=MetricsTable)
    consistency: list[ConsistencyScore] = field(default_factory=list)


def frame_consistency(frame: FramePrediction) -> ConsistencyScore | None:
    """Left-right consistency of E_EAA warped by the ground truth (None without E_EAA or ground truth)."""
    if frame.eaa_left is None or frame.eaa_right is None or frame.target is None:
        return None
    right = torch.from_numpy(frame.eaa_right)[None, None]
    target = torch.from_numpy(frame.target)[None, None]
    warped, inside = warp_right_to_left(right, target)
    mask = inside[0, 0] & torch.from_numpy(frame.valid)
    scores = consistency_scores(torch.from_numpy(frame.eaa_left), warped[0, 0], mask)
    return ConsistencyScore(frame.sequence, frame.timestamp_us, scores["psnr"], scores["ssim"])


def frame_errors(frame: FramePrediction) -> ImageErrors:
    return image_errors(
        torch.from_numpy(frame.disparity),
        torch.from_numpy(frame.target),
        torch.from_numpy(frame.valid),
        frame.sequence,
        frame.timestamp_us,
    )


def evaluate_model(
    model: torch.nn.Module,
    dataset: Dataset,
    device: torch.device,
    info: DistInfo | None = None,
    batch_size: int = 1,
    num_workers: int = 0,
    amp: str = "off",
    on_frame=None,
) -> EvaluationResult:
    """Disparity errors and E_EAA consistency over a data set with ground truth.

    With several processes each evaluates every ``world_size``-th frame and the results are gathered
    on every rank. ``on_frame(frame)`` is called for every :class:`FramePrediction` of this process
    (to draw pictures, say).
    """
    indices = None
    if info is not None and info.enabled:
        indices = list(range(info.rank, len(dataset), info.world_size))
    errors, consistency = [], []
    # A process whose frames fail (damaged data) ends every process's evaluation with its message,
    # instead of leaving the others waiting in the gather below.
    with together(info) if info is not None else contextlib.nullcontext():
        for frame in predict_frames(model, dataset, device, batch_size, num_workers, amp, indices):
            if frame.target is None:
                raise DatasetError(
                    "evaluation needs ground truth, but the data set has none (a DSEC test split?)"
                )
            errors.append(frame_errors(frame))
            score = frame_consistency(frame)
            if score is not None:
                consistency.append(score)
            if on_frame is not None:
                on_frame(frame)
    if info is not None and info.enabled:
        errors = gather_objects(errors, info)
        consistency = gather_objects(consistency, info)
    result = EvaluationResult()
    result.table.extend(sorted(errors, key=lambda e: (e.sequence, e.timestamp_us)))
    result.consistency = sorted(consistency, key=lambda c: (c.sequence, c.timestamp_us))
    return result

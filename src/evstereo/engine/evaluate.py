"""``evaluate``: metrics of a checkpoint on a split, as JSON, markdown tables and Fig. 4-style panels."""

from __future__ import annotations

import contextlib
import dataclasses
import os
from pathlib import Path

import numpy as np

from evstereo.data import DsecStereo
from evstereo.engine.distributed import resolve_device
from evstereo.engine.inference import FramePrediction, evaluate_model
from evstereo.engine.loading import load_trained_model
from evstereo.engine.report import consistency_summary, disparity_summary, evaluation_markdown
from evstereo.io_utils import atomic_write_text, json_text
from evstereo.output_folder import OutputFolder
from evstereo.viz import Panel, result_panels, save_panels

#: What ``evaluate --out`` writes into its folder (and ``force`` replaces).
EVALUATE_OUTPUTS = ("metrics.json", "report.md", "figures/*.png")


def newest_polarity_image(mes: np.ndarray) -> np.ndarray:
    """(2, H, W) OFF / ON indicator of the newest event per pixel, from MES channel 0 (L, H, W)."""
    return np.stack([(mes[0] < 0), (mes[0] > 0)]).astype(np.float32)


def frame_figure(frame: FramePrediction, path: Path, max_disparity: float) -> Path:
    """Write the paper Fig. 4 panels of one frame to ``path``."""
    panels = result_panels(
        newest_polarity_image(frame.left_mes),
        frame.eaa_left,
        frame.left_motion,
        frame.disparity,
        frame.target,
        frame.valid,
        max_disparity,
    )
    return save_panels(path, panels, columns=3, title=f"{frame.sequence} @ {frame.timestamp_us} us")


def network_input_figure(frame: FramePrediction, path: Path) -> Path:
    """What the network sees of one frame (left view), written to ``path``.

    Up to four MES channels of ``frame.left_mes`` (L, H, W) (the first, the last and two between),
    the motion map ``frame.left_motion`` (H, W) and, when the model has one, E_EAA (H, W).
    """
    mes = frame.left_mes
    levels = sorted({0, mes.shape[0] // 3, (2 * mes.shape[0]) // 3, mes.shape[0] - 1})
    panels = [
        Panel(f"MES channel {level} (newest N_e/{2**level} events)", mes[level], "bwr", -1.0, 1.0, "polarity")
        for level in levels
    ]
    panels.append(Panel("motion confidence map M", frame.left_motion, "gray", 0.0, 1.0, "confidence"))
    if frame.eaa_left is not None:
        panels.append(Panel("E_EAA = sum_l W_l * MES_l", frame.eaa_left, "bwr", -1.0, 1.0, "E_EAA"))
    return save_panels(
        path, panels, columns=3, title=f"network input, {frame.sequence} @ {frame.timestamp_us} us"
    )


def check_counts(**values: tuple[int, int]) -> None:
    """Raise ValueError naming the first ``name=(value, minimum)`` whose value is below its minimum."""
    for name, (value, minimum) in values.items():
        if value < minimum:
            raise ValueError(f"{name.replace('_', '-')} must be >= {minimum}, got {value}")


def evaluate_checkpoint(
    checkpoint: str | os.PathLike,
    data_root: str | os.PathLike,
    split: str,
    out_dir: str | os.PathLike | None = None,
    figures: int = 0,
    device: str = "cpu",
    batch_size: int = 1,
    num_workers: int = 0,
    inference: str | None = None,
    data_overrides: dict | None = None,
    force: bool = False,
) -> dict:
    """Evaluate ``checkpoint`` on ``split`` of ``data_root``; write results to ``out_dir`` if given.

    Writes ``metrics.json`` (per sequence, per city, All, night; pooled and per-image means; E_EAA
    PSNR/SSIM), ``report.md`` (Tables 1, 3 and 4 layouts) and ``figures/*.png`` (the first
    ``figures`` frames). Returns the JSON content. Arguments and the output folder are checked
    before any work starts, and ``out_dir`` must be empty or absent unless ``force`` (which replaces
    those files only; see :class:`~evstereo.output_folder.OutputFolder`). NaN or infinite predictions
    count as errors (``non_finite``).
    """
    check_counts(figures=(figures, 0), batch_size=(batch_size, 1), workers=(num_workers, 0))
    device = resolve_device(device)
    output = None if out_dir is None else OutputFolder(out_dir, EVALUATE_OUTPUTS, force, "evstereo evaluate")
    model, config, _ = load_trained_model(checkpoint, device, inference)
    data_config = dataclasses.replace(config.data, root=os.fspath(data_root), **(data_overrides or {}))
    dataset = DsecStereo.from_config(data_config, split, augment=False)
    if not dataset.has_ground_truth:
        raise ValueError(f"split {split!r} of {data_root} has no ground truth to evaluate against")
    with output if output is not None else contextlib.nullcontext() as staging:
        drawn = []

        def draw(frame: FramePrediction) -> None:
            if staging is not None and len(drawn) < figures:
                name = f"{frame.sequence}_{frame.file_index:06d}.png"
                drawn.append(frame_figure(frame, staging / "figures" / name, config.model.max_disparity))

        result = evaluate_model(
            model, dataset, device, batch_size=batch_size, num_workers=num_workers, on_frame=draw
        )
        summary = disparity_summary(result.table, config.data.night_sequences)
        consistency = consistency_summary(result.consistency)
        content = {
            "checkpoint": str(checkpoint),
            "data": str(data_root),
            "split": split,
            "frames": len(result.table.images),
            "disparity": summary,
            "eaa_consistency": consistency,
        }
        if staging is not None:
            atomic_write_text(staging / "metrics.json", json_text(content, indent=2))
            title = f"Evaluation of {Path(checkpoint).name} on {split} ({len(result.table.images)} frames)"
            atomic_write_text(staging / "report.md", evaluation_markdown(result, summary, consistency, title))
    content["markdown"] = evaluation_markdown(result, summary, consistency, f"{split}")
    return content

"""Running a model over a data set: batches to the device, predictions cropped back, metrics collected."""

from __future__ import annotations

import contextlib
import functools
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Subset

from evstereo.engine.distributed import DistInfo, gather_objects
from evstereo.metrics import ImageErrors, MetricsTable, consistency_scores, image_errors
from evstereo.models.warp import warp_right_to_left
from evstereo.padding import Padding, unpad

TENSOR_KEYS = ("left_mes", "right_mes", "left_motion", "right_motion", "disparity", "valid")


def to_device(batch: dict, device: torch.device) -> dict:
    """The batch with its tensors on ``device`` (strings and numbers left as they are)."""
    non_blocking = device.type == "cuda"
    return {k: v.to(device, non_blocking=non_blocking) if torch.is_tensor(v) else v for k, v in batch.items()}


def autocast(device: torch.device, amp: str):
    """The autocast context for ``amp`` (``auto``/``bf16``/``fp16``/``off``).

    CUDA: ``auto`` is bfloat16 where supported, else float16. CPU: only an explicit ``bf16``
    turns autocast on (``auto`` and ``fp16`` are no-ops there, so CPU runs stay float32 unless asked);
    it pays only on CPUs with native bfloat16 (AVX512-BF16, AMX), and a warning says so elsewhere.
    """
    if amp == "off":
        return contextlib.nullcontext()
    if device.type == "cpu":
        if amp != "bf16":
            return contextlib.nullcontext()
        if cpu_bf16_support() is False:
            warnings.warn(
                "bfloat16 autocast (train.amp, --precision) on a CPU without native bfloat16 (no avx512_bf16 / amx_bf16): "
                "autocast is emulated and slower than float32",
                stacklevel=2,
            )
        return torch.autocast("cpu", dtype=torch.bfloat16)
    if device.type != "cuda":
        return contextlib.nullcontext()
    if amp == "fp16":
        dtype = torch.float16
    elif amp == "bf16" or torch.cuda.is_bf16_supported():
        dtype = torch.bfloat16
    else:
        dtype = torch.float16
    return torch.autocast("cuda", dtype=dtype)


@functools.cache
def cpu_bf16_support() -> bool | None:
    """Whether this CPU computes bfloat16 natively (``avx512_bf16`` or ``amx_bf16`` in /proc/cpuinfo);
    None where that cannot be read."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    flags = set(line.split(":", 1)[1].split())
                    return bool(flags & {"avx512_bf16", "amx_bf16"})
    except OSError:
        pass
    return None


#: How ``predict`` and the stream may run the network: float32, or bfloat16 autocast (its error and
#: speed are measured in docs/performance.md; it pays only on CPUs with native bfloat16).
PRECISIONS = ("fp32", "bf16")


class InferenceModel(torch.nn.Module):
    """A model in eval mode run as ``predict`` runs it: under bfloat16 autocast for ``bf16``,
    through ``torch.compile`` when ``compiled``; the disparity always comes back in float32.

    Shapes: the model's own (a batch dict in, a dict with ``disparity`` (B, 1, H, W) out).
    """

    def __init__(
        self, model: torch.nn.Module, device: torch.device, precision: str = "fp32", compiled: bool = False
    ):
        super().__init__()
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
        self.network = torch.compile(model, dynamic=False) if compiled else model
        self.device = device
        self.precision = precision
        self.compiled = compiled

    def forward(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Raises ValueError where ``torch.compile`` fails (no C++ compiler, say), saying so."""
        with autocast(self.device, "bf16" if self.precision == "bf16" else "off"):
            try:
                outputs = self.network(batch)
            except Exception as exc:
                if self.compiled and type(exc).__module__.startswith("torch._"):  # dynamo / inductor errors
                    raise ValueError(
                        f"torch.compile failed ({type(exc).__name__}: {exc}); run without --compile"
                    ) from exc
                raise
        return {**outputs, "disparity": outputs["disparity"].float()}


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


@torch.no_grad()
def frame_disparity(model: torch.nn.Module, batch: dict[str, torch.Tensor], frame: str) -> np.ndarray:
    """The disparity of one frame, what ``predict`` writes and the stream yields.

    Args:
        model: in eval mode, or an :class:`~evstereo.engine.onnx_runtime.OnnxDisparityModel`
            (anything that maps the batch to a dict with ``disparity`` (1, 1, H, W)).
        batch: a batch of one, :meth:`~evstereo.data.StereoEventSource.network_input`.
        frame: what the error calls the frame.

    Returns:
        float32 (H, W) on the CPU, negative values set to 0.

    Raises:
        ValueError: the model's disparity is NaN or infinite somewhere (naming ``frame``).
    """
    disparity = model(batch)["disparity"][0, 0].float().cpu().numpy()
    bad = int(np.count_nonzero(~np.isfinite(disparity)))
    if bad:
        raise ValueError(
            f"{frame}: the model's disparity is NaN or infinite at {bad} of {disparity.size} pixels "
            "(damaged weights or a diverged training?)"
        )
    return np.maximum(disparity, 0.0)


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
    for frame in predict_frames(model, dataset, device, batch_size, num_workers, amp, indices):
        if frame.target is None:
            raise ValueError("evaluation needs ground truth, but the data set has none (a DSEC test split?)")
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

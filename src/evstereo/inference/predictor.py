"""The one way to a prediction: a trained model run on frames of two cameras' events.

A :class:`Predictor` is built once from :class:`PredictorOptions` (the checkpoint or a shipped
model's name, changes to its representation, the rectification, the calibration, the device, the
precision, ...): it loads the model, settles the event window and the rectification, and turns
each frame of a :class:`~evstereo.data.StereoEventSource` into a :class:`Prediction`, the
disparity and, with a calibration, the depth. ``predict`` (:mod:`~evstereo.inference.predict`),
``--follow`` (:mod:`~evstereo.inference.follow`), the stream
(:class:`~evstereo.inference.stream.StereoStream`) and the ONNX backend
(:class:`~evstereo.inference.onnx_runtime.OnnxDisparityModel`) all predict through it.

Frames at a rate lie on one grid: every ``1 / rate_hz`` s after the first time both cameras
recorded, frame ``k = 1, 2, ...`` at ``first + k / rate_hz`` (:func:`rate_frame_time`).
"""

from __future__ import annotations

import os
import types
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from evstereo.calibration import StereoCalibration
from evstereo.compiler_cache import use_private_compiler_caches
from evstereo.config import ConfigError, from_dict, to_dict
from evstereo.data import RepresentationConfig
from evstereo.data.source import (
    StereoEventSource,
    choose_rectification,
    rectification_from_calibration,
    sensor_size_of,
)
from evstereo.events import load_rectify_map
from evstereo.experiment.checkpoint import CheckpointError
from evstereo.experiment.config import check_input_channels
from evstereo.experiment.device import DeviceError, autocast, resolve_device
from evstereo.experiment.loading import load_trained_model
from evstereo.inference.onnx_runtime import OnnxDisparityModel
from evstereo.io_utils import check_input_file
from evstereo.limits import check_image_size
from evstereo.models.folding import fold_batchnorm
from evstereo.models.pretrained import resolve_model_file, sha256_of

#: How ``predict`` and the stream may run the network: float32, or bfloat16 autocast (its error and
#: speed are measured in docs/performance.md; it pays only on CPUs with native bfloat16).
PRECISIONS = ("fp32", "bf16")
#: Frames per second of ``predict``, ``--follow`` and the stream when no rate is given.
DEFAULT_RATE_HZ = 10.0
#: What :attr:`Rectification.description` says of maps handed over.
GIVEN_MAPS = "given rectify maps"


class InferenceModel(torch.nn.Module):
    """A model in eval mode run as ``predict`` runs it: under bfloat16 autocast for ``bf16``,
    through ``torch.compile`` when ``compiled``; the disparity always comes back in float32.

    Shapes: the model's own (a batch dict in, a dict with ``disparity`` (B, 1, H, W) out).
    """

    def __init__(
        self, model: torch.nn.Module, device: torch.device, precision: str = "fp32", compiled: bool = False
    ):
        super().__init__()
        check_precision(precision)
        if compiled:
            use_private_compiler_caches()  # never a cache folder another user could have planted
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
                    raise DeviceError(
                        f"torch.compile failed ({type(exc).__name__}: {exc}); run without --compile"
                    ) from exc
                raise
        return {**outputs, "disparity": outputs["disparity"].float()}


def check_precision(precision: str) -> None:
    """Raise ConfigError unless ``precision`` is one of :data:`PRECISIONS`."""
    if precision not in PRECISIONS:
        raise ConfigError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")


@torch.no_grad()
def frame_disparity(model: torch.nn.Module, batch: dict[str, torch.Tensor], frame: str) -> np.ndarray:
    """The disparity of one frame, what ``predict`` writes and the stream yields.

    Args:
        model: in eval mode, or an :class:`~evstereo.inference.onnx_runtime.OnnxDisparityModel`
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
        raise CheckpointError(
            f"{frame}: the model's disparity is NaN or infinite at {bad} of {disparity.size} pixels "
            "(damaged weights or a diverged training?)"
        )
    return np.maximum(disparity, 0.0)


def rate_frames_until(first_us: int, last_us: int, rate_hz: float) -> int:
    """How many frames of the ``rate_hz`` grid after ``first_us`` are due by ``last_us``: frame
    ``k = 1, 2, ...`` lies at ``first_us + k / rate_hz`` s, and is due once that is ``<= last_us``."""
    return int((last_us - first_us) // (1e6 / rate_hz))


def rate_frame_time(first_us: int, rate_hz: float, number: int) -> int:
    """The timestamp (µs, rounded) of frame ``number`` (1, 2, ...) of the ``rate_hz`` grid after ``first_us``."""
    return int(round(first_us + (1e6 / rate_hz) * number))


@dataclass(frozen=True)
class PredictorOptions:
    """How to build a :class:`Predictor`.

    Attributes:
        checkpoint: a checkpoint written by ``evstereo train`` or a shipped model's name
            (``"small-synthetic"``).
        representation: changes to the checkpoint's representation config
            (``data.representation.*``), e.g. ``{"window": "time", "window_us": 50000}``.
        rectify_maps: the left and right camera's ``rectify_map.h5``; default: a
            ``rectify_map.h5`` beside each DSEC ``events.h5``, else maps computed from the
            calibration, else none (the events are taken as rectified).
        calibration: a DSEC ``cam_to_cam.yaml``: depth in metres (and the rectification).
        sensor_size: (height, width) of the raw sensors when the files do not say it; default:
            the rectify maps' size.
        device: ``"cpu"``, ``"cuda"``, ``"cuda:N"`` or ``"auto"``.
        precision: ``"fp32"`` or ``"bf16"`` (:data:`PRECISIONS`).
        compiled: run the network through ``torch.compile`` (the first frame then takes minutes).
        inference: ``"soft"``, ``"local"`` or ``"wta"``, to override how disparity is read.
        onnx_model: an ``.onnx`` file exported from ``checkpoint`` (``evstereo export``): the network
            runs in onnxruntime on the CPU in float32 (the checkpoint still gives the
            representation and the colour scale).

    Raises:
        ConfigError: a sensor size that is not two positive numbers, an unknown precision, or an
            ONNX model with a device, precision, ``torch.compile`` or inference of PyTorch's.
    """

    checkpoint: str | os.PathLike
    representation: Mapping[str, Any] | None = field(default_factory=dict)
    rectify_maps: tuple[str | os.PathLike, str | os.PathLike] | None = None
    calibration: str | os.PathLike | None = None
    sensor_size: tuple[int, int] | None = None
    device: str = "cpu"
    precision: str = "fp32"
    compiled: bool = False
    inference: str | None = None
    onnx_model: str | os.PathLike | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "representation", types.MappingProxyType(dict(self.representation or {})))
        if self.rectify_maps is not None:
            object.__setattr__(self, "rectify_maps", tuple(self.rectify_maps))
        if self.sensor_size is not None:
            size = tuple(self.sensor_size)
            if len(size) != 2 or min(size) < 1:
                raise ConfigError(
                    f"--sensor-size must be two positive numbers (height width), got {' '.join(map(str, size))}"
                )
            object.__setattr__(self, "sensor_size", check_image_size(*size, "--sensor-size"))
        check_precision(self.precision)
        if self.onnx_model is not None and (
            self.device != "cpu" or self.inference is not None or self.precision != "fp32" or self.compiled
        ):
            raise ConfigError(
                "an ONNX model runs on the CPU in float32 with the inference it was exported with: "
                "no --device, --inference, --precision or --compile"
            )
        for path, what in self._input_files():
            check_input_file(path, what)

    def _input_files(self) -> list[tuple[str | os.PathLike, str]]:
        """The files the options name besides the checkpoint, with what each is for."""
        files = [(path, "rectify map") for path in self.rectify_maps or ()]
        if self.calibration is not None:
            files.append((self.calibration, "calibration file"))
        if self.onnx_model is not None:
            files.append((self.onnx_model, "ONNX model"))
        return files


@dataclass(frozen=True, eq=False)
class Prediction:
    """One predicted frame.

    Attributes:
        timestamp_us: the frame time; its window holds events before it.
        disparity: float32 (H, W) pixels in the rectified left view, >= 0.
        depth: float32 (H, W) metres, 0 where there is no estimate; None without a calibration.
    """

    timestamp_us: int
    disparity: np.ndarray
    depth: np.ndarray | None


@dataclass(frozen=True, eq=False)
class Rectification:
    """The rectification of two cameras and the size of their raw sensors.

    Attributes:
        maps: float32 (H, W, 2) of the left and right camera; None: the events are taken as rectified.
        description: where the maps came from, in words (for reports).
        sensor_size: (H, W) of the raw sensors: the one given, else the maps' size, else None.
    """

    maps: tuple[np.ndarray, np.ndarray] | None
    description: str
    sensor_size: tuple[int, int] | None

    @classmethod
    def of(
        cls,
        maps: tuple[np.ndarray, np.ndarray] | None,
        description: str,
        sensor_size: tuple[int, int] | None = None,
    ) -> Rectification:
        """``maps`` and ``description`` with the sensor size given, else that of the maps."""
        return cls(maps, description, sensor_size_of(sensor_size, maps))

    @classmethod
    def given_or_calibrated(
        cls,
        maps: tuple[np.ndarray, np.ndarray] | None,
        calibration: StereoCalibration | None,
        sensor_size: tuple[int, int] | None = None,
    ) -> Rectification:
        """``maps`` when given, else maps computed from ``calibration``, else none."""
        if maps is not None:
            return cls.of(maps, GIVEN_MAPS, sensor_size)
        return cls.of(*rectification_from_calibration(calibration), sensor_size)


class Predictor:
    """A trained model ready for frames: loaded once, then called per frame (see the module doc).

    Args:
        options: what to load and how to run it.

    Attributes:
        options: as given.
        model: what maps a batch to the disparity: the checkpoint's model in eval mode with its
            BatchNorms folded (:func:`~evstereo.models.folding.fold_batchnorm`) run at the
            precision asked (:class:`InferenceModel`), or the ONNX model.
        representation: the checkpoint's representation config with the options' changes.
        max_disparity: the checkpoint model's largest disparity (the colour pictures' scale).
        calibration: the loaded calibration, or None.
        device: where the network input goes.

    Raises:
        DeviceError: a device this machine does not have.
        UnknownModelError, CheckpointError: as :func:`~evstereo.experiment.loading.load_trained_model`.
        ConfigError: representation changes naming an unknown key or making an impossible
            representation, or one whose number of MES channels the model was not built for.
        MissingOnnxError: an ONNX model without onnxruntime installed.
    """

    def __init__(self, options: PredictorOptions):
        device = resolve_device(options.device)
        if options.compiled:
            use_private_compiler_caches()  # refused before the model is loaded
        model, config, _ = load_trained_model(options.checkpoint, device, options.inference)
        representation = changed_representation(config.data.representation, options.representation)
        check_input_channels(config.model, representation)
        if options.onnx_model is None:
            fold_batchnorm(model)
            network = InferenceModel(model, device, options.precision, options.compiled).eval()
        else:
            checkpoint_sha256 = sha256_of(resolve_model_file(options.checkpoint))
            network = OnnxDisparityModel(options.onnx_model, checkpoint_sha256=checkpoint_sha256)
        calibration = StereoCalibration.from_dsec_yaml(options.calibration) if options.calibration else None
        self._hold(options, network, representation, calibration, device, config.model.max_disparity)

    @classmethod
    def from_model(
        cls,
        model: torch.nn.Module,
        representation: RepresentationConfig,
        *,
        calibration: StereoCalibration | None = None,
        device: torch.device | str = "cpu",
    ) -> Predictor:
        """A predictor of a model already in memory, run as it is (it is put in eval mode); its
        :attr:`options` name no checkpoint and :attr:`max_disparity` is None."""
        predictor = cls.__new__(cls)
        options = PredictorOptions(checkpoint="a model in memory", device=str(device))
        predictor._hold(options, model.eval(), representation, calibration, torch.device(device), None)
        return predictor

    def _hold(self, options, model, representation, calibration, device, max_disparity) -> None:
        self.options = options
        self.model = model
        self.representation = representation
        self.calibration = calibration
        self.device = device
        self.max_disparity = max_disparity

    def rectification(self, event_paths: tuple[Path, Path] | None = None) -> Rectification:
        """The rectification of the options: their rectify maps, else (for DSEC ``events.h5``
        ``event_paths``) a ``rectify_map.h5`` beside each, else maps computed from the calibration,
        else none; with the options' sensor size, else the maps'."""
        if event_paths is not None:
            return Rectification.of(
                *choose_rectification(event_paths, self.options.rectify_maps, self.calibration),
                self.options.sensor_size,
            )
        paths = self.options.rectify_maps
        maps = None if paths is None else (load_rectify_map(paths[0]), load_rectify_map(paths[1]))
        return Rectification.given_or_calibrated(maps, self.calibration, self.options.sensor_size)

    def open_recording(
        self, left_path: str | os.PathLike, right_path: str | os.PathLike
    ) -> StereoEventSource:
        """The stereo source of two event files of one kind, rectified as :meth:`rectification` says
        (:meth:`StereoEventSource.from_files`)."""
        return StereoEventSource.from_files(
            left_path, right_path, self.options.rectify_maps, self.calibration, self.options.sensor_size
        )

    def predict(self, source: StereoEventSource, timestamp_us: int, frame: str) -> Prediction:
        """The frame at ``timestamp_us`` of ``source``: its network input
        (:meth:`StereoEventSource.network_input` of :attr:`representation`), the disparity
        (:func:`frame_disparity`) and the depth of the calibration.

        Raises:
            ValueError: the model's disparity is NaN or infinite somewhere (naming ``frame``).
        """
        batch = source.network_input(timestamp_us, self.representation, self.device)
        disparity = frame_disparity(self.model, batch, frame)
        depth = None if self.calibration is None else self.calibration.depth_from_disparity(disparity)
        return Prediction(timestamp_us, disparity, depth)


def changed_representation(
    representation: RepresentationConfig, changes: Mapping[str, Any]
) -> RepresentationConfig:
    """``representation`` with ``changes`` (field name -> value, as ``--set data.representation.*``
    gives them), checked as a config read from YAML is.

    Raises:
        ConfigError: an unknown field, a value of the wrong type, or an impossible representation.
    """
    if not changes:
        return representation
    return from_dict(RepresentationConfig, {**to_dict(representation), **changes}, "data.representation")

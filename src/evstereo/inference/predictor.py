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
from evstereo.config import ConfigError, from_dict, quoted, to_dict
from evstereo.data import RepresentationConfig
from evstereo.data.depth_gt import depth_from_disparity
from evstereo.data.hint_files import HintFolder, HintFrame, LidarHints
from evstereo.data.hints import HintRequest, check_hint_maps
from evstereo.data.recording_files import benchmark_of_file, open_benchmark_recording
from evstereo.data.source import (
    StereoEventSource,
    check_maps_fit_calibration,
    choose_rectification,
    rectification_from_calibration,
    sensor_size_of,
)
from evstereo.errors import InvalidArgumentError
from evstereo.events import load_rectify_map
from evstereo.experiment.checkpoint import CheckpointError
from evstereo.experiment.config import check_input_channels
from evstereo.experiment.device import DeviceError, autocast, resolve_device
from evstereo.experiment.loading import load_trained_model
from evstereo.guidance import ProxyHints
from evstereo.inference.fast_mode import (
    internal_network_input,
    internal_size,
    internal_window,
    to_frame_disparity,
    to_frame_grid,
)
from evstereo.inference.onnx_runtime import OnnxDisparityModel
from evstereo.io_utils import check_input_file
from evstereo.limits import check_image_size
from evstereo.models.config import ModelConfig
from evstereo.models.folding import fold_batchnorm
from evstereo.models.pretrained import resolve_model_file, sha256_of

#: How ``predict`` and the stream may run the network: float32, or bfloat16 autocast (its error and
#: speed are measured in docs/performance.md; it pays only on CPUs with native bfloat16).
PRECISIONS = ("fp32", "bf16")
#: Frames per second of ``predict``, ``--follow`` and the stream when no rate is given.
DEFAULT_RATE_HZ = 10.0
#: The sequence name of a recording's frames in hint requests (hint folders of one recording are flat).
RECORDING = "recording"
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
        raise ConfigError(
            f"precision (--precision) must be one of {', '.join(PRECISIONS)}, got {quoted(precision)}"
        )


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
        calibration: a DSEC ``cam_to_cam.yaml``: depth in metres (and the rectification); for an
            MVSEC data file, the scene's ``<scene>_calib.zip`` or its folder (default: the one
            beside the file; :mod:`evstereo.data.recording_files`).
        sensor_size: (height, width) of the raw sensors when the files do not say it; default:
            the rectify maps' size.
        device: ``"cpu"``, ``"cuda"``, ``"cuda:N"`` or ``"auto"``.
        precision: ``"fp32"`` or ``"bf16"`` (:data:`PRECISIONS`).
        compiled: run the network through ``torch.compile`` (the first frame then takes minutes).
        inference: ``"soft"``, ``"local"`` or ``"wta"``, to override how disparity is read.
        onnx_model: an ``.onnx`` file exported from ``checkpoint`` (``evstereo export``): the network
            runs in onnxruntime on the CPU in float32 (the checkpoint still gives the
            representation and the colour scale).
        hints: where each frame's hints come from, for a model trained with hints: ``"proxy"``
            (the proxy labels of the frame's own events) or a folder of per-frame hint files
            (:mod:`evstereo.data.hint_files`); None: no hints.
        lidar: LiDAR points (a ``.npy`` of N x 3, or a folder of per-frame ones), projected with
            ``calibration`` and the ``cam_to_lidar.yaml`` beside it; instead of ``hints``.
        fast: the fast mode (:mod:`~evstereo.inference.fast_mode`): the network runs at half the
            frame's width and height; with ``onnx_model``, a graph exported with ``--fast``.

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
    hints: str | os.PathLike | None = None
    lidar: str | os.PathLike | None = None
    fast: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "representation", types.MappingProxyType(dict(self.representation or {})))
        if self.rectify_maps is not None:
            object.__setattr__(self, "rectify_maps", tuple(self.rectify_maps))
        if self.sensor_size is not None:
            size = tuple(self.sensor_size)
            if len(size) != 2 or min(size) < 1:
                raise ConfigError(
                    "sensor_size (--sensor-size) must be two positive numbers (height width), got "
                    + " ".join(map(str, size))
                )
            object.__setattr__(self, "sensor_size", check_image_size(*size, "sensor_size (--sensor-size)"))
        check_precision(self.precision)
        if self.onnx_model is not None and (
            self.device != "cpu" or self.inference is not None or self.precision != "fp32" or self.compiled
        ):
            raise ConfigError(
                "an ONNX model runs on the CPU in float32 with the inference it was exported with: no "
                "device (--device), inference (--inference), precision (--precision) or compiled (--compile)"
            )
        if self.hints is not None and self.lidar is not None:
            raise ConfigError("give one hint source: hints (--hints) or lidar (--lidar), not both")
        if self.lidar is not None and self.calibration is None:
            raise ConfigError(
                f"lidar (--lidar) {self.lidar}: LiDAR points need the rig's calibration (--calibration)"
            )
        if self.fast and (self.hints is not None or self.lidar is not None):
            raise ConfigError(
                "fast (--fast) runs without hints: give no hints (--hints) or lidar (--lidar) with it"
            )
        if self.fast and self.compiled:
            raise ConfigError(
                "fast (--fast) and compiled (--compile): torch.compile has not been measured in the fast mode"
            )

    def check_input_files(self) -> None:
        """Refuse a file the options name (besides the checkpoint) that is absent or not a regular
        file (a FIFO would block the read forever), before anything is loaded."""
        for path, what in self._input_files():
            check_input_file(path, what)

    def _input_files(self) -> list[tuple[str | os.PathLike, str]]:
        """The files the options name besides the checkpoint, with what each is for."""
        files = [(path, "rectify map") for path in self.rectify_maps or ()]
        if self.calibration is not None:
            files.append((self.calibration, "calibration file"))
        if self.onnx_model is not None:
            files.append((self.onnx_model, "ONNX model"))
        if self.lidar is not None and not Path(self.lidar).is_dir():  # a folder holds one file a frame
            files.append((self.lidar, "LiDAR points file"))
        return files


@dataclass(frozen=True, eq=False)
class Prediction:
    """One predicted frame.

    Attributes:
        timestamp_us: the frame time; its window holds events before it.
        disparity: float32 (H, W) pixels in the rectified left view, >= 0.
        depth: float32 (H, W) metres, 0 where there is no estimate; None without a calibration.
        left_polarity: int8 (H, W), the polarity of the newest left event per pixel of the
            frame's window (+1 ON, -1 OFF, 0 none): MES channel 0 of the network input.
    """

    timestamp_us: int
    disparity: np.ndarray
    depth: np.ndarray | None
    left_polarity: np.ndarray | None = None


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


def is_benchmark_calibration(path: str | os.PathLike) -> bool:
    """Whether a ``--calibration`` is an MVSEC scene's (a ``.zip`` or a folder), not a DSEC YAML."""
    return Path(path).suffix.lower() == ".zip" or Path(path).is_dir()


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
        takes_hints: whether the model reads hints (trained with them).
        fast: whether frames are predicted in the fast mode (:mod:`~evstereo.inference.fast_mode`).
        hint_source: where each frame's hints come from (:meth:`use_hints`, :meth:`open_hints`),
            or None.

    Raises:
        DeviceError: a device this machine does not have.
        UnknownModelError, CheckpointError: as :func:`~evstereo.experiment.loading.load_trained_model`.
        ConfigError: representation changes naming an unknown key or making an impossible
            representation, or one whose number of MES channels the model was not built for.
        MissingOnnxError: an ONNX model without onnxruntime installed.
    """

    def __init__(self, options: PredictorOptions):
        options.check_input_files()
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
            check_onnx_mode(network, options.fast)
        calibration = None
        if options.calibration and not is_benchmark_calibration(options.calibration):
            calibration = StereoCalibration.from_dsec_yaml(options.calibration)
        self._hold(options, network, representation, calibration, device, config.model.max_disparity)
        self.fast = options.fast
        self.takes_hints = network.takes_hints if options.onnx_model is not None else config.model.uses_hints
        if options.hints is not None or options.lidar is not None:
            self._check_takes_hints()
            if options.hints is not None and os.fspath(options.hints) == "proxy":
                self.hint_source = ProxyHints(int(self.max_disparity))

    @classmethod
    def from_model(
        cls,
        model: torch.nn.Module,
        representation: RepresentationConfig,
        *,
        calibration: StereoCalibration | None = None,
        device: torch.device | str = "cpu",
        fast: bool = False,
    ) -> Predictor:
        """A predictor of a model already in memory, run as it is (it is put in eval mode); its
        :attr:`options` name no checkpoint and :attr:`max_disparity` is None."""
        predictor = cls.__new__(cls)
        options = PredictorOptions(checkpoint="a model in memory", device=str(device), fast=fast)
        predictor._hold(options, model.eval(), representation, calibration, torch.device(device), None)
        predictor.fast = fast
        config = getattr(model, "config", None)
        predictor.takes_hints = bool(config is not None and config.uses_hints)
        return predictor

    def _hold(self, options, model, representation, calibration, device, max_disparity) -> None:
        self.options = options
        self.model = model
        self.representation = representation
        self.calibration = calibration
        self.device = device
        self.max_disparity = max_disparity
        self.hint_source = None
        self.recording_focal_baseline: float | None = None
        self.recording_size: tuple[int, int] | None = None

    @property
    def gives_depth(self) -> bool:
        """Whether predictions come with depth: a calibration, or a benchmark file's ``f * b``."""
        return self.calibration is not None or self.recording_focal_baseline is not None

    def _check_takes_hints(self) -> None:
        if not self.takes_hints:
            raise InvalidArgumentError(
                f"{self.options.checkpoint}: the model was built without hint support (trained without "
                "hints); run it without --hints / --lidar, or use a hint-trained model (preset small_guided)"
            )

    def use_hints(self, source) -> None:
        """Give every frame the hints of ``source`` (a hint source, :mod:`evstereo.data.hints`:
        called with each frame's :class:`~evstereo.data.hints.HintRequest`), or none (None).

        Raises:
            ValueError: hints for a model without hint support.
        """
        if source is not None:
            self._check_takes_hints()
            if self.fast:
                raise InvalidArgumentError("the fast mode runs without hints: give no hint source with it")
        self.hint_source = source

    def open_hints(self, frames: list[HintFrame]) -> None:
        """Open the hint folder or LiDAR files of the options for ``frames`` (of the sequence
        ``"recording"``), checking every file before any frame is predicted."""
        if self.options.lidar is not None:
            self.use_hints(
                LidarHints(self.options.lidar, frames, self.options.calibration, self.max_disparity)
            )
        elif self.options.hints is not None and os.fspath(self.options.hints) != "proxy":
            focal_baseline = (
                self.recording_focal_baseline if self.calibration is None else self.calibration.focal_baseline
            )
            size = self.frame_size()  # only hint files need it: a recording without them may not say it
            folder = HintFolder(self.options.hints, frames, *size, self.max_disparity, focal_baseline)
            self.use_hints(folder)

    def frame_size(self) -> tuple[int, int]:
        """(H, W) of the rectified frames: the calibration's rectified size, else the sensor's."""
        if self.calibration is not None:
            return self.calibration.left.rect_height, self.calibration.left.rect_width
        if self.recording_size is not None:
            return self.recording_size
        rectification = self.rectification()
        if rectification.sensor_size is None:
            raise InvalidArgumentError("hint files need the frame size: give --calibration or --sensor-size")
        return tuple(int(n) for n in rectification.sensor_size)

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
        maps = None
        if paths is not None:
            maps = (load_rectify_map(paths[0]), load_rectify_map(paths[1]))
            check_maps_fit_calibration(maps, tuple(Path(p) for p in paths), self.calibration)
        return Rectification.given_or_calibrated(maps, self.calibration, self.options.sensor_size)

    def open_recording(
        self, left_path: str | os.PathLike, right_path: str | os.PathLike | None = None
    ) -> StereoEventSource:
        """The stereo source of two event files of one kind, rectified as :meth:`rectification` says
        (:meth:`StereoEventSource.from_files`), or of one MVSEC or M3ED data file holding both
        cameras (``right_path`` None or the same file), rectified by its data set's calibration
        (:func:`~evstereo.data.recording_files.open_benchmark_recording`), whose ``f * b`` then
        gives the depth.

        Raises:
            InvalidArgumentError: no ``right_path`` for a file of one camera, or options that a
                benchmark file does not take (rectify maps, a sensor size, LiDAR points).
        """
        dataset = benchmark_of_file(left_path)
        if dataset is not None:
            self._check_benchmark_options(left_path, right_path, dataset)
            recording = open_benchmark_recording(left_path, self.options.calibration)
            self.recording_focal_baseline = recording.focal_baseline
            self.recording_size = (recording.source.height, recording.source.width)
            return recording.source
        if right_path is None:
            raise InvalidArgumentError(
                f"{left_path}: not an MVSEC or M3ED file holding both cameras; give the RIGHT camera's file too"
            )
        if self.options.calibration and is_benchmark_calibration(self.options.calibration):
            raise InvalidArgumentError(
                f"--calibration {self.options.calibration}: an MVSEC calibration rectifies an MVSEC "
                f"*_data.hdf5, not {left_path}; give a DSEC cam_to_cam.yaml"
            )
        return StereoEventSource.from_files(
            left_path, right_path, self.options.rectify_maps, self.calibration, self.options.sensor_size
        )

    def _check_benchmark_options(
        self, left_path: str | os.PathLike, right_path: str | os.PathLike | None, dataset: str
    ) -> None:
        if right_path is not None and Path(right_path).resolve() != Path(left_path).resolve():
            raise InvalidArgumentError(
                f"{left_path}: a {dataset.upper()} file holds both cameras; give it once, without {right_path}"
            )
        given = {
            "--rectify-maps": self.options.rectify_maps,
            "--sensor-size": self.options.sensor_size,
            "--lidar": self.options.lidar,
        }
        for flag, value in given.items():
            if value is not None:
                raise InvalidArgumentError(
                    f"{flag}: {left_path} is a {dataset.upper()} file, rectified by its own calibration; "
                    f"give no {flag}"
                )

    def predict(self, source: StereoEventSource, timestamp_us: int, frame: str, index: int = 0) -> Prediction:
        """The frame at ``timestamp_us`` of ``source``: its network input
        (:meth:`StereoEventSource.network_input` of :attr:`representation`) with the hints of
        :attr:`hint_source` (frame number ``index``), the disparity (:func:`frame_disparity`) and the
        depth of the calibration.

        Raises:
            ValueError: the model's disparity is NaN or infinite somewhere (naming ``frame``), or
                hints that do not fit the frame.
        """
        if self.fast:
            return self._predict_fast(source, timestamp_us, frame)
        batch = source.network_input(timestamp_us, self.representation, self.device)
        if self.hint_source is not None:
            batch |= self.frame_hints(source, timestamp_us, frame, index)
        disparity = frame_disparity(self.model, batch, frame)
        polarity = np.sign(batch["left_mes"][0, 0].cpu().numpy()).astype(np.int8)
        return Prediction(timestamp_us, disparity, self._depth(disparity), polarity)

    def _predict_fast(self, source: StereoEventSource, timestamp_us: int, frame: str) -> Prediction:
        """:meth:`predict` in the fast mode: the network on the internal grid, its disparity resized
        to the frame (:mod:`~evstereo.inference.fast_mode`)."""
        height, width = internal_size(source.height, source.width)
        window = internal_window(self.representation, height, width)
        batch = internal_network_input(
            source.windows(timestamp_us, window), window, height, width, self.device
        )
        disparity = to_frame_disparity(frame_disparity(self.model, batch, frame), source.height, source.width)
        polarity = np.sign(batch["left_mes"][0, 0].cpu().numpy()).astype(np.int8)
        polarity = to_frame_grid(polarity, source.height, source.width)
        return Prediction(timestamp_us, disparity, self._depth(disparity), polarity)

    def _depth(self, disparity: np.ndarray) -> np.ndarray | None:
        """Depth (H, W) in metres of a frame's disparity, or None without a calibration."""
        if self.calibration is not None:
            return self.calibration.depth_from_disparity(disparity)
        if self.recording_focal_baseline is not None:
            return depth_from_disparity(disparity, self.recording_focal_baseline, 0.0)
        return None

    def frame_hints(
        self, source: StereoEventSource, timestamp_us: int, frame: str, index: int
    ) -> dict[str, torch.Tensor]:
        """``hint_disparity`` and ``hint_confidence`` (1, 1, H, W) of a frame, from :attr:`hint_source`."""
        request = HintRequest(
            sequence=RECORDING,
            frame=index,
            timestamp_us=timestamp_us,
            file_index=index,
            height=source.height,
            width=source.width,
            ground_truth=None,
            windows=lambda: source.windows(timestamp_us, self.representation),
        )
        limit = float(
            self.max_disparity or getattr(self.model, "config", ModelConfig()).resolved().max_disparity
        )
        hints = check_hint_maps(self.hint_source(request, None), source.height, source.width, limit, frame)
        return {
            key: torch.from_numpy(np.ascontiguousarray(value))[None, None].to(self.device)
            for key, value in hints.maps().items()
        }


def check_onnx_mode(network: OnnxDisparityModel, fast: bool) -> None:
    """Refuse an ONNX graph of the other mode: a graph exported with ``--fast`` runs at the internal
    resolution and takes ``--fast``; one exported without it, the frame's, and not ``--fast``."""
    if fast and network.fast_scale is None:
        raise InvalidArgumentError(
            f"{network.path}: exported without --fast; export it with --fast for the fast mode, or run without --fast"
        )
    if not fast and network.fast_scale is not None:
        raise InvalidArgumentError(
            f"{network.path}: exported with --fast (the network at {network.fast_scale:g}x the frame's size); "
            "run it with --fast"
        )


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

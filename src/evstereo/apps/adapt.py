"""``adapt``: fine-tune a trained model to a user's own rig from its events alone, without ground truth.

1. read the recordings: every sequence of a DSEC-layout root's split (only ``events/`` is read,
   :mod:`evstereo.data.unlabelled`), or a pair of event files with their calibration; frames at
   ``adapt.rate_hz`` over the time both cameras recorded;
2. compute confident proxy labels on every frame (:func:`evstereo.proxy.proxy_labels`) and refuse
   labels too sparse to train on;
3. measure the model's agreement with them (before);
4. fine-tune on them: confidence-weighted smooth-L1 over the pyramid plus the left-right census
   loss (:func:`evstereo.losses.proxy.proxy_loss`), batch normalisation frozen, for the time
   budget; optionally rounds of self-training, each adding the model's own left-right-consistent
   predictions where the proxies have none;
5. measure the agreement again (after) and write a normal run folder.

A hint-trained model (``model.uses_hints``) adapts as it will be used, self-guided: at every step
a random half of each frame's proxies are its hints and the other half its targets; its agreement
is measured on the half it was not given. ``predict --hints proxy`` then runs it with all of them.

The run folder (what ``evaluate``, ``predict`` and ``adapt --resume`` take)::

    RUN/config.yaml             the experiment config of the adapted model (the source's, data.root set)
    RUN/adapt.yaml              what was adapted to and how (source checkpoint, recordings, settings)
    RUN/metrics.jsonl           {"kind": "proxies" | "before" | "train" | "after", ...} records
    RUN/checkpoints/last.pt     the adapted model (with the optimiser, for --resume)
    RUN/.lock                   held while adapting

Everything that can be refused is checked before anything is written: the settings, the output
folder, the checkpoint, the recordings and the proxies' density.
"""

from __future__ import annotations

import dataclasses
import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from evstereo.calibration import StereoCalibration
from evstereo.config import (
    ConfigError,
    apply_overrides,
    dump_yaml,
    from_dict,
    parse_yaml,
    quoted,
    save_yaml,
    to_dict,
)
from evstereo.data import StereoEventSource
from evstereo.data.datasets import AUTO, get_benchmark
from evstereo.data.representation import FrameRepresentation, network_tensors
from evstereo.data.transforms import pad_frame
from evstereo.data.unlabelled import UnlabelledRecording, unlabelled_pair, unlabelled_split
from evstereo.errors import EvstereoError
from evstereo.events import event_count_images
from evstereo.experiment.checkpoint import load_checkpoint, load_model_weights, save_checkpoint
from evstereo.experiment.config import ExperimentConfig
from evstereo.experiment.device import resolve_device
from evstereo.experiment.loading import load_trained_model
from evstereo.hint_keys import HINT_KEYS
from evstereo.inference.camera_order import warn_if_cameras_look_swapped
from evstereo.io_utils import atomic_write_text, check_input_file
from evstereo.locking import FolderLock
from evstereo.losses import LossConfig
from evstereo.losses.proxy import proxy_loss
from evstereo.proxy import ProxyLabels, ProxyParams, proxy_labels
from evstereo.training.run_dir import RunDirectory
from evstereo.training.threads import TRIAL_MIN_STEPS, apply_thread_policy, available_cores, plan_thread_trial

#: ``--minutes`` above this is refused (a week).
MAX_MINUTES = 7 * 24 * 60.0


class AdaptError(EvstereoError, ValueError):
    """Adaptation cannot start: bad input, named in one line; nothing was written."""


@dataclass(frozen=True)
class AdaptConfig:
    """How to adapt (``--set adapt.KEY=VALUE``); saved in ``RUN/adapt.yaml``.

    Attributes:
        rate_hz: frames per second taken over each recording.
        batch_size: frames per optimiser step.
        lr: Adam's learning rate (constant).
        census_weight: weight of the left-right census loss on E_EAA.
        self_training_rounds: after the first part of the budget, this many rounds each adding the
            model's own left-right-consistent predictions (within ``self_training_tolerance`` px)
            where the proxies have no label (confidence ``self_training_confidence``).
        min_proxy_density: refuse to adapt when the proxies label fewer pixels than this share.
        checkpoint_every_steps: save ``last.pt`` this often (and at the end).
        agreement_frames: the agreement with the proxies is measured on this many frames, evenly
            spread (each costs a forward pass before and after).
        seed: of the batch order.
        proxy: the proxy matcher's settings.
    """

    rate_hz: float = 10.0
    batch_size: int = 2
    lr: float = 1e-4
    census_weight: float = 0.1
    self_training_rounds: int = 0
    self_training_tolerance: float = 0.5
    self_training_confidence: float = 0.3
    min_proxy_density: float = 0.005
    checkpoint_every_steps: int = 50
    agreement_frames: int = 12
    seed: int = 0
    proxy: ProxyParams = field(default_factory=ProxyParams)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lr) and 0 < self.lr <= 1):
            raise ConfigError(f"adapt.lr must be in (0, 1], got {self.lr}")
        if not 1 <= self.batch_size <= 64:
            raise ConfigError(f"adapt.batch_size must be in 1..64, got {self.batch_size}")
        if not self.census_weight >= 0:
            raise ConfigError(f"adapt.census_weight must be >= 0, got {self.census_weight}")
        if not 0 <= self.self_training_rounds <= 10:
            raise ConfigError(f"adapt.self_training_rounds must be in 0..10, got {self.self_training_rounds}")
        if not 0 <= self.min_proxy_density < 1:
            raise ConfigError(f"adapt.min_proxy_density must be in [0, 1), got {self.min_proxy_density}")
        if not 1 <= self.agreement_frames <= 10_000:
            raise ConfigError(f"adapt.agreement_frames must be in 1..10000, got {self.agreement_frames}")
        if self.checkpoint_every_steps < 1:
            raise ConfigError(f"adapt.checkpoint_every_steps must be >= 1, got {self.checkpoint_every_steps}")
        if not 0 < self.self_training_confidence <= 1:
            raise ConfigError(
                f"adapt.self_training_confidence must be in (0, 1], got {self.self_training_confidence}"
            )


@dataclass(frozen=True)
class AdaptTarget:
    """What to adapt to: a data set's ``root`` and ``split`` (``dataset``: its layout, ``auto``:
    detected from the files), or a ``left`` / ``right`` pair of event files with an optional DSEC
    ``cam_to_cam.yaml`` ``calibration``."""

    root: str = ""
    split: str = "train"
    dataset: str = AUTO
    left: str = ""
    right: str = ""
    calibration: str = ""

    def describe(self) -> str:
        if self.root:
            return f"split {self.split!r} of {self.root}"
        return f"{self.left} + {self.right}"


@dataclass(frozen=True)
class AdaptJob:
    """One ``evstereo adapt`` call.

    Attributes:
        checkpoint: the model to adapt (a checkpoint path or a shipped name); on ``resume`` the
            run's own.
        target: the recordings.
        out: the run folder.
        minutes: the time budget of this call, all stages included.
        overrides: ``adapt.KEY=VALUE`` and ``data.KEY=VALUE`` (the checkpoint's data config,
            e.g. ``data.representation.events_per_pixel=1.1``).
        device: ``auto``, ``cpu`` or ``cuda``.
        resume: continue the adaptation in ``out``.
        progress: show progress bars.
    """

    checkpoint: str
    target: AdaptTarget
    out: str
    minutes: float = 10.0
    overrides: tuple[str, ...] = ()
    device: str = "cpu"
    resume: bool = False
    progress: bool = True


@dataclass
class _Frame:
    name: str
    timestamp_us: int
    representation: FrameRepresentation
    labels: ProxyLabels
    extra: ProxyLabels | None = None  # self-training labels where the proxies have none


@dataclass(frozen=True)
class AdaptResult:
    """What :func:`adapt` did: the run folder, steps, the proxies and the agreement before and after."""

    run_dir: Path
    steps: int
    frames: int
    proxy_density: float
    before: dict
    after: dict
    seconds: float


def check_minutes(minutes: float) -> float:
    """``minutes`` if it is a usable time budget, else :class:`AdaptError` naming it."""
    if not (isinstance(minutes, (int, float)) and math.isfinite(minutes) and 0 < minutes <= MAX_MINUTES):
        raise AdaptError(f"--minutes must be a number of minutes in (0, {MAX_MINUTES:g}], got {minutes}")
    return float(minutes)


def split_overrides(overrides: tuple[str, ...]) -> tuple[list[str], list[str]]:
    """``adapt.*`` overrides (prefix dropped) and ``data.*`` ones; anything else is refused."""
    adapt_items, data_items = [], []
    for item in overrides:
        key = item.split("=", 1)[0].strip()
        if key.startswith("adapt."):
            adapt_items.append(item[len("adapt.") :])
        elif key.startswith("data."):
            data_items.append(item)
        else:
            raise AdaptError(
                f"--set {quoted(item)}: adapt takes adapt.KEY=VALUE (its settings) and data.KEY=VALUE "
                "(the checkpoint's data config); the model cannot change"
            )
    return adapt_items, data_items


def _check_out_folder(paths: RunDirectory, resume: bool) -> None:
    adapt_file = paths.root / "adapt.yaml"
    paths.check_layout()
    if resume:
        if not (adapt_file.is_file() and paths.last.is_file()):
            raise AdaptError(f"{paths.root}: no adaptation to resume (no adapt.yaml and checkpoints/last.pt)")
        return
    if paths.root.is_symlink():
        raise AdaptError(f"{paths.root}: the output folder is a symbolic link; give a real folder")
    if paths.root.exists() and not paths.root.is_dir():
        raise AdaptError(f"{paths.root}: exists and is not a folder")
    if paths.root.is_dir() and any(p.name != ".lock" for p in paths.root.iterdir()):
        kind = (
            "an adaptation" if adapt_file.exists() else ("a training run" if paths.holds_run() else "files")
        )
        hint = f"; continue it with `evstereo adapt --resume {paths.root}`" if adapt_file.exists() else ""
        raise AdaptError(f"{paths.root} already holds {kind}: choose another --out{hint}")


def _recordings(target: AdaptTarget, config: ExperimentConfig, rate_hz: float) -> list[UnlabelledRecording]:
    rep = config.data.representation
    if target.root:
        dataset = config.data.dataset if target.dataset == AUTO else target.dataset
        data = dataclasses.replace(config.data, root=target.root, sequences=(), dataset=dataset)
        return unlabelled_split(data, target.split, rate_hz)
    if not (target.left and target.right):
        raise AdaptError("give --data ROOT or the two event files LEFT RIGHT")
    for path, what in (
        (target.left, "event file"),
        (target.right, "event file"),
        (target.calibration, "calibration file"),
    ):
        if path:
            check_input_file(path, what, AdaptError)
    calibration = StereoCalibration.from_dsec_yaml(target.calibration) if target.calibration else None
    source = StereoEventSource.from_files(target.left, target.right, calibration=calibration)
    recording = unlabelled_pair(source, f"{Path(target.left).name} + {Path(target.right).name}", rate_hz, rep)
    warn_if_cameras_look_swapped(source, recording.timestamps, rep)
    return [recording]


def _frames(
    recordings: list[UnlabelledRecording], config: ExperimentConfig, settings: AdaptConfig, progress: bool
) -> list[_Frame]:
    """Every frame's representation and proxy labels: the windows are read in this thread, the
    matcher runs on every core (its numpy and OpenCV work releases the GIL), a bounded number of
    frames ahead."""
    rep = config.data.representation
    max_disparity = int(config.model.max_disparity)
    total = sum(len(r.timestamps) for r in recordings)
    ahead = 4 * available_cores()
    frames, pending = [], []
    with (
        tqdm(total=total, desc="proxy labels", unit="frame", disable=not progress, dynamic_ncols=True) as bar,
        ThreadPoolExecutor(available_cores()) as pool,
    ):
        for recording in recordings:
            source = recording.source
            for timestamp in recording.timestamps:
                left, right = source.windows(timestamp, rep)
                counts = [event_count_images(e, source.height, source.width) for e in (left, right)]
                labels = pool.submit(proxy_labels, *counts, max_disparity, settings.proxy)
                pending.append((recording.name, timestamp, source.representation(timestamp, rep), labels))
                while len(pending) > ahead:
                    frames.append(_finished_frame(pending.pop(0)))
                    bar.update(1)
            source.close()
        for item in pending:
            frames.append(_finished_frame(item))
            bar.update(1)
    return frames


def _finished_frame(item: tuple) -> _Frame:
    name, timestamp, representation, labels = item
    return _Frame(name, timestamp, representation, labels.result())


def _check_density(frames: list[_Frame], settings: AdaptConfig, target: AdaptTarget) -> float:
    density = float(np.mean([f.labels.density for f in frames]))
    if density < settings.min_proxy_density:
        raise AdaptError(
            f"{target.describe()}: the proxy labels cover {100 * density:.2f} % of the pixels of its "
            f"{len(frames)} frames, below adapt.min_proxy_density = {100 * settings.min_proxy_density:.2f} %: "
            "too sparse to train on; give longer windows (data.representation.events_per_pixel), more "
            "recordings or a looser matcher (adapt.proxy.min_zncc, adapt.proxy.uniqueness)"
        )
    return density


def hint_half(frame: _Frame, rng: np.random.Generator | None = None) -> np.ndarray:
    """bool (H, W): the proxies a hint-trained model is given as hints while it adapts, a random
    half of them (drawn from ``rng``, or fixed by the frame's time when None); the other half are
    its targets, so that it learns to propagate hints, not to copy them."""
    draw = rng if rng is not None else np.random.default_rng(frame.timestamp_us)
    return frame.labels.valid & (draw.random(frame.labels.valid.shape) < 0.5)


def _batch(
    frames: list[_Frame],
    num_channels: int,
    multiple: int,
    device: torch.device,
    guided: bool = False,
    rng: np.random.Generator | None = None,
) -> dict:
    """The network input and proxy targets of ``frames``; with ``guided`` also the hints
    (:func:`hint_half`, drawn from ``rng``), the targets then the other half of the proxies."""
    samples = []
    for frame in frames:
        maps = frame.representation.maps()
        disparity, confidence = frame.labels.disparity, frame.labels.confidence
        if guided:
            hinted = hint_half(frame, rng)
            maps["hint_disparity"] = np.where(hinted, disparity, 0).astype(np.float32)
            maps["hint_confidence"] = np.where(hinted, confidence, 0).astype(np.float32)
            disparity = np.where(hinted, np.nan, disparity)
            confidence = np.where(hinted, 0, confidence)
        if frame.extra is not None:
            use = ~frame.labels.valid & frame.extra.valid
            disparity = np.where(use, frame.extra.disparity, disparity)
            confidence = np.where(use, frame.extra.confidence, confidence)
        maps["proxy_disparity"] = np.nan_to_num(disparity).astype(np.float32)
        maps["proxy_confidence"] = confidence.astype(np.float32)
        tensors, padding = pad_frame(maps, multiple)
        sample = network_tensors(tensors, num_channels)
        for key in ("proxy_disparity", "proxy_confidence", *(HINT_KEYS if guided else ())):
            sample[key] = tensors[key].unsqueeze(0)
        samples.append(sample)
    return {key: torch.stack([s[key] for s in samples]).to(device) for key in samples[0]}


def _predict(
    model: torch.nn.Module, frame: _Frame, config: ExperimentConfig, device: torch.device, hinted: bool = True
) -> np.ndarray:
    """The model's disparity (H, W) of one frame (eval mode), a hint-trained model's with the
    frame's fixed :func:`hint_half` as hints (unless not ``hinted``)."""
    height, width = frame.labels.disparity.shape
    guided = hinted and config.model.uses_hints
    batch = _batch([frame], config.model.num_channels, config.data.pad_multiple or 1, device, guided)
    with torch.no_grad():
        disparity = model(batch)["disparity"][0, 0, :height, :width]
    return disparity.float().cpu().numpy()


def _right_view(
    model: torch.nn.Module, frame: _Frame, config: ExperimentConfig, device: torch.device
) -> np.ndarray:
    """The model's disparity (H, W) of the right view: the mirrored pair (right as left), mirrored back."""
    maps = frame.representation.maps()
    mirrored = FrameRepresentation(
        maps["right_code"][:, ::-1].copy(),
        maps["left_code"][:, ::-1].copy(),
        maps["right_motion"][:, ::-1].copy(),
        maps["left_motion"][:, ::-1].copy(),
        frame.representation.right_events,
        frame.representation.left_events,
    )
    flipped = dataclasses.replace(frame, representation=mirrored, extra=None)
    return _predict(model, flipped, config, device, hinted=False)[:, ::-1]


def agreement(
    model: torch.nn.Module, frames: list[_Frame], config: ExperimentConfig, device: torch.device, count: int
) -> dict:
    """The model's agreement with the proxies on up to ``count`` frames, evenly spread: the mean
    absolute difference on the labelled pixels (px) and the share of them within 1 px (%); for a
    hint-trained model, on the half of the proxies it is not given as hints."""
    model.eval()
    picked = sorted({int(i) for i in np.linspace(0, len(frames) - 1, min(len(frames), count))})
    differences = []
    for index in picked:
        frame = frames[index]
        valid = frame.labels.valid
        if config.model.uses_hints:
            valid = valid & ~hint_half(frame)
        prediction = _predict(model, frame, config, device)
        differences.append(np.abs(prediction[valid] - frame.labels.disparity[valid]))
    difference = np.concatenate(differences) if differences else np.zeros(0)
    if not difference.size:
        return {"frames": len(picked), "pixels": 0, "mae_px": math.nan, "within_1px_percent": math.nan}
    return {
        "frames": len(picked),
        "pixels": int(difference.size),
        "mae_px": float(difference.mean()),
        "within_1px_percent": float(100 * (difference <= 1).mean()),
    }


def self_training_labels(
    model: torch.nn.Module,
    frame: _Frame,
    config: ExperimentConfig,
    settings: AdaptConfig,
    device: torch.device,
) -> ProxyLabels:
    """The model's own labels of a frame: its disparity where the right view's, sampled at the
    matching column, agrees within ``settings.self_training_tolerance`` px, and the proxies have none."""
    left = _predict(model, frame, config, device)
    right = _right_view(model, frame, config, device)
    height, width = left.shape
    columns = np.round(np.arange(width)[None, :] - left).astype(np.int64)
    inside = (columns >= 0) & (columns < width)
    back = right[np.arange(height)[:, None], np.clip(columns, 0, width - 1)]
    keep = inside & (np.abs(back - left) <= settings.self_training_tolerance) & ~frame.labels.valid
    disparity = np.where(keep, left, np.nan).astype(np.float32)
    confidence = np.where(keep, settings.self_training_confidence, 0).astype(np.float32)
    return ProxyLabels(disparity, confidence)


def _freeze_batchnorm(model: torch.nn.Module) -> None:
    """Keep batch normalisation's running statistics (small adaptation batches would spoil them)."""
    for module in model.modules():
        if isinstance(module, torch.nn.modules.batchnorm._BatchNorm):
            module.eval()


def _read_adapt_file(path: Path) -> tuple[str, AdaptTarget, AdaptConfig]:
    document = parse_yaml(path.read_text(), aliases=True) or {}
    try:
        return (
            str(document["source_checkpoint"]),
            from_dict(AdaptTarget, document["target"], "target"),
            from_dict(AdaptConfig, document["adapt"], "adapt"),
        )
    except (KeyError, TypeError) as exc:
        raise AdaptError(f"{path}: not an adapt.yaml written by evstereo adapt ({exc})") from exc


def adapt(job: AdaptJob) -> AdaptResult:
    """Adapt a model to the recordings of ``job.target``, writing the run folder ``job.out``.

    Raises:
        AdaptError: bad input (named), before anything is written.
        ConfigError, CheckpointError, DatasetError: a bad setting, a checkpoint that is not a
            model, recordings that cannot be read; also before anything is written.
        FolderInUseError: another process adapts in ``job.out``.
    """
    started = time.perf_counter()
    budget_s = 60.0 * check_minutes(job.minutes)
    paths = RunDirectory(job.out, writer=True)
    paths.lock = FolderLock(paths.root, "another evstereo adapt")
    _check_out_folder(paths, job.resume)
    adapt_items, data_items = split_overrides(tuple(job.overrides))
    device = resolve_device(job.device)
    apply_thread_policy(device, loader_workers=0)
    if job.resume:
        source_checkpoint, target, settings = _read_adapt_file(paths.root / "adapt.yaml")
        if adapt_items or data_items:
            raise AdaptError("--resume continues an adaptation as it was set up: no --set")
        model, config, _ = load_trained_model(paths.last, device)
    else:
        source_checkpoint, target = job.checkpoint, job.target
        settings = apply_overrides(AdaptConfig(), adapt_items)
        if target.dataset != AUTO:
            get_benchmark(target.dataset)
        model, config, _ = load_trained_model(job.checkpoint, device)
        # The checkpoint's data.dataset described its training root, not the one adapted to.
        config = dataclasses.replace(config, data=dataclasses.replace(config.data, dataset=AUTO))
        config = apply_overrides(config, data_items)
        config = dataclasses.replace(config, data=dataclasses.replace(config.data, root=target.root))
    recordings = _recordings(target, config, settings.rate_hz)
    frames = _frames(recordings, config, settings, job.progress)
    density = _check_density(frames, settings, target)
    session = _Session(
        job, paths, model, config, settings, frames, density, source_checkpoint, target, device
    )
    with paths.lock:
        _check_out_folder(paths, job.resume)  # again: another process may have started meanwhile
        return session.run(started, budget_s)


@dataclass
class _Session:
    """One adaptation in its run folder, everything checked."""

    job: AdaptJob
    paths: RunDirectory
    model: torch.nn.Module
    config: ExperimentConfig
    settings: AdaptConfig
    frames: list[_Frame]
    density: float
    source_checkpoint: str
    target: AdaptTarget
    device: torch.device

    def _save(self, optimizer: torch.optim.Optimizer, step: int, metrics: dict | None = None) -> None:
        save_checkpoint(
            self.paths.last,
            config=to_dict(self.config),
            model=self.model,
            optimizer=optimizer,
            step=step,
            metrics=metrics,
        )

    def _start(self, optimizer: torch.optim.Optimizer) -> int:
        """Open the folder; on resume restore the optimiser and return the step reached, else write
        the config and adapt.yaml and return 0."""
        paths = self.paths
        paths.open()
        if self.job.resume:
            state = load_checkpoint(paths.last)
            load_model_weights(self.model, state, paths.last)
            if state.get("optimizer"):
                optimizer.load_state_dict(state["optimizer"])
            step = int(state.get("step", 0))
            paths.keep_records(lambda record: record.get("step", 0) <= step)  # later steps run again
            return step
        save_yaml(self.config, paths.config)
        document = {
            "source_checkpoint": str(self.source_checkpoint),
            "target": to_dict(self.target),
            "adapt": to_dict(self.settings),
        }
        atomic_write_text(paths.root / "adapt.yaml", dump_yaml(document))
        self._save(optimizer, 0)
        return 0

    def _relabel(self, step: int) -> None:
        self.model.eval()
        for frame in self.frames:
            frame.extra = self_training_labels(self.model, frame, self.config, self.settings, self.device)
        added = float(np.mean([f.extra.density for f in self.frames]))
        self.paths.log({"kind": "self_training", "step": step, "added_density": added})

    def _step(
        self, optimizer: torch.optim.Optimizer, rng: np.random.Generator, loss_config: LossConfig, step: int
    ):
        model, config, frames = self.model, self.config, self.frames
        model.train()
        _freeze_batchnorm(model)
        chosen = rng.choice(len(frames), size=min(self.settings.batch_size, len(frames)), replace=False)
        batch = _batch(
            [frames[i] for i in chosen],
            config.model.num_channels,
            config.data.pad_multiple or 1,
            self.device,
            guided=config.model.uses_hints,
            rng=rng,
        )
        loss, parts = proxy_loss(model(batch), batch, loss_config, config.model.max_disparity)
        value = float(loss.detach())
        if not math.isfinite(value):
            raise AdaptError(
                f"the adaptation loss is {value} at step {step + 1}: stopped; {self.paths.last} holds the last good state"
            )
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        return value, parts

    def run(self, started: float, budget_s: float) -> AdaptResult:
        paths, settings = self.paths, self.settings
        optimizer = torch.optim.Adam(self.model.parameters(), lr=settings.lr)
        step = self._start(optimizer)
        paths.log({"kind": "proxies", "step": step, "frames": len(self.frames), "density": self.density})
        eval_start = time.perf_counter()
        before = agreement(self.model, self.frames, self.config, self.device, settings.agreement_frames)
        eval_seconds = time.perf_counter() - eval_start
        paths.log({"kind": "before", "step": step, **before})
        loss_config = LossConfig(census_weight=settings.census_weight)
        rng = np.random.default_rng([settings.seed, step])
        rounds = settings.self_training_rounds
        train_end = started + budget_s - eval_seconds
        round_starts = [started + (train_end - started) * (k + 1) / (rounds + 1) for k in range(rounds)]
        # A budget of a minute or more makes at least the trial's steps: time them at the count the
        # machine's load suggests and at every core, and keep the faster (as train does).
        trial = plan_thread_trial(self.device, 0, 1, TRIAL_MIN_STEPS if budget_s >= 60 else 0)
        first_step = step
        with tqdm(
            desc="adapt", unit="step", disable=not self.job.progress, dynamic_ncols=True, initial=step
        ) as bar:
            step_seconds = 0.0
            while time.perf_counter() + step_seconds < train_end:
                step_start = time.perf_counter()
                if round_starts and time.perf_counter() >= round_starts[0]:
                    round_starts.pop(0)
                    self._relabel(step)
                if trial is not None:
                    trial.before_step(step - first_step)
                value, parts = self._step(optimizer, rng, loss_config, step)
                if trial is not None and trial.after_step(step - first_step) is not None:
                    paths.log({"kind": "threads", "step": step + 1, "threads": trial.choice})
                step += 1
                bar.update(1)
                bar.set_postfix(loss=f"{value:.3f}")
                paths.log(
                    {"kind": "train", "step": step, "loss": value, **{k: float(v) for k, v in parts.items()}}
                )
                if step % settings.checkpoint_every_steps == 0:
                    self._save(optimizer, step)
                step_seconds = time.perf_counter() - step_start
        after = agreement(self.model, self.frames, self.config, self.device, settings.agreement_frames)
        seconds = time.perf_counter() - started
        metrics = {
            "threads": torch.get_num_threads(),
            "steps_this_session": step - first_step,
            "proxy_density": self.density,
            "agreement_before": before,
            "agreement_after": after,
            "seconds": seconds,
        }
        self._save(optimizer, step, metrics)
        paths.log(
            {"kind": "after", "step": step, **after, "seconds": seconds, "threads": torch.get_num_threads()}
        )
        paths.close()
        return AdaptResult(paths.root, step, len(self.frames), self.density, before, after, seconds)

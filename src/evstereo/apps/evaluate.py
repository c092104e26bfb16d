"""``evaluate``: metrics of a checkpoint on a split, as JSON, markdown tables and Fig. 4-style panels.

The pictures are drawn by :mod:`evstereo.viz` and the tables written by :mod:`evstereo.apps.report`;
``report.html`` is ``report.md`` as one page (:mod:`evstereo.apps.html_report`), and the video of
:class:`EvaluationPictures` shows every frame's events, prediction, ground truth and error (:func:`evstereo.views.evaluation_view`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
from pathlib import Path

from evstereo.apps.html_report import write_html_report
from evstereo.apps.report import consistency_summary, disparity_summary, evaluation_markdown
from evstereo.config import ConfigError, apply_overrides, quoted
from evstereo.data import DsecStereo
from evstereo.data.config import DataConfig, data_relative
from evstereo.data.datasets import AUTO, resolve_benchmark
from evstereo.data.errors import DatasetError
from evstereo.errors import InvalidArgumentError
from evstereo.experiment.config import check_input_channels
from evstereo.experiment.device import DEFAULT_RUN, RunOptions
from evstereo.experiment.loading import load_trained_model
from evstereo.guidance import dataset_hint_source
from evstereo.io_utils import atomic_write_text, json_text
from evstereo.metrics.protocol import mvsec_frame, mvsec_markdown, mvsec_summary
from evstereo.output_folder import OutputFolder
from evstereo.training.evaluation import FramePrediction, evaluate_model
from evstereo.video import DEFAULT_CODEC, VideoFile, check_codec, check_fps, check_video_target
from evstereo.views import evaluation_view, frame_header
from evstereo.viz import frame_figure, newest_polarity_image

#: What ``evaluate --out`` writes into its folder (and ``force`` replaces).
EVALUATE_OUTPUTS = ("metrics.json", "report.md", "report.html", "figures/*.png")
#: The frame rate of ``evaluate --video`` unless given: DSEC's ground truth comes at 10 Hz.
EVALUATION_VIDEO_FPS = 10.0


@dataclasses.dataclass(frozen=True)
class EvaluationPictures:
    """The pictures ``evaluate`` draws: Fig. 4-style panels of the first ``figures`` frames (in
    ``out_dir/figures``), and a ``video`` (``.mp4``, outside the output folder) of every frame."""

    figures: int = 0
    video: str | os.PathLike | None = None
    video_codec: str = DEFAULT_CODEC
    video_fps: float = EVALUATION_VIDEO_FPS

    def check(self, out_dir: str | os.PathLike | None, replace: bool) -> None:
        """Refuse, before any work, what cannot be drawn or written (:mod:`evstereo.video`)."""
        check_counts(figures=(self.figures, 0))
        if self.video is None:
            return
        check_fps(self.video_fps)
        path = check_video_target(self.video, replace)
        if out_dir is not None and path.resolve().parent.is_relative_to(Path(out_dir).resolve()):
            raise InvalidArgumentError(
                f"--video {path}: put the video outside --out {out_dir} (the output folder is replaced whole)"
            )
        check_codec(self.video_codec, path.parent)


def check_counts(**values: tuple[int, int]) -> None:
    """Raise InvalidArgumentError naming the first ``name=(value, minimum)`` whose value is below its minimum."""
    for name, (value, minimum) in values.items():
        if value < minimum:
            raise InvalidArgumentError(f"{name.replace('_', '-')} must be >= {minimum}, got {value}")


@dataclasses.dataclass(frozen=True)
class EvaluationInputs:
    """What ``evaluate`` changes about the data: ``data_overrides`` (``key=value`` changes to the
    checkpoint's data config), ``cache_dir`` (another representation cache) and ``hints`` (a
    hint spec or folder for a hint-trained model)."""

    data_overrides: tuple[str, ...] = ()
    cache_dir: str | os.PathLike | None = None
    hints: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "data_overrides", tuple(self.data_overrides))
        check_data_overrides(self.data_overrides)


def check_data_overrides(overrides: tuple[str, ...]) -> None:
    """Refuse an override of anything but the data config (``model.*``, ``train.*``, ``seed``, ...):
    evaluate measures the checkpoint's model as it was trained.

    Raises:
        ConfigError: naming the override and what evaluate accepts.
    """
    data_keys = {field.name for field in dataclasses.fields(DataConfig)}
    for item in overrides:
        key = item.split("=", 1)[0].strip()
        if key.startswith("data.") or key.split(".", 1)[0] in data_keys:
            continue
        raise ConfigError(
            f"--set {quoted(item)}: evaluate changes only the checkpoint's data config (data.KEY=VALUE, "
            "e.g. data.representation.num_events=1000000); the model is the checkpoint's, as it was trained"
        )


def evaluate_checkpoint(
    checkpoint: str | os.PathLike,
    data_root: str | os.PathLike,
    split: str,
    out_dir: str | os.PathLike | None = None,
    pictures: EvaluationPictures = EvaluationPictures(),
    run: RunOptions = DEFAULT_RUN,
    inference: str | None = None,
    inputs: EvaluationInputs = EvaluationInputs(),
    force: bool = False,
) -> dict:
    """Evaluate ``checkpoint`` on ``split`` of ``data_root``; write results to ``out_dir`` if given.

    ``run``: device (``auto``: CUDA where available), precision (autocast), DataLoader workers and
    batch size (:class:`~evstereo.experiment.device.RunOptions`).

    ``inputs`` (:class:`EvaluationInputs`): ``data_overrides`` are ``key=value`` changes to the checkpoint's data config (a ``data.``
    prefix is accepted), such as ``representation.num_events=100000`` to evaluate on a sensor of
    another resolution; the representation must keep the network's number of channels.
    ``cache_dir`` replaces the representation cache of the training config.
    ``hints`` gives a hint-trained model hints (:func:`~evstereo.guidance.dataset_hint_source`:
    ``proxy``, ``gt:DENSITY[:NOISE]`` (a simulated LiDAR from the ground truth, labelled so) or
    a folder of hint files); ``none`` or None: no hints.
    The layout of ``data_root`` is detected from its files unless ``data_overrides`` name it
    (``dataset=mvsec``): the checkpoint's ``data.dataset`` described its training root, not this one.

    Writes ``metrics.json`` (per sequence, per city, All, night; pooled and per-image means; E_EAA
    PSNR/SSIM), ``report.md`` (Tables 1, 3 and 4 layouts, the figures), the same as one web page
    ``report.html`` and ``figures/*.png`` (the first ``pictures.figures`` frames); with
    ``pictures.video``, an ``.mp4`` of every frame (outside ``out_dir``; replaced only with ``force``). Returns the JSON content. Arguments and the output folder are checked
    before any work starts, and ``out_dir`` must be empty or absent unless ``force`` (which replaces
    those files only; see :class:`~evstereo.output_folder.OutputFolder`). NaN or infinite predictions
    count as errors (``non_finite``).
    """
    pictures.check(out_dir, force)
    figures, video = pictures.figures, pictures.video
    data_overrides, cache_dir, hints = inputs.data_overrides, inputs.cache_dir, inputs.hints
    if cache_dir is not None and not Path(cache_dir).is_dir():
        raise DatasetError(f"--cache-dir {cache_dir}: no such folder (make it with evstereo preprocess)")
    device, amp, num_workers = run.resolve()
    output = None if out_dir is None else OutputFolder(out_dir, EVALUATE_OUTPUTS, force, "evstereo evaluate")
    model, config, _ = load_trained_model(checkpoint, device, inference)
    data_config = dataclasses.replace(config.data, dataset=AUTO)
    data_config = apply_overrides(data_config, data_relative(data_overrides))
    data_config = dataclasses.replace(
        data_config,
        root=os.fspath(data_root),
        cache_dir=data_config.cache_dir if cache_dir is None else os.fspath(cache_dir),
    )
    check_input_channels(config.model, data_config.representation)
    benchmark = resolve_benchmark(data_config)
    dataset = DsecStereo.from_config(data_config, split, augment=False)
    if not dataset.has_ground_truth:
        raise DatasetError(f"split {split!r} of {data_root} has no ground truth to evaluate against")
    if hints not in (None, "none") and not config.model.uses_hints:
        raise InvalidArgumentError(
            f"--hints {hints}: {checkpoint} was built without hint support (trained without hints); "
            "evaluate it without --hints, or use a hint-trained model"
        )
    dataset.hint_source = dataset_hint_source(hints, dataset, int(config.model.max_disparity))
    hint_text = "none" if dataset.hint_source is None else dataset.hint_source.describe()
    focal_baselines = {s.name: s.focal_baseline for s in dataset.sequences} if benchmark.protocol else {}
    max_disparity = config.model.max_disparity
    with (
        output if output is not None else contextlib.nullcontext() as staging,
        VideoFile(video, pictures.video_fps, pictures.video_codec)
        if video is not None
        else contextlib.nullcontext() as movie,
    ):
        drawn, protocol_frames = [], []

        def draw(frame: FramePrediction) -> None:
            if benchmark.protocol == "mvsec":
                protocol_frames.append(
                    mvsec_frame(
                        frame.disparity,
                        frame.target,
                        frame.valid,
                        focal_baselines[frame.sequence],
                        frame.sequence,
                        frame.timestamp_us,
                    )
                )
            if staging is not None and len(drawn) < figures:
                name = f"{frame.sequence}_{frame.file_index:06d}.png"
                drawn.append(frame_figure(frame, staging / "figures" / name, max_disparity))
            if movie is not None:
                header = f"{frame.sequence}   " + frame_header(frame.file_index, frame.timestamp_us)
                polarity = newest_polarity_image(frame.left_mes)
                movie.write(
                    evaluation_view(
                        polarity[1] - polarity[0],
                        frame.disparity,
                        frame.target,
                        frame.valid,
                        max_disparity,
                        header=header,
                    )
                )

        result = evaluate_model(
            model, dataset, device, batch_size=run.batch_size, num_workers=num_workers, amp=amp, on_frame=draw
        )
        summary = disparity_summary(result.table, config.data.night_sequences)
        consistency = consistency_summary(result.consistency)
        content = {
            "checkpoint": str(checkpoint),
            "data": str(data_root),
            "dataset": benchmark.name,
            "split": split,
            "hints": hint_text,
            "hints_use_ground_truth": bool(hints and hints.startswith("gt:")),
            "frames": len(result.table.images),
            "disparity": summary,
            "eaa_consistency": consistency,
        }
        protocol_text = ""
        if benchmark.protocol == "mvsec":
            content["protocol"] = {"name": "mvsec", **mvsec_summary(protocol_frames)}
            protocol_text = "\n" + mvsec_markdown(content["protocol"])
        if staging is not None:
            atomic_write_text(staging / "metrics.json", json_text(content, indent=2))
            title = f"Evaluation of {Path(checkpoint).name} on {split} ({len(result.table.images)} frames)"
            if dataset.hint_source is not None:
                title += f", hints: {hint_text}"
            report = evaluation_markdown(result, summary, consistency, title) + protocol_text
            report += figures_markdown(drawn, staging)
            atomic_write_text(staging / "report.md", report)
            write_html_report(staging / "report.html", report, title)
    content["markdown"] = evaluation_markdown(result, summary, consistency, f"{split}") + protocol_text
    return content


def figures_markdown(figures: list[Path], folder: Path) -> str:
    """The report's section of the frames' figures (paths relative to ``folder``), or nothing."""
    if not figures:
        return ""
    lines = ["## Frames (paper Fig. 4 layout)", ""]
    lines += [f"![{path.stem}]({path.relative_to(folder).as_posix()})" for path in figures]
    return "\n".join(lines) + "\n"

"""What ``predict`` (and ``--follow``) shows besides its maps: a video and point clouds.

* ``video``: one picture per frame (:func:`~evstereo.views.prediction_view`: the left events, the
  disparity on the checkpoint's fixed scale and, with a calibration, the depth on a fixed range),
  the frame's timestamp written on it, into an ``.mp4`` (:class:`~evstereo.video.VideoFile`) that
  appears when the prediction is done, or not at all.
* ``pointcloud_every``: ``OUT/pointcloud/NNNNNN.ply`` for every N-th frame
  (:mod:`~evstereo.pointcloud`), in the rectified left camera's frame, metres, coloured by the
  disparity's colours or the event picture, within the depth range.

Every option is checked before any work (:meth:`ViewOptions.check`): a point cloud or a depth range
needs a calibration; a video needs an existing folder, no link at its path, a codec this OpenCV
encodes, and a path outside the output folder (which is replaced whole).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from evstereo.calibration import StereoCalibration
from evstereo.errors import InvalidArgumentError
from evstereo.limits import check_count
from evstereo.pointcloud import check_depth_range, disparity_points, write_ply
from evstereo.video import DEFAULT_CODEC, VideoFile, check_codec, check_fps, check_video_target
from evstereo.views import frame_header, polarity_rgb, prediction_view
from evstereo.viz import disparity_to_rgb

POINT_COLOURS = ("disparity", "events")
#: The far end of the default depth range: the depth of this disparity (px); farther points are
#: a pixel or two of disparity, where a small error is a large one in metres.
FAR_DISPARITY_PX = 4.0
#: The most frames between two point clouds ``--pointcloud-every`` may ask for.
MAX_POINTCLOUD_EVERY = 1_000_000


def default_depth_range(calibration: StereoCalibration, max_disparity: float) -> tuple[float, float]:
    """(near, far) metres: the depth of the largest disparity the model gives, and that of
    :data:`FAR_DISPARITY_PX`."""
    return calibration.focal_baseline / max_disparity, calibration.focal_baseline / FAR_DISPARITY_PX


@dataclass(frozen=True)
class ViewOptions:
    """The video and point clouds ``predict`` writes (none by default).

    Attributes:
        video: the ``.mp4`` to write, or None.
        video_codec: a key of :data:`~evstereo.video.VIDEO_CODECS`.
        video_fps: the video's frame rate; default: the prediction's rate (so it plays in real time).
        replace_video: replace an existing file at ``video``.
        pointcloud_every: write the point cloud of every N-th frame (1: each), or None.
        pointcloud_colour: ``"disparity"`` (its colour picture's colours) or ``"events"``.
        depth_range: (near, far) metres of the depth panel's scale and of the points kept;
            default :func:`default_depth_range`.
    """

    video: str | os.PathLike | None = None
    video_codec: str = DEFAULT_CODEC
    video_fps: float | None = None
    replace_video: bool = False
    pointcloud_every: int | None = None
    pointcloud_colour: str = "disparity"
    depth_range: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.video_fps is not None:
            check_fps(self.video_fps)
        if self.pointcloud_every is not None:
            check_count(self.pointcloud_every, "--pointcloud-every", MAX_POINTCLOUD_EVERY)
        if self.pointcloud_colour not in POINT_COLOURS:
            raise InvalidArgumentError(
                f"--pointcloud-colour must be one of {', '.join(POINT_COLOURS)}, got {self.pointcloud_colour!r}"
            )
        if self.depth_range is not None:
            object.__setattr__(self, "depth_range", check_depth_range(self.depth_range))

    def check(self, calibration: str | os.PathLike | None, out_dir: str | os.PathLike) -> None:
        """Refuse, before any work, what cannot be written (see the module doc)."""
        if calibration is None:
            for option, given in (
                ("--pointcloud", self.pointcloud_every is not None),
                ("--depth-range", self.depth_range is not None),
            ):
                if given:
                    raise InvalidArgumentError(
                        f"{option} needs --calibration (a DSEC cam_to_cam.yaml): metres come from its "
                        "disparity-to-depth matrix"
                    )
        if self.video is None:
            return
        video = check_video_target(self.video, self.replace_video)
        if video.resolve().parent.is_relative_to(Path(out_dir).resolve()):
            raise InvalidArgumentError(
                f"--video {video}: put the video outside --out {out_dir} (the output folder is replaced whole)"
            )
        check_codec(self.video_codec, video.parent)


class FrameViews:
    """Writes the views of each predicted frame; a context manager around the video file.

    Args:
        options: what to write.
        calibration: the predictor's calibration (None: no depth panel, no point clouds).
        max_disparity: the top of the disparity scale.
        rate_hz: the prediction's rate: the video's frame rate unless ``options.video_fps``.
    """

    def __init__(
        self,
        options: ViewOptions,
        calibration: StereoCalibration | None,
        max_disparity: float,
        rate_hz: float | None,
    ):
        self.options = options
        self.calibration = calibration
        self.max_disparity = float(max_disparity)
        self.depth_range = options.depth_range
        if calibration is not None and self.depth_range is None:
            self.depth_range = default_depth_range(calibration, self.max_disparity)
        fps = options.video_fps or rate_hz or 10.0
        self.video = None if options.video is None else VideoFile(options.video, fps, options.video_codec)
        self.first_us: int | None = None

    def __enter__(self) -> FrameViews:
        if self.video is not None:
            self.video.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        if self.video is not None:
            self.video.__exit__(*exc)

    def add(
        self,
        folder: Path,
        index: int,
        timestamp_us: int,
        disparity: np.ndarray,
        depth: np.ndarray | None,
        polarity: np.ndarray | None,
    ) -> None:
        """The views of frame ``index``: its video picture, and its point cloud into
        ``folder/pointcloud/`` when due.

        Args:
            disparity: (H, W) px; depth: (H, W) m or None; polarity: (H, W) newest event polarity or None.
        """
        if self.first_us is None:
            self.first_us = timestamp_us
        if self.video is not None:
            header = frame_header(index, timestamp_us, self.first_us)
            self.video.write(
                prediction_view(polarity, disparity, self.max_disparity, depth, self.depth_range, header)
            )
        every = self.options.pointcloud_every
        if every is not None and self.calibration is not None and index % every == 0:
            points, pixels = disparity_points(disparity, self.calibration.Q, self.depth_range)
            if self.options.pointcloud_colour == "events" and polarity is not None:
                picture = polarity_rgb(polarity)
            else:
                picture = disparity_to_rgb(disparity, self.max_disparity)
            comments = (
                f"evstereo predict frame {index} at {timestamp_us} us",
                "metres; rectified left camera: x right, y down, z forward",
                f"calibration {Path(self.calibration.source).name or 'given'}",
            )
            write_ply(
                folder / "pointcloud" / f"{index:06d}.ply", points, picture.reshape(-1, 3)[pixels], comments
            )

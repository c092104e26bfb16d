"""Video files of pictures (``predict --video``, ``evaluate --video``), through OpenCV's FFmpeg writer.

Codecs (:data:`VIDEO_CODECS`), all in an ``.mp4`` file:

* ``mp4v`` (default): MPEG-4 Part 2. The FFmpeg inside the ``opencv-python-headless`` wheels
  encodes it at about 15 ms per 2,000 x 500 frame; VLC, mpv, ffplay, QuickTime and the Windows
  player play it; web browsers do not.
* ``vp09``: VP9. Browsers play it too, but it takes about a second per frame to encode.
* ``avc1``: H.264, the most widely played. The PyPI OpenCV wheels carry no H.264 encoder (their
  FFmpeg is built without libx264 or OpenH264), so it works only with an OpenCV built with one;
  elsewhere it is refused before any work, naming the codec.

imageio's FFmpeg wheel would add H.264, but it is another dependency of about 30 MB; OpenCV is one
already. A video appears complete under its name or not at all: it is written to a temporary file
beside it and renamed at the end (:func:`~evstereo.io_utils.atomic_output`); a link at its path is
refused, its folder must exist, and an existing file is replaced only when asked.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from evstereo.errors import EvstereoError
from evstereo.io_utils import atomic_output, check_output_path, refuse_non_regular

#: The codecs ``--video-codec`` offers, and what each is.
VIDEO_CODECS = {
    "mp4v": "MPEG-4 Part 2",
    "vp09": "VP9",
    "avc1": "H.264",
}
DEFAULT_CODEC = "mp4v"
VIDEO_SUFFIX = ".mp4"
#: The frame rates a video may have (frames per second).
MAX_VIDEO_FPS = 240.0


class VideoError(EvstereoError, ValueError):
    """A video that cannot be written: a bad path, a missing codec, a frame of another size."""


def check_video_target(path: str | os.PathLike, replace: bool = False, option: str = "--video") -> Path:
    """``path`` if a video may be written there, before any work.

    Raises:
        VideoError: not ``.mp4``, its folder does not exist, or it exists and ``replace`` is false.
        NotARegularFileError: ``path`` is a link (or a FIFO, a device): never written through.
    """
    path = Path(path)
    if path.suffix.lower() != VIDEO_SUFFIX:
        raise VideoError(f"{option} {path}: the video must be an {VIDEO_SUFFIX} file")
    refuse_non_regular(path)
    if not path.parent.is_dir():
        raise VideoError(f"{option} {path}: the folder {path.parent} does not exist")
    if path.exists() and not replace:
        raise VideoError(f"{option} {path}: the file exists (--force replaces it)")
    return check_output_path(path, "file")


def check_fps(fps: float, option: str = "--video-fps") -> float:
    """``fps`` if it is a frame rate a video can have (0 < fps <= :data:`MAX_VIDEO_FPS`)."""
    if not (math.isfinite(fps) and 0 < fps <= MAX_VIDEO_FPS):
        raise VideoError(f"{option} must be a frame rate above 0 and at most {MAX_VIDEO_FPS:g}, got {fps:g}")
    return float(fps)


@contextlib.contextmanager
def _native_stderr_discarded() -> Iterator[None]:
    """File descriptor 2 sent to /dev/null: FFmpeg prints its own lines when an encoder is missing,
    and the caller reports the failure in one line of its own."""
    sys.stderr.flush()
    saved = os.dup(2)
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)


def check_codec(codec: str, folder: str | os.PathLike, option: str = "--video-codec") -> str:
    """``codec`` if OpenCV here can encode it: a writer is opened on a small temporary file in
    ``folder``, which is removed.

    Raises:
        VideoError: an unknown codec, or one this OpenCV build cannot encode.
    """
    if codec not in VIDEO_CODECS:
        raise VideoError(f"{option} {codec!r}: choose one of {', '.join(VIDEO_CODECS)}")
    fd, name = tempfile.mkstemp(prefix=".evstereo-codec-check.", suffix=VIDEO_SUFFIX, dir=folder)
    os.close(fd)
    try:
        with _native_stderr_discarded():
            writer = cv2.VideoWriter(name, cv2.VideoWriter_fourcc(*codec), 10.0, (64, 48))
            opened = writer.isOpened()
            writer.release()
    finally:
        Path(name).unlink(missing_ok=True)
    if not opened:
        raise VideoError(
            f"{option} {codec}: this OpenCV ({cv2.__version__}) cannot encode {VIDEO_CODECS[codec]}; "
            f"use {DEFAULT_CODEC} ({VIDEO_CODECS[DEFAULT_CODEC]})"
        )
    return codec


class VideoFile:
    """A video being written; use as a context manager::

        with VideoFile("depth.mp4", 10.0) as video:
            for rgb in pictures:
                video.write(rgb)      # uint8 RGB (H, W, 3), every frame of one size
        # here depth.mp4 is complete; after an exception, no file is left behind

    The size is that of the first frame (odd sides are padded by a black row or column: encoders
    want even sizes).

    Raises:
        VideoError: a frame of another size than the first, a writer that fails to open, or no frame.
    """

    def __init__(self, path: str | os.PathLike, fps: float, codec: str = DEFAULT_CODEC):
        self.path = Path(path)
        self.fps = check_fps(fps)
        self.codec = codec
        self.frames = 0
        self._writer: cv2.VideoWriter | None = None
        self._size: tuple[int, int] | None = None
        self._output = None
        self._temporary: Path | None = None

    def __enter__(self) -> VideoFile:
        self._output = atomic_output(self.path)
        self._temporary = self._output.__enter__()
        return self

    def write(self, rgb: np.ndarray) -> None:
        """Append one frame, uint8 RGB (H, W, 3)."""
        rgb = np.asarray(rgb)
        if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise VideoError(f"{self.path}: a frame must be uint8 RGB (H, W, 3), got {rgb.dtype} {rgb.shape}")
        height, width = rgb.shape[0] + rgb.shape[0] % 2, rgb.shape[1] + rgb.shape[1] % 2
        if self._writer is None:
            self._size = (height, width)
            fourcc = cv2.VideoWriter_fourcc(*self.codec)
            self._writer = cv2.VideoWriter(str(self._temporary), fourcc, self.fps, (width, height))
            if not self._writer.isOpened():
                raise VideoError(
                    f"{self.path}: OpenCV could not open a {self.codec} writer of {width}x{height}"
                )
        elif (height, width) != self._size:
            raise VideoError(
                f"{self.path}: frame {self.frames} is {rgb.shape[1]}x{rgb.shape[0]}, the first was "
                f"{self._size[1]}x{self._size[0]}"
            )
        padded = np.zeros((height, width, 3), np.uint8)
        padded[: rgb.shape[0], : rgb.shape[1]] = rgb
        self._writer.write(cv2.cvtColor(padded, cv2.COLOR_RGB2BGR))
        self.frames += 1

    def __exit__(self, exc_type, exc, traceback) -> None:
        if self._writer is not None:
            self._writer.release()
        if exc_type is None and self.frames == 0:
            empty = VideoError(f"{self.path}: no frame to write")
            self._output.__exit__(VideoError, empty, None)  # removes the temporary file
            raise empty
        self._output.__exit__(exc_type, exc, traceback)

"""Which files of an output folder ``predict`` wrote, judged by what they hold, not by their names.

``predict --force`` replaces the frames an earlier ``predict`` wrote into its folder. A file under
one of their names (``disparity/000005.png``) is taken for one of them only if its first bytes say
so: a 16-bit greyscale PNG in ``disparity/``, an 8-bit colour PNG in ``color/``, every picture of
one size, a 2-D float32 ``.npy`` of that size in ``depth/``, a PLY file in ``pointcloud/``, the
header line in ``timestamps.csv``. Anything else (a user's 5-byte note named ``000005.png``) is not
the command's, and :class:`~evstereo.output_folder.OutputFolder` refuses to go on rather than
delete or replace it. At most 128 bytes of each file are read.
"""

from __future__ import annotations

import ast
import os
import struct
from collections import Counter
from pathlib import Path

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
NPY_MAGIC = b"\x93NUMPY"
#: (bit depth, colour type) of the PNGs ``predict`` writes in each folder.
PNG_KINDS = {"disparity": ((16, 0), "a 16-bit greyscale PNG"), "color": ((8, 2), "an 8-bit colour PNG")}
HEAD_BYTES = 128


def _head(path: Path) -> bytes:
    """The first bytes of a regular file, never through a link and never blocking."""
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    try:
        return os.read(fd, HEAD_BYTES)
    finally:
        os.close(fd)


def _png_size(head: bytes) -> tuple[tuple[int, int], tuple[int, int]] | None:
    """((height, width), (bit depth, colour type)) from a PNG's IHDR chunk, or None."""
    if len(head) < 26 or not head.startswith(PNG_SIGNATURE) or head[12:16] != b"IHDR":
        return None
    width, height, depth, colour = struct.unpack(">IIBB", head[16:26])
    return (height, width), (depth, colour)


def _npy_shape(head: bytes) -> tuple[str, tuple] | None:
    """(dtype descr, shape) from a version 1 or 2 ``.npy`` header, or None."""
    if not head.startswith(NPY_MAGIC) or len(head) < 10:
        return None
    start, length = (10, struct.unpack("<H", head[8:10])[0]) if head[6] == 1 else (12, None)
    if length is None:
        length = struct.unpack("<I", head[8:12])[0]
    try:
        header = ast.literal_eval(head[start : start + length].decode("latin1"))
        return str(header["descr"]), tuple(header["shape"])
    except (ValueError, SyntaxError, KeyError, TypeError, UnicodeDecodeError, MemoryError):
        return None


def foreign_predict_files(paths: list[Path]) -> dict[Path, str]:
    """The files among ``paths`` (under ``predict``'s names in one output folder) that ``predict``
    did not write, each with why; a file that cannot be read counts as not its own."""
    foreign: dict[Path, str] = {}
    sizes: dict[Path, tuple[int, int]] = {}
    for path in paths:
        try:
            head = _head(path)
        except OSError as exc:
            foreign[path] = f"cannot be read: {exc.strerror or exc}"
            continue
        kind = path.parent.name
        if path.suffix == ".png" and kind in PNG_KINDS:
            expected, words = PNG_KINDS[kind]
            found = _png_size(head)
            if found is None or found[1] != expected:
                foreign[path] = f"not {words}"
            else:
                sizes[path] = found[0]
        elif path.suffix == ".npy":
            found = _npy_shape(head)
            if found is None or found[0] != "<f4" or len(found[1]) != 2:
                foreign[path] = "not a 2-D float32 .npy array"
            else:
                sizes[path] = found[1]
        elif path.suffix == ".ply" and not head.startswith(b"ply\n"):
            foreign[path] = "not a PLY point cloud"
        elif path.name == "timestamps.csv" and not head.startswith(b"# index, timestamp_us"):
            foreign[path] = "not a timestamps table of predict's (# index, timestamp_us)"
    if sizes:
        common, _ = Counter(sizes.values()).most_common(1)[0]
        for path, size in sizes.items():
            if size != common:
                foreign[path] = f"a {size[0]}x{size[1]} frame, where the others are {common[0]}x{common[1]}"
    return foreign

"""Fast event rectification for the data pipeline: a lookup table per camera.

:func:`evstereo.events.rectify_events` gathers two float32 coordinates per event, rounds them and
tests them against the image; for the millions of events of every sample that costs more than the
representation itself. Here the rounding and the test are done once per camera, for each raw
pixel, into a table of rectified (column, row) as uint16 (column 65535 where the pixel lands
outside the image); rectifying is then one gather per event, compiled with numba. The result is
identical to :func:`~evstereo.events.rectify_events` (tested), and a camera whose map is the
identity (the synthetic trees) is not rectified at all.

A map is checked when its table is built: at least :data:`MIN_INSIDE_FRACTION` of the raw pixels
must land inside the rectified image (a map of NaN, one scaled by 1e6, or one of another camera,
sends nearly all outside and would give empty frames). A pixel whose entry is NaN lands outside; a
map read from a file must be finite throughout (:func:`~evstereo.events.load_rectify_map`).
"""

from __future__ import annotations

import numba
import numpy as np

from evstereo.events import Events, EventsError

OUTSIDE_COLUMN = np.iinfo(np.uint16).max
#: The least fraction of raw pixels a rectify map must send inside the rectified image.
MIN_INSIDE_FRACTION = 0.5


class RectifyLookup:
    """The rectification of one camera as a lookup table.

    Args:
        rectify_map: float32 (H, W, 2), ``map[y, x] = (x_rect, y_rect)`` (DSEC ``rectify_map.h5``).
        height, width: size of the rectified image (default: the map's).
        name: what errors call the map (its file, or where it came from).

    Raises:
        EventsError: naming the map: most pixels sent outside the image.

    Attributes:
        table: uint16 (H * W, 2), indexed by raw ``y * W + x``: the rectified (column, row), or
            column :data:`OUTSIDE_COLUMN` where the pixel lands outside the image.
        is_identity: True when every raw pixel stays where it is (then :meth:`apply` is a no-op).
    """

    def __init__(
        self,
        rectify_map: np.ndarray,
        height: int | None = None,
        width: int | None = None,
        name: str = "rectify map",
    ):
        if rectify_map.ndim != 3 or rectify_map.shape[2] != 2:
            raise EventsError(f"{name}: has shape {rectify_map.shape}, expected (H, W, 2)")
        raw_height, raw_width = rectify_map.shape[:2]
        self.raw_height, self.raw_width = int(raw_height), int(raw_width)
        self.height = self.raw_height if height is None else int(height)
        self.width = self.raw_width if width is None else int(width)
        if self.width >= OUTSIDE_COLUMN or self.height > OUTSIDE_COLUMN:
            raise EventsError(
                f"rectified image {self.height}x{self.width} is too large for uint16 coordinates"
            )
        # Same rounding and bounds as evstereo.events.rectify_events, done once per pixel.
        x = np.rint(rectify_map[..., 0])
        y = np.rint(rectify_map[..., 1])
        inside = (x >= 0) & (y >= 0) & (x < self.width) & (y < self.height)
        if inside.mean() < MIN_INSIDE_FRACTION:
            raise EventsError(
                f"{name}: sends {100 * (1 - inside.mean()):.1f} % of the {raw_height}x{raw_width} raw pixels "
                f"outside the {self.height}x{self.width} rectified image; not a rectify map of this camera"
            )
        columns = np.where(inside, x, OUTSIDE_COLUMN).astype(np.uint16)
        rows = np.where(inside, y, 0).astype(np.uint16)
        self.table = np.stack([columns.ravel(), rows.ravel()], axis=1)
        grid_rows, grid_columns = np.mgrid[0 : self.raw_height, 0 : self.raw_width]
        same_size = (self.height, self.width) == (self.raw_height, self.raw_width)
        self.is_identity = same_size and bool(
            np.array_equal(columns, grid_columns) and np.array_equal(rows, grid_rows)
        )

    def apply(self, events: Events) -> Events:
        """Rectified events, in order; ``dropped_outside`` counts those that land outside the image."""
        if (events.height, events.width) != (self.raw_height, self.raw_width):
            raise EventsError(
                f"rectify map is {self.raw_height}x{self.raw_width} but the events come from a "
                f"{events.height}x{events.width} sensor"
            )
        if self.is_identity:
            return events
        x, y, t, p, kept = _rectify(events.x, events.y, events.t, events.p, self.table, self.raw_width)
        return Events.unchecked(
            x[:kept],
            y[:kept],
            t[:kept],
            p[:kept],
            self.height,
            self.width,
            dropped_outside=len(events) - kept,
        )


@numba.njit(cache=True, nogil=True)
def _rectify(x, y, t, p, table, raw_width):
    n = x.shape[0]
    out_x = np.empty(n, np.uint16)
    out_y = np.empty(n, np.uint16)
    out_t = np.empty(n, np.int64)
    out_p = np.empty(n, np.uint8)
    kept = 0
    for i in range(n):
        pixel = np.int64(y[i]) * raw_width + np.int64(x[i])
        column = table[pixel, 0]
        if column == 65535:  # OUTSIDE_COLUMN
            continue
        out_x[kept] = column
        out_y[kept] = table[pixel, 1]
        out_t[kept] = t[i]
        out_p[kept] = p[i]
        kept += 1
    return out_x, out_y, out_t, out_p, kept

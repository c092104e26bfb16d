"""The one event container of the package.

Polarity convention, stated once for the whole package: ``p`` is ``uint8`` with 1 = ON (log intensity
went up) and 0 = OFF, exactly as DSEC and Prophesee store it. Representations map it to +1 / -1.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass

import numpy as np

from evstereo.errors import EvstereoError, InvalidArgumentError

COORD_DTYPE = np.uint16
TIME_DTYPE = np.int64
POLARITY_DTYPE = np.uint8
#: What :meth:`Events.from_arrays` may do with events beyond the sensor.
ON_OUTSIDE = ("raise", "drop", "drop_quietly")


class EventsError(EvstereoError, ValueError):
    """Invalid event arrays: unequal lengths, unsorted time, bad coordinates or polarities."""


@dataclass(frozen=True, eq=False)
class Events:
    """Four equal-length arrays of events from one sensor of ``height`` x ``width`` pixels.

    Attributes:
        x, y: ``uint16`` (N,) pixel column and row, ``0 <= x < width``, ``0 <= y < height``.
        t: ``int64`` (N,) timestamps in microseconds, non-decreasing.
        p: ``uint8`` (N,) polarity, 1 = ON, 0 = OFF.
        height, width: sensor size in pixels.
        dropped_outside: how many events were removed because they fell outside the sensor
            (only non-zero when built with ``on_outside="drop"``).

    Build with :meth:`from_arrays`, which converts and validates, or with :meth:`unchecked` from
    arrays known to be valid. No function of the package modifies the arrays of an :class:`Events`
    in place; slicing methods return views.
    """

    x: np.ndarray
    y: np.ndarray
    t: np.ndarray
    p: np.ndarray
    height: int
    width: int
    dropped_outside: int = 0

    @classmethod
    def from_arrays(
        cls,
        x,
        y,
        t,
        p,
        height: int,
        width: int,
        *,
        on_outside: str = "raise",
        source: str = "events",
    ) -> Events:
        """Validate and convert arrays into an :class:`Events`.

        Args:
            x, y, t, p: array-likes of equal length N. ``x, y`` must hold integers; ``t`` integer
                microseconds, sorted; ``p`` in {0, 1} or {-1, +1} (then -1 is stored as 0).
            height, width: sensor size.
            on_outside: what to do with coordinates beyond the sensor: ``"raise"``, ``"drop"``
                (count them in ``dropped_outside`` and warn), or ``"drop_quietly"`` (count them only:
                for a reader that warned once already). A negative coordinate is always refused:
                no sensor has one.
            source: named in error messages (a file name, say).

        Raises:
            EventsError: naming ``source``, the field and the first offending index.
        """
        if on_outside not in ON_OUTSIDE:
            raise InvalidArgumentError(f"on_outside must be one of {ON_OUTSIDE}, got {on_outside!r}")
        if height <= 0 or width <= 0:
            raise EventsError(f"{source}: sensor size must be positive, got {height}x{width}")
        arrays = {name: np.asarray(a) for name, a in zip("xytp", (x, y, t, p))}
        for name, a in arrays.items():
            if a.ndim != 1:
                raise EventsError(f"{source}: field {name!r} must be 1-D, got shape {a.shape}")
        lengths = {name: len(a) for name, a in arrays.items()}
        if len(set(lengths.values())) != 1:
            raise EventsError(f"{source}: fields have unequal lengths {lengths}")
        for name in "xyt":
            if arrays[name].dtype.kind not in "iu":
                raise EventsError(
                    f"{source}: field {name!r} must hold integers, got dtype {arrays[name].dtype}"
                )
        t_raw = arrays["t"]
        if t_raw.dtype == np.uint64 and len(t_raw) and int(t_raw.max()) > np.iinfo(np.int64).max:
            i = int(np.argmax(t_raw > np.iinfo(np.int64).max))
            raise EventsError(
                f"{source}: t[{i}] = {int(t_raw[i])} us does not fit a signed 64-bit time (at most 2**63 - 1)"
            )
        t_arr = _as_dtype(t_raw, TIME_DTYPE)
        _check_sorted(t_arr, source)
        p_arr = _polarity_to_uint8(arrays["p"], source)

        x_raw, y_raw = arrays["x"], arrays["y"]
        _check_not_negative(x_raw, y_raw, source)
        outside = _outside_mask(x_raw, y_raw, height, width)
        dropped = 0
        if outside is not None:
            first = int(np.flatnonzero(outside)[0])
            count = int(outside.sum())
            if on_outside == "raise":
                raise EventsError(
                    f"{source}: {count} events lie outside the {height}x{width} sensor; first at index "
                    f"{first} (x={int(x_raw[first])}, y={int(y_raw[first])})"
                )
            keep = ~outside
            x_raw, y_raw, t_arr, p_arr = x_raw[keep], y_raw[keep], t_arr[keep], p_arr[keep]
            dropped = count
            if on_outside == "drop":
                warnings.warn(
                    f"{source}: dropped {count} events outside the {height}x{width} sensor",
                    stacklevel=2,
                )
        return cls.unchecked(
            _as_dtype(x_raw, COORD_DTYPE),
            _as_dtype(y_raw, COORD_DTYPE),
            t_arr,
            p_arr,
            height,
            width,
            dropped,
        )

    @classmethod
    def unchecked(
        cls,
        x: np.ndarray,
        y: np.ndarray,
        t: np.ndarray,
        p: np.ndarray,
        height: int,
        width: int,
        dropped_outside: int = 0,
    ) -> Events:
        """Build from arrays that already hold valid events, without checking or copying them.

        For code that produces events itself (readers, rectification, simulators) and so knows
        them valid; anything else should use :meth:`from_arrays`.

        Args:
            x, y: ``uint16`` (N,) inside the ``height`` x ``width`` sensor.
            t: ``int64`` (N,) non-decreasing microseconds.
            p: ``uint8`` (N,) in {0, 1}.
            height, width: sensor size.
            dropped_outside: how many events the producer removed for lying outside the sensor.

        Nothing is verified: arrays of other dtypes, unequal lengths or unsorted times give an
        :class:`Events` that breaks the container's contract.

        >>> import numpy as np
        >>> xy = np.array([3, 1], np.uint16)
        >>> Events.unchecked(xy, xy, np.array([10, 20], np.int64), np.array([1, 0], np.uint8), 4, 5)
        Events(n=2, sensor=4x5, t=[10, 20] us)
        """
        return cls(x, y, t, p, int(height), int(width), int(dropped_outside))

    @classmethod
    def empty(cls, height: int, width: int) -> Events:
        """No events on a ``height`` x ``width`` sensor."""
        return cls.unchecked(
            np.empty(0, COORD_DTYPE),
            np.empty(0, COORD_DTYPE),
            np.empty(0, TIME_DTYPE),
            np.empty(0, POLARITY_DTYPE),
            height,
            width,
        )

    def __len__(self) -> int:
        return len(self.t)

    def __repr__(self) -> str:
        span = f", t=[{self.t[0]}, {self.t[-1]}] us" if len(self) else ""
        return f"Events(n={len(self)}, sensor={self.height}x{self.width}{span})"

    @property
    def duration_us(self) -> int:
        """Time from the first to the last event (0 for fewer than two events)."""
        return int(self.t[-1] - self.t[0]) if len(self) > 1 else 0

    def __getitem__(self, index: slice) -> Events:
        """A contiguous slice of events (views, no copy)."""
        if not isinstance(index, slice) or index.step not in (None, 1):
            raise TypeError("Events can only be sliced contiguously, e.g. events[a:b]")
        return Events.unchecked(
            self.x[index], self.y[index], self.t[index], self.p[index], self.height, self.width
        )

    def time_window(self, t0: int, t1: int) -> Events:
        """Events with ``t0 <= t < t1`` (views, no copy)."""
        a, b = np.searchsorted(self.t, [t0, t1], side="left")
        return self[int(a) : int(b)]

    def newest(self, count: int, before: int | None = None) -> Events:
        """The newest ``count`` events with ``t < before`` (all events when ``before`` is None)."""
        if count < 0:
            raise InvalidArgumentError(f"count must be >= 0, got {count}")
        end = len(self) if before is None else int(np.searchsorted(self.t, before, side="left"))
        return self[max(0, end - count) : end]

    def shifted(self, dt_us: int) -> Events:
        """The same events with ``dt_us`` added to every timestamp."""
        return Events.unchecked(self.x, self.y, self.t + np.int64(dt_us), self.p, self.height, self.width)

    def masked(self, keep: np.ndarray) -> Events:
        """The events where the boolean array ``keep`` (N,) is true (a copy)."""
        return Events.unchecked(
            self.x[keep], self.y[keep], self.t[keep], self.p[keep], self.height, self.width
        )

    def equals(self, other: Events) -> bool:
        """True when both hold the same events on the same sensor size."""
        return (
            (self.height, self.width) == (other.height, other.width)
            and len(self) == len(other)
            and all(np.array_equal(getattr(self, f), getattr(other, f)) for f in "xytp")
        )


def concatenate(parts: list[Events]) -> Events:
    """Join event sets of one sensor, in order; the result must be time-sorted."""
    if not parts:
        raise ValueError("concatenate needs at least one Events")
    height, width = parts[0].height, parts[0].width
    if any((e.height, e.width) != (height, width) for e in parts):
        raise EventsError("concatenate: parts come from sensors of different sizes")
    joined = [np.concatenate([getattr(e, f) for e in parts]) for f in "xytp"]
    _check_sorted(joined[2], "concatenate")
    return Events.unchecked(*joined, height, width)


def _as_dtype(a: np.ndarray, dtype) -> np.ndarray:
    return a if a.dtype == dtype else a.astype(dtype)


def _check_sorted(t: np.ndarray, source: str) -> None:
    if len(t) > 1:
        bad = t[1:] < t[:-1]
        if bad.any():
            i = int(np.argmax(bad)) + 1
            raise EventsError(
                f"{source}: timestamps are not sorted: t[{i}]={int(t[i])} < t[{i - 1}]={int(t[i - 1])}"
            )


def _polarity_to_uint8(p: np.ndarray, source: str) -> np.ndarray:
    if p.dtype == np.bool_:
        return p.astype(POLARITY_DTYPE)
    if p.dtype.kind not in "iu":
        raise EventsError(f"{source}: field 'p' must hold integers, got dtype {p.dtype}")
    if len(p) == 0:
        return p.astype(POLARITY_DTYPE)
    lo, hi = int(p.min()), int(p.max())
    if lo >= 0 and hi <= 1:
        return _as_dtype(p, POLARITY_DTYPE)
    if set(np.unique(p).tolist()) <= {-1, 1}:
        return (p > 0).astype(POLARITY_DTYPE)
    bad = int(np.flatnonzero(~np.isin(p, (0, 1)))[0])
    raise EventsError(f"{source}: polarity must be 0/1 or -1/+1; p[{bad}]={int(p[bad])}")


def _check_not_negative(x: np.ndarray, y: np.ndarray, source: str) -> None:
    for name, values in (("x", x), ("y", y)):
        if values.dtype.kind == "i" and len(values) and int(values.min()) < 0:
            first = int(np.argmax(values < 0))
            raise EventsError(
                f"{source}: field {name!r} holds {int(values[first])} at index {first}; a pixel "
                "coordinate is never negative"
            )


def _outside_mask(x: np.ndarray, y: np.ndarray, height: int, width: int) -> np.ndarray | None:
    """Boolean mask of events outside the sensor, or None when all are inside (the fast path)."""
    if len(x) == 0:
        return None
    if int(x.min()) >= 0 and int(y.min()) >= 0 and int(x.max()) < width and int(y.max()) < height:
        return None
    return (x < 0) | (y < 0) | (x >= width) | (y >= height)


def check_own_sensor_size(
    path: str | os.PathLike, own: tuple[int, int], asked: tuple[int, int], where: str
) -> None:
    """Refuse a sensor size asked for (``--sensor-size``, or the rectify maps') that is not the one
    the file declares: its events would be cut to, or scattered in, a sensor of another size."""
    if tuple(own) != tuple(asked):
        raise EventsError(
            f"{path}: the file says its sensor is {own[0]}x{own[1]} ({where}), but {asked[0]}x{asked[1]} "
            "was asked for (sensor_size / --sensor-size, or the rectify maps' size): give the file's own size, or none"
        )

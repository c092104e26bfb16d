"""Event representations: pure functions from :class:`Events` to float32 images.

* :func:`mixed_density_stack` - the MES of the paper (Eq. 2, Concentration Net): channel ``l`` holds,
  per pixel, the polarity (+1 / -1) of the most recent event among the newest ``N_e / 2**l`` events.
* :func:`motion_confidence` - ``exp(-(t_max - t_last(x, y)) / tau)`` where a pixel had an event,
  0 elsewhere: 1 at the newest event, decaying with age (the paper prints the sign the other way).
* :func:`event_count_images` - per-polarity event counts, for pictures and classical baselines.

All three read the per-pixel index of the newest event, found in one pass over the events: the
newest event of a pixel inside any newer slice of the window is either its overall newest event or
there is none, so the L channels of the MES follow from that one index. Two backends compute it:
``"numba"`` (compiled, the default) and ``"numpy"`` (vectorised, the reference); they are tested equal.
"""

from __future__ import annotations

import warnings

import numba
import numpy as np

from evstereo.errors import InvalidArgumentError
from evstereo.events.container import Events

BACKENDS = ("numba", "numpy")


def mixed_density_stack(
    events: Events,
    height: int,
    width: int,
    num_channels: int = 10,
    num_events: int | None = None,
    backend: str = "numba",
) -> np.ndarray:
    """Mixed-density event stack.

    Args:
        events: the window; only its newest ``num_events`` events are used.
        height, width: output size; events outside it are dropped (with a warning).
        num_channels: L.
        num_events: N_e; default ``len(events)``. Channel ``l`` covers the newest
            ``min(len(events), N_e >> l)`` events.
        backend: ``"numba"`` or ``"numpy"``.

    Returns:
        float32 (L, H, W) with values in {-1, 0, +1}; all zero for an empty window.
    """
    mes, _ = mes_and_motion(events, height, width, num_channels, num_events, None, backend)
    return mes


def motion_confidence(
    events: Events, height: int, width: int, tau_us: float, backend: str = "numba"
) -> np.ndarray:
    """Motion confidence map ``exp(-(t_max - t_last(x, y)) / tau_us)``, 0 where no event.

    Args:
        events: the window; ``t_max`` is its newest timestamp.
        height, width: output size; events outside it are dropped (with a warning).
        tau_us: decay constant in microseconds (> 0).

    Returns:
        float32 (1, H, W) in [0, 1]; exactly 1 at pixels whose newest event is the newest of all.
    """
    _, motion = mes_and_motion(events, height, width, 1, None, tau_us, backend)
    return motion


def mes_and_motion(
    events: Events,
    height: int,
    width: int,
    num_channels: int,
    num_events: int | None,
    tau_us: float | None,
    backend: str = "numba",
) -> tuple[np.ndarray, np.ndarray | None]:
    """MES (L, H, W) and motion map (1, H, W) of the same window from one pass over the events.

    ``num_events`` limits the MES to the newest N_e events; the motion map uses the whole window.
    With ``tau_us=None`` the motion map is not computed and ``None`` is returned in its place.
    """
    if num_channels < 1:
        raise InvalidArgumentError(f"num_channels must be >= 1, got {num_channels}")
    if tau_us is not None and not tau_us > 0:
        raise InvalidArgumentError(f"tau_us must be > 0, got {tau_us}")
    if num_events is not None and num_events < 1:
        raise InvalidArgumentError(f"num_events must be >= 1, got {num_events}")
    events = _inside(events, height, width)
    n = len(events)
    if n == 0:
        mes = np.zeros((num_channels, height, width), np.float32)
        return mes, (None if tau_us is None else np.zeros((1, height, width), np.float32))
    last = newest_event_index(events, height, width, backend)
    n_e = n if num_events is None else int(num_events)
    window_starts = np.array([n - min(n, n_e >> level) for level in range(num_channels)], dtype=np.int64)
    if backend == "numba":
        mes = _mes_numba(last, events.p, window_starts).reshape(num_channels, height, width)
    else:
        mes = _mes_numpy(last, events.p, window_starts).reshape(num_channels, height, width)
    motion = None
    if tau_us is not None:
        t_max = int(events.t[-1])
        if backend == "numba":
            motion = _motion_numba(last, events.t, t_max, float(tau_us))
        else:
            motion = _motion_numpy(last, events.t, t_max, float(tau_us))
        motion = motion.reshape(1, height, width)
    return mes, motion


def event_count_images(events: Events, height: int, width: int) -> np.ndarray:
    """Number of events per pixel and polarity.

    Returns:
        float32 (2, H, W): ``[0]`` OFF events (p = 0), ``[1]`` ON events (p = 1).
    """
    events = _inside(events, height, width)
    linear = events.p.astype(np.int64) * (height * width) + events.y.astype(np.int64) * width + events.x
    counts = np.bincount(linear, minlength=2 * height * width)
    return counts.astype(np.float32).reshape(2, height, width)


def newest_event_index(events: Events, height: int, width: int, backend: str = "numba") -> np.ndarray:
    """Index (into ``events``) of the newest event at each pixel, -1 where none: int64 (H * W,)."""
    if backend not in BACKENDS:
        raise InvalidArgumentError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "numba":
        return _last_index_numba(events.x, events.y, width, height * width)
    linear = events.y.astype(np.int64) * width + events.x
    last = np.full(height * width, -1, np.int64)
    # NumPy assigns repeated indices in order, so the newest event of each pixel wins.
    last[linear] = np.arange(len(events), dtype=np.int64)
    return last


def _inside(events: Events, height: int, width: int) -> Events:
    if events.height <= height and events.width <= width:
        return events
    keep = (events.x < width) & (events.y < height)
    dropped = int(len(events) - keep.sum())
    if dropped:
        warnings.warn(f"dropped {dropped} events outside the {height}x{width} output", stacklevel=3)
    inside = events.masked(keep)
    return Events.unchecked(inside.x, inside.y, inside.t, inside.p, height, width, dropped)


@numba.njit(cache=True, nogil=True)
def _last_index_numba(x, y, width, num_pixels):
    last = np.full(num_pixels, -1, np.int64)
    for i in range(x.shape[0]):
        last[np.int64(y[i]) * width + np.int64(x[i])] = i
    return last


@numba.njit(cache=True, nogil=True)
def _mes_numba(last, p, window_starts):
    num_channels = window_starts.shape[0]
    num_pixels = last.shape[0]
    polarity = np.zeros(num_pixels, np.float32)
    for j in range(num_pixels):
        i = last[j]
        if i >= 0:
            polarity[j] = np.float32(1.0) if p[i] else np.float32(-1.0)
    out = np.empty((num_channels, num_pixels), np.float32)
    # Channel by channel, so that every write is sequential.
    for level in range(num_channels):
        start = window_starts[level]
        for j in range(num_pixels):
            out[level, j] = polarity[j] if last[j] >= start else np.float32(0.0)
    return out


def _mes_numpy(last, p, window_starts):
    has_event = last >= 0
    polarity = np.where(has_event, np.where(p[np.maximum(last, 0)] > 0, 1.0, -1.0), 0.0)
    inside = last[None, :] >= window_starts[:, None]
    return np.where(inside, polarity[None, :], 0.0).astype(np.float32)


@numba.njit(cache=True, nogil=True)
def _motion_numba(last, t, t_max, tau):
    out = np.zeros(last.shape[0], np.float32)
    for j in range(last.shape[0]):
        i = last[j]
        if i >= 0:
            out[j] = np.exp(-(t_max - t[i]) / tau)
    return out


def _motion_numpy(last, t, t_max, tau):
    has_event = last >= 0
    age = (t_max - t[np.maximum(last, 0)]).astype(np.float64)
    return np.where(has_event, np.exp(-age / tau), 0.0).astype(np.float32)

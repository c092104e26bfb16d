"""Event camera pixels on log intensity: the ESIM / v2e model, with its non-idealities.

Each pixel keeps a reference log intensity ``ref``. Between two rendered sub-frames ``(t_a, L_a)`` and
``(t_b, L_b)`` its log intensity is taken to change linearly; every time it reaches ``ref + C_on`` an ON
event is emitted at the interpolated crossing time and ``ref`` moves up by ``C_on`` (OFF alike with
``ref - C_off``). ``C_on``, ``C_off`` differ from pixel to pixel (Gaussian mismatch, fixed per camera).
With a refractory period, a pixel that fired is blind for ``refractory_us``; at its end ``ref`` is
reset to the log intensity of that moment (changes during the period are lost, as in a real pixel
whose reset switch is held closed). Initial reference levels are spread uniformly inside the threshold
band, as for a camera that was running before the sequence started.

Non-idealities (each a field of :class:`~evstereo.synthetic.config.EventConfig`, v2e's model):

* **photoreceptor low-pass**: the pixel does not see ``L`` but ``L`` through a first-order low-pass
  whose cutoff scales with the intensity (``cutoff (255 I + 20) / 275``), solved exactly over each
  sub-frame interval for a linear input: dim pixels lag and smear;
* **leak**: the reference drifts down by ``C_on`` at ``leak_rate_hz`` per pixel (spread per pixel),
  so a static pixel fires ON now and then;
* **shot noise**: a Poisson process per pixel (log-normal spread of rates), more frequent in the
  dark: the rate falls linearly with the pixel's mean intensity to ``shot_noise_bright_factor`` of
  it at full intensity; plus a few hot pixels firing at a high rate;
* **timestamp jitter**: Gaussian, applied to every event at the end.

Timestamps are integer microseconds, rounded up, so an event caused after a sub-frame at ``t_a`` has
``t > t_a``: a sequence whose first sub-frame is at its first ground-truth time has no event before it.
"""

from __future__ import annotations

import numba
import numpy as np

from evstereo.events.container import COORD_DTYPE, POLARITY_DTYPE, TIME_DTYPE, Events
from evstereo.synthetic.sections import EventConfig


class EventSimulator:
    """The pixels of one event camera.

    Args:
        config: thresholds, refractory period, noise.
        height, width: sensor size.
        rng: draws this camera's fixed pattern (thresholds, noise rates, hot pixels) now, and its
            noise events later.
    """

    def __init__(self, config: EventConfig, height: int, width: int, rng: np.random.Generator):
        self.config = config
        self.height = int(height)
        self.width = int(width)
        self._rng = rng
        n = self.height * self.width
        self.threshold_on = self._thresholds(config.threshold_on, n)
        self.threshold_off = self._thresholds(config.threshold_off, n)
        spread = config.noise_rate_spread_decades * np.log(10.0)
        # Divided by the log-normal's mean so that the pixel-average rate is the configured one.
        self.noise_scale = np.exp(spread * rng.standard_normal(n) - spread**2 / 2)
        self.noise_rate_hz = config.shot_noise_rate_hz * self.noise_scale
        leak_spread = 1.0 - config.leak_rate_spread * rng.standard_normal(n)
        self.leak_rate_hz = np.maximum(config.leak_rate_hz * self.noise_scale * leak_spread, 0.0)
        self._leak_per_us = self.leak_rate_hz * self.threshold_on / 1e6
        num_hot = int(round(config.hot_pixel_fraction * n))
        self.hot_pixels = np.sort(rng.choice(n, size=num_hot, replace=False)).astype(np.int64)
        self._reference: np.ndarray | None = None
        self._ready_us = np.zeros(n)
        self._pending = np.zeros(n, np.bool_)
        self._log_frame: np.ndarray | None = None
        self._filtered: np.ndarray | None = None
        self._exposure = np.zeros(n)  # integral of the photoreceptor's relative intensity over time (µs)
        self._t_us = 0.0
        self._t_start_us = 0

    def _thresholds(self, mean: float, n: int) -> np.ndarray:
        values = mean + self.config.threshold_sigma * self._rng.standard_normal(n)
        return np.maximum(values, self.config.threshold_min)

    def start(self, log_frame: np.ndarray, t_us: int) -> None:
        """Set the first sub-frame: float (H, W) log intensity at integer time ``t_us``."""
        log_frame = self._flat(log_frame)
        offset = self._rng.uniform(0.0, 1.0, log_frame.shape)
        # ref - C_off < L < ref + C_on: no pixel fires before the intensity changes.
        self._reference = log_frame - self.threshold_on + offset * (self.threshold_on + self.threshold_off)
        self._pending[:] = False
        self._log_frame = log_frame
        self._filtered = log_frame.copy()
        self._exposure[:] = 0.0
        self._t_us = float(t_us)
        self._t_start_us = int(t_us)

    def advance(self, log_frame: np.ndarray, t_us: int) -> Events:
        """Events between the previous sub-frame and this one at ``t_us`` (> previous), time-sorted."""
        if self._log_frame is None:
            raise RuntimeError("EventSimulator.start must be called before advance")
        if not t_us > self._t_us:
            raise ValueError(f"sub-frame time {t_us} must be after the previous one ({self._t_us:.0f})")
        log_frame = self._flat(log_frame)
        duration_us = float(t_us) - self._t_us
        relative = photoreceptor_intensity(0.5 * (self._log_frame + log_frame))
        self._exposure += relative * duration_us
        filtered = self._low_pass(log_frame, relative, duration_us)
        pixels, times, polarities = _events_between_frames(
            self._filtered,
            filtered,
            self._t_us,
            float(t_us),
            self._reference,
            self._ready_us,
            self._pending,
            self.threshold_on,
            self.threshold_off,
            float(self.config.refractory_us),
            self._leak_per_us,
        )
        timestamps = np.maximum(np.ceil(times), self._t_us + 1).astype(TIME_DTYPE)
        self._log_frame = log_frame
        self._filtered = filtered
        self._t_us = float(t_us)
        return self._events(pixels, timestamps, polarities)

    def _low_pass(self, log_frame: np.ndarray, relative: np.ndarray, duration_us: float) -> np.ndarray:
        """The photoreceptor's output at the new sub-frame: a first-order low-pass of the log intensity,
        with time constant ``1 / (2 pi cutoff relative)``, solved exactly for an input that goes
        linearly from the previous sub-frame to this one."""
        cutoff = self.config.photoreceptor_cutoff_hz
        if cutoff <= 0:
            return log_frame
        tau_us = 1e6 / (2 * np.pi * cutoff * relative)
        slope = (log_frame - self._log_frame) / duration_us
        decay = np.exp(-duration_us / tau_us)
        return log_frame - slope * tau_us + (self._filtered - self._log_frame + slope * tau_us) * decay

    def noise(self, t_end_us: int) -> Events:
        """Shot-noise and hot-pixel events with ``start time < t <= t_end_us``, time-sorted.

        A pixel's shot-noise rate falls linearly with its mean photoreceptor intensity over the
        simulated sub-frames, from the dark rate to ``shot_noise_bright_factor`` of it.
        """
        duration_us = int(t_end_us) - self._t_start_us
        duration_s = duration_us / 1e6
        mean_relative = self._exposure / duration_us if duration_us > 0 else np.zeros_like(self._exposure)
        brightness_factor = 1.0 + (self.config.shot_noise_bright_factor - 1.0) * mean_relative
        counts = self._rng.poisson(self.noise_rate_hz * brightness_factor * duration_s)
        hot_counts = self._rng.poisson(self.config.hot_pixel_rate_hz * duration_s, len(self.hot_pixels))
        pixels = np.concatenate(
            [np.repeat(np.arange(len(counts)), counts), np.repeat(self.hot_pixels, hot_counts)]
        )
        times = self._rng.integers(self._t_start_us + 1, int(t_end_us) + 1, len(pixels), dtype=TIME_DTYPE)
        polarities = (self._rng.random(len(pixels)) < self.config.noise_on_fraction).astype(POLARITY_DTYPE)
        return self._events(pixels, times, polarities)

    def jitter(self, events: Events, t_end_us: int) -> Events:
        """``events`` with Gaussian timestamp jitter (``timestamp_jitter_us``), kept inside
        ``(start time, t_end_us]`` and sorted again (stable)."""
        sigma = self.config.timestamp_jitter_us
        if sigma <= 0 or len(events) == 0:
            return events
        shifted = events.t + np.rint(sigma * self._rng.standard_normal(len(events))).astype(TIME_DTYPE)
        shifted = np.clip(shifted, self._t_start_us + 1, int(t_end_us))
        order = np.argsort(shifted, kind="stable")
        return Events.unchecked(
            events.x[order], events.y[order], shifted[order], events.p[order], self.height, self.width
        )

    def _flat(self, log_frame: np.ndarray) -> np.ndarray:
        if log_frame.shape != (self.height, self.width):
            raise ValueError(f"log frame has shape {log_frame.shape}, expected {(self.height, self.width)}")
        return np.ascontiguousarray(log_frame, dtype=np.float64).ravel()

    def _events(self, pixels: np.ndarray, times: np.ndarray, polarities: np.ndarray) -> Events:
        order = np.argsort(times, kind="stable")
        pixels = pixels[order]
        return Events.unchecked(
            (pixels % self.width).astype(COORD_DTYPE),
            (pixels // self.width).astype(COORD_DTYPE),
            times[order],
            polarities[order].astype(POLARITY_DTYPE, copy=False),
            self.height,
            self.width,
        )


def photoreceptor_intensity(log_frame: np.ndarray) -> np.ndarray:
    """v2e's relative intensity ``(255 I + 20) / 275`` (at most 1) of log intensity ``log I`` (1 = full scale):
    the factor by which the photoreceptor's bandwidth and the shot noise follow the light."""
    return np.minimum((255.0 * np.exp(log_frame) + 20.0) / 275.0, 1.0)


@numba.njit(cache=True, nogil=True)
def _events_between_frames(
    log_a, log_b, t_a, t_b, reference, ready_us, pending, c_on, c_off, refractory_us, leak_per_us
):
    """Events of every pixel while its log intensity goes linearly from ``log_a`` to ``log_b``.

    The reference leaks down at ``leak_per_us`` (log units per µs) per pixel, so what matters is the
    difference ``D = L - ref``, linear in time with slope ``(log_b - log_a) / (t_b - t_a) + leak``:
    an ON event when it reaches ``C_on``, OFF at ``-C_off``; after an event (or at the end of the
    refractory period) ``ref`` is the log intensity, ``D = 0``. Updates ``reference`` (its value at
    ``t_b``), ``ready_us`` (end of the refractory period) and ``pending`` (the reference is to be reset
    at ``ready_us``) in place. Returns (pixel index int64, time float64 µs, polarity uint8) arrays,
    grouped by pixel.
    """
    n = log_a.shape[0]
    duration = t_b - t_a
    # Each event moves D by at least min(C_on, C_off): this bounds the count.
    bound = 0
    for j in range(n):
        change = abs(log_b[j] - log_a[j]) + abs(log_a[j] - reference[j]) + leak_per_us[j] * duration
        bound += int(change / min(c_on[j], c_off[j])) + 1
    pixels = np.empty(bound, np.int64)
    times = np.empty(bound, np.float64)
    polarities = np.empty(bound, np.uint8)
    count = 0
    for j in range(n):
        la = log_a[j]
        slope = (log_b[j] - la) / duration
        rate = slope + leak_per_us[j]
        start = t_a
        ref = reference[j]
        if pending[j]:
            if ready_us[j] > t_b:
                continue
            start = ready_us[j]
            ref = la + slope * (start - t_a)
            pending[j] = False
        while True:
            d_start = la + slope * (start - t_a) - ref
            d_end = d_start + rate * (t_b - start)
            if d_end >= c_on[j]:
                target = c_on[j]
                polarity = 1
            elif d_end <= -c_off[j]:
                target = -c_off[j]
                polarity = 0
            else:
                break
            crossing = min(max(start + (target - d_start) / rate, start), t_b)
            pixels[count] = j
            times[count] = crossing
            polarities[count] = polarity
            count += 1
            start = crossing
            if refractory_us > 0:
                ready = crossing + refractory_us
                if ready > t_b:
                    pending[j] = True
                    ready_us[j] = ready
                    break
                start = ready
            ref = la + slope * (start - t_a)
        if not pending[j]:
            ref -= leak_per_us[j] * (t_b - start)
        reference[j] = ref
    return pixels[:count], times[:count], polarities[:count]

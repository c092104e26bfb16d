"""One stereo sequence: sub-frames rendered adaptively, events of both cameras, ground-truth disparity.

Sub-frames are placed as ESIM does: the next one comes when the fastest visible surface point of
either camera has moved ``max_subframe_shift_px`` (and no later than ``max_subframe_interval_us``),
or when the scene's global light could have changed by ``max_subframe_log_change``. The step is
predicted from the last one and checked before rendering: a step that moves some point further is
shortened, so no point moves more than the bound between two sub-frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from evstereo.data.layout import CAMERAS
from evstereo.events.container import Events, concatenate
from evstereo.synthetic.event_simulator import EventSimulator
from evstereo.synthetic.packing import packed_scene
from evstereo.synthetic.renderer import View, max_displacement, render_view
from evstereo.synthetic.rig import StereoRig
from evstereo.synthetic.scene import Scene
from evstereo.synthetic.sections import EventConfig, MotionConfig

# Intensities are clipped from below before the log (no surface, or a black texel).
MIN_INTENSITY = 1e-4
# Steps aim at this fraction of the shift bound, so that most predicted steps pass the check.
STEP_SAFETY = 0.9


@dataclass(frozen=True)
class SequenceData:
    """What :func:`simulate_sequence` produces.

    Attributes:
        events: ``{"left": Events, "right": Events}``, timestamps in µs of the sequence clock.
        gt_timestamps_us: int64 (N,) times of the disparity maps.
        disparity: float32 (N, H, W) left-camera disparity in pixels, 0 where invalid.
        num_subframes: rendered sub-frames per camera (the first included).
        largest_subframe_shift_px: the largest motion of a visible point between two sub-frames.
    """

    events: dict[str, Events]
    gt_timestamps_us: np.ndarray
    disparity: np.ndarray
    num_subframes: int
    largest_subframe_shift_px: float


def ground_truth_disparity(scene: Scene, rig: StereoRig, t_s: float) -> np.ndarray:
    """Left-camera disparity ``f b / Z`` of the front-most surface at ``t_s``: float32 (H, W).

    0 (invalid) where no surface is hit, where the surface has no ground truth (a car's hood), and
    where the match ``x - d`` falls left of the right sensor (``x - d < -0.5``): the point is visible
    in the left view only. Points occluded in the right view by a nearer surface keep their
    disparity, as in DSEC's ground truth.
    """
    view = render_view(scene, rig, "left", t_s, with_intensity=False)
    disparity = rig.disparity_from_depth(view.depth)
    without = ~packed_scene(scene).ground_truth
    if without.any():
        disparity[(view.surface >= 0) & without[np.maximum(view.surface, 0)]] = 0.0
    columns = np.arange(rig.width, dtype=np.float64)[None, :]
    disparity[columns - disparity < -0.5] = 0.0
    return disparity.astype(np.float32)


def log_intensity(view: View, blur_sigma_px: float) -> np.ndarray:
    """Log of the rendered intensity after the optical blur: float64 (H, W)."""
    intensity = view.intensity
    if blur_sigma_px > 0:
        intensity = cv2.GaussianBlur(intensity, (0, 0), blur_sigma_px, borderType=cv2.BORDER_REFLECT)
    return np.log(np.maximum(intensity.astype(np.float64), MIN_INTENSITY))


def merge_events(parts: list[Events]) -> Events:
    """Events of one sensor from several sources, sorted by time (stable: ties keep source order)."""
    joined = [np.concatenate([getattr(e, f) for e in parts]) for f in "xytp"]
    order = np.argsort(joined[2], kind="stable")
    return Events.unchecked(*(a[order] for a in joined), parts[0].height, parts[0].width)


def simulate_sequence(
    scene: Scene,
    rig: StereoRig,
    gt_timestamps_us: np.ndarray,
    event_config: EventConfig,
    motion_config: MotionConfig,
    blur_sigma_px: float,
    camera_rngs: dict[str, np.random.Generator],
) -> SequenceData:
    """Simulate both cameras from the first to the last ground-truth time.

    Args:
        scene: its time 0 is ``gt_timestamps_us[0]``.
        gt_timestamps_us: int64 (N,) increasing, N >= 2.
        event_config, motion_config: pixel model; sub-frame sampling bounds.
        blur_sigma_px: optical blur.
        camera_rngs: one random generator per camera (fixed pattern and noise).
    """
    gt_timestamps_us = np.asarray(gt_timestamps_us, np.int64)
    if len(gt_timestamps_us) < 2 or np.any(np.diff(gt_timestamps_us) <= 0):
        raise ValueError("gt_timestamps_us must hold at least two increasing timestamps")
    t0, t_end = int(gt_timestamps_us[0]), int(gt_timestamps_us[-1])
    if (t_end - t0) / 1e6 > scene.duration_s + 1e-9:
        # sample_scene checked the disparity range and the background's cover only that long.
        raise ValueError(f"the timestamps span {(t_end - t0) / 1e6} s, the scene only {scene.duration_s} s")

    def scene_time(t_us: int) -> float:
        return (t_us - t0) / 1e6

    simulators = {
        camera: EventSimulator(event_config, rig.height, rig.width, camera_rngs[camera]) for camera in CAMERAS
    }
    views = {camera: render_view(scene, rig, camera, 0.0) for camera in CAMERAS}
    for camera in CAMERAS:
        simulators[camera].start(log_intensity(views[camera], blur_sigma_px), t0)
    chunks = {camera: [] for camera in CAMERAS}
    bound = motion_config.max_subframe_shift_px
    longest = int(motion_config.max_subframe_interval_us)
    step, t, largest_shift, num_subframes = longest, t0, 0.0, 1
    light_bound = motion_config.max_subframe_log_change
    while t < t_end:
        step = min(step, t_end - t)
        rate = scene.lighting.max_log_rate(scene_time(t), scene_time(t + step))
        if rate * step / 1e6 > light_bound:
            step = max(1, int(light_bound / rate * 1e6))
        while True:
            shift = max(max_displacement(scene, rig, views[c], c, scene_time(t + step)) for c in CAMERAS)
            if shift <= bound or step == 1:
                break
            step = max(1, min(step - 1, int(step * bound * STEP_SAFETY / shift)))
        t += step
        for camera in CAMERAS:
            views[camera] = render_view(scene, rig, camera, scene_time(t))
            chunks[camera].append(simulators[camera].advance(log_intensity(views[camera], blur_sigma_px), t))
        largest_shift = max(largest_shift, shift)
        num_subframes += 1
        predicted = longest if shift == 0 else int(step * bound * STEP_SAFETY / shift)
        step = max(1, min(longest, predicted, 2 * step))
    events = {}
    for camera in CAMERAS:
        merged = merge_events([concatenate(chunks[camera]), simulators[camera].noise(t_end)])
        events[camera] = simulators[camera].jitter(merged, t_end)
    disparity = np.stack([ground_truth_disparity(scene, rig, scene_time(int(t))) for t in gt_timestamps_us])
    return SequenceData(events, gt_timestamps_us, disparity, num_subframes, largest_shift)

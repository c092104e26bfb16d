"""What the scene families share: textured primitives, lights, random rotations and the final check
that every visible point keeps its disparity in range and every pixel sees a surface."""

from __future__ import annotations

import math

import numpy as np

from evstereo.data.layout import CAMERAS
from evstereo.synthetic.checks import MIN_STORABLE_DISPARITY_PX
from evstereo.synthetic.motion import RigTrajectory, SmoothPath, rotation_matrix
from evstereo.synthetic.packing import packed_scene
from evstereo.synthetic.primitives import Cylinder, PlanarSurface, RigidMotion
from evstereo.synthetic.renderer import render_view
from evstereo.synthetic.rig import StereoRig
from evstereo.synthetic.scene import ExposureStep, Lighting, Scene, SceneError
from evstereo.synthetic.sections import AppearanceConfig
from evstereo.synthetic.textures import MAX_TEXTURE_SIDE, MAX_TEXTURE_TEXELS, TextureBank

CHECK_TIMES = 6
CHECK_ROUNDS = 6


def bank_side(rig: StereoRig) -> int:
    """Side of a scene's base texture images: twice the image's larger side, 128 to 384 texels."""
    return int(np.clip(2 * max(rig.width, rig.height), 128, 384))


def textured(
    bank: TextureBank,
    extent_m: tuple[float, float],
    texel_m: float,
    group: str | None = None,
    weak: bool | None = None,
    scale_px: float | None = None,
    centred: bool = True,
) -> dict:
    """``texture``, ``texel_m`` and ``texture_origin`` for a surface whose texture coordinates span
    ``extent_m`` (s, t) metres (about the origin when ``centred``, else from 0); the texel grows when
    the texture would exceed :data:`MAX_TEXTURE_TEXELS` texels, or :data:`MAX_TEXTURE_SIDE` on a side."""
    texel_m = max(
        float(texel_m),
        max(extent_m) / (MAX_TEXTURE_SIDE - 4),
        math.sqrt(extent_m[0] * extent_m[1] / MAX_TEXTURE_TEXELS),
    )
    width = int(math.ceil(extent_m[0] / texel_m)) + 3
    height = int(math.ceil(extent_m[1] / texel_m)) + 3
    texture = bank.texture(height, width, scale_px, group, weak)
    origin = np.array([(width - 1) / 2, (height - 1) / 2]) if centred else np.array([1.0, 1.0])
    return {"texture": texture, "texel_m": texel_m, "texture_origin": origin}


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random rotation (3, 3)."""
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def facing_rotation(rng: np.random.Generator, towards: np.ndarray, max_tilt_deg: float) -> np.ndarray:
    """A rotation whose local z axis points within ``max_tilt_deg`` of ``towards`` (3,), spun at random."""
    towards = np.asarray(towards, np.float64) / np.linalg.norm(towards)
    tilt = np.deg2rad(rng.uniform(0, max_tilt_deg))
    azimuth = rng.uniform(0, 2 * np.pi)
    helper = np.array([1.0, 0, 0]) if abs(towards[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(towards, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(towards, e1)
    z = np.cos(tilt) * towards + np.sin(tilt) * (np.cos(azimuth) * e1 + np.sin(azimuth) * e2)
    helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    spin = rng.uniform(0, 2 * np.pi)
    x, y = np.cos(spin) * x + np.sin(spin) * y, -np.sin(spin) * x + np.cos(spin) * y
    return np.stack([x, y, z], axis=1)


def random_lighting(rng: np.random.Generator, appearance: AppearanceConfig, duration_s: float) -> Lighting:
    """A light from above (world y points down) and, for some scenes, dimness, flicker and an exposure step."""
    elevation = np.deg2rad(rng.uniform(20, 80))
    azimuth = rng.uniform(0, 2 * np.pi)
    direction = np.array(
        [np.cos(elevation) * np.cos(azimuth), -np.sin(elevation), np.cos(elevation) * np.sin(azimuth)]
    )
    a = appearance
    log_gain = rng.uniform(*a.dim_log_gain) if rng.random() < a.dim_scene_fraction else 0.0
    flicker = {}
    if rng.random() < a.flicker_fraction:
        flicker = {
            "flicker_log_amplitude": rng.uniform(*a.flicker_log_amplitude),
            "flicker_hz": rng.uniform(*a.flicker_hz),
            "flicker_phase": rng.uniform(0, 2 * np.pi),
        }
    steps = ()
    if rng.random() < a.exposure_step_fraction:
        size = rng.uniform(*a.exposure_log_step) * rng.choice([-1.0, 1.0])
        steps = (
            ExposureStep(rng.uniform(0.1, 0.9) * duration_s, float(size), rng.uniform(*a.exposure_ramp_s)),
        )
    return Lighting(direction=direction, log_gain=float(log_gain), steps=steps, **flicker)


def random_rig_motion(rng, speed, angular_speed_dps, period_s) -> RigTrajectory:
    """Translation and rotation paths of a rig whose speed per axis stays below ``speed`` (m/s, 3)
    and ``angular_speed_dps`` (3)."""
    return RigTrajectory(
        SmoothPath.random(rng, speed, period_s),
        SmoothPath.random(rng, np.deg2rad(angular_speed_dps), period_s),
    )


def thin_rod(
    rng, bank: TextureBank, centre, axis_rotation: np.ndarray, radius: float, half_length: float, texel_m: float,
    shading: float, motion: RigidMotion | None = None,
) -> Cylinder:  # fmt: skip
    """A thin rod (rendered by its pixel coverage) of ``radius`` along the local z axis of ``axis_rotation``."""
    return Cylinder(
        motion=motion or RigidMotion.fixed(centre, axis_rotation),
        radius=radius,
        half_length=half_length,
        ends="round" if rng.random() < 0.5 else "flat",
        thin=True,
        shading=shading,
        **textured(bank, (2 * np.pi * radius + texel_m, 2 * half_length + 2 * radius), texel_m),
    )


def backdrop_plane(centre, axis_u, axis_v, texture: dict) -> PlanarSurface:
    """An unbounded, unshaded textured plane (a far background or the sky)."""
    return PlanarSurface(
        SmoothPath.fixed(centre), np.asarray(axis_u, float), np.asarray(axis_v, float), None, **texture
    )


def check_times(duration_s: float) -> np.ndarray:
    return np.linspace(0.0, duration_s, CHECK_TIMES)


def enforce_disparity_limit(
    scene: Scene, rig: StereoRig, max_disparity_px: float, num_backdrops: int, what: str
) -> Scene:
    """The scene without the primitives whose disparity exceeds ``max_disparity_px`` somewhere in view.

    The ground truth of both cameras is rendered at a few times of the sequence; a primitive seen at
    a larger disparity, or nearer than the camera can be (behind it), is removed and the check runs
    again. Backdrops (the first ``num_backdrops`` primitives) cannot be removed.

    Raises:
        SceneError: a backdrop leaves the range, some pixel sees nothing, or a disparity is below
            the smallest the ground-truth PNG stores.
    """
    for _ in range(CHECK_ROUNDS):
        offending: set[int] = set()
        for t in check_times(scene.duration_s):
            for camera in CAMERAS:
                view = render_view(scene, rig, camera, float(t), with_intensity=False)
                if np.any(view.surface < 0):
                    raise SceneError(f"{what}: some pixel sees no surface at t = {t:.2f} s")
                disparity = rig.focal_baseline / view.depth
                # Surfaces without ground truth (a car's hood) may be as near as they are.
                counted = packed_scene(scene).ground_truth[view.surface]
                if disparity[counted].min() < 2 * MIN_STORABLE_DISPARITY_PX:
                    raise SceneError(f"{what}: a disparity of {disparity.min():.4f} px is too small to store")
                offending.update(
                    int(k) for k in np.unique(view.surface[counted & (disparity > max_disparity_px)])
                )
        if not offending:
            return scene
        if any(k < num_backdrops for k in offending):
            raise SceneError(
                f"{what}: a backdrop comes nearer than max_disparity_px ({max_disparity_px}) allows"
            )
        kept = tuple(s for k, s in enumerate(scene.surfaces) if k not in offending)
        scene = Scene(kept, scene.rig_motion, scene.duration_s, scene.lighting)
    raise SceneError(f"{what}: could not keep the disparities below max_disparity_px ({max_disparity_px})")


def with_rotation(base_rotation: np.ndarray, vector) -> np.ndarray:
    """``rotation_matrix(vector) @ base_rotation``."""
    return rotation_matrix(np.asarray(vector, np.float64)) @ base_rotation

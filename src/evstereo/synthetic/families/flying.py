"""The ``flying`` family: objects of every shape at random depths, each with its own 6-DoF motion,
in front of a textured background (the FlyingThings3D recipe, Mayer et al., CVPR 2016).

Shapes: spheres, ellipsoids, boxes, cylinders, capsules, curved sheets (height fields), lattices,
planar cut-outs and thin rods. An object's centre is placed along the ray of a uniformly drawn pixel
at a disparity drawn uniformly from ``flying.object_disparity_px``; its size is a fraction of the
image height and one texel is one pixel where it is placed, so neither size nor texture says how far
it is. It drifts and turns on its own (translation and rotation paths of bounded speed) while the rig
moves as in ``planes``. The background's disparity is log-uniform, down to a fraction of a pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from evstereo.synthetic.checks import (
    MIN_STORABLE_DISPARITY_PX,
    check_finite,
    count_range,
    fail,
    fraction,
    non_negative,
    value_range,
)
from evstereo.synthetic.families import common
from evstereo.synthetic.families.family import SceneFamily, WholeConfig
from evstereo.synthetic.families.planes import _try, background_surface, place_background, random_outline
from evstereo.synthetic.motion import SmoothPath
from evstereo.synthetic.primitives import (
    Box,
    Cylinder,
    Ellipsoid,
    HeightField,
    Lattice,
    PlanarSurface,
    RigidMotion,
)
from evstereo.synthetic.rig import StereoRig
from evstereo.synthetic.scene import Scene
from evstereo.synthetic.textures import TextureBank


@dataclass(frozen=True)
class FlyingConfig:
    """The ``flying`` family: objects of every shape at random depths, each with its own 6-DoF motion,
    in front of a textured background (as FlyingThings3D, Mayer et al., CVPR 2016).

    Attributes:
        num_objects: inclusive range of the number of objects.
        background_disparity_px: disparity of the background on the optical axis (log-uniform: many
            far backgrounds, down to a fraction of a pixel).
        background_max_slant_deg: largest slant of the background.
        object_disparity_px: disparity of an object's centre (uniform), at most ``max_disparity_px``.
        object_size_fraction: object radius in pixels as a fraction of the image height (log-uniform).
        thin_fraction: probability that an object is a thin rod or wire.
        thin_width_px: apparent width of a thin rod where it is placed (log-uniform).
        object_speed_px_s: largest image speed of an object along each image axis.
        object_depth_speed_fraction: largest speed along the optical axis, as a fraction of the
            object's depth per second.
        object_angular_speed_dps: largest angular speed of an object about each of its axes.
    """

    num_objects: tuple[int, int] = (10, 40)
    background_disparity_px: tuple[float, float] = (0.1, 5.0)
    background_max_slant_deg: float = 30.0
    object_disparity_px: tuple[float, float] = (2.0, 40.0)
    object_size_fraction: tuple[float, float] = (0.05, 0.3)
    thin_fraction: float = 0.15
    thin_width_px: tuple[float, float] = (1.0, 3.0)
    object_speed_px_s: tuple[float, float] = (15.0, 100.0)
    object_depth_speed_fraction: float = 0.2
    object_angular_speed_dps: float = 90.0

    def __post_init__(self):
        check_finite(self, "flying.")
        count_range("flying.num_objects", self.num_objects)
        value_range("flying.background_disparity_px", self.background_disparity_px, MIN_STORABLE_DISPARITY_PX)
        value_range("flying.object_disparity_px", self.object_disparity_px, 0)
        if not 0 <= self.background_max_slant_deg < 60:
            fail("flying.background_max_slant_deg", self.background_max_slant_deg, "in [0, 60)")
        value_range("flying.object_size_fraction", self.object_size_fraction, 0)
        fraction("flying.thin_fraction", self.thin_fraction)
        value_range("flying.thin_width_px", self.thin_width_px, 0)
        value_range("flying.object_speed_px_s", self.object_speed_px_s)
        non_negative("flying.object_speed_px_s", self.object_speed_px_s[0])
        if not 0 <= self.object_depth_speed_fraction < 1:
            fail("flying.object_depth_speed_fraction", self.object_depth_speed_fraction, "in [0, 1)")
        non_negative("flying.object_angular_speed_dps", self.object_angular_speed_dps)


def check(config: WholeConfig) -> None:
    """No object nor the background beyond ``max_disparity_px``."""
    flying, max_disparity = config.flying, config.max_disparity_px
    if flying.object_disparity_px[1] > max_disparity or flying.background_disparity_px[1] > max_disparity:
        fail(
            "flying.object_disparity_px",
            flying.object_disparity_px,
            f"at most max_disparity_px ({max_disparity})",
        )


SHAPES = ("sphere", "ellipsoid", "box", "cylinder", "capsule", "sheet", "lattice", "cutout")
SHAPE_WEIGHTS = (0.14, 0.12, 0.18, 0.1, 0.1, 0.1, 0.1, 0.16)
# A curved sheet's slope stays below this, so that rays within ~45 degrees of its normal cross it once.
SHEET_MAX_SLOPE = 0.6


def sample(rng: np.random.Generator, rig: StereoRig, config: WholeConfig, duration_s: float) -> Scene:
    """A ``flying`` scene: a background and ``flying.num_objects`` moving objects."""
    flying, motion_cfg = config.flying, config.motion
    bank = TextureBank(rng, config.appearance, common.bank_side(rig))
    lighting = common.random_lighting(rng, config.appearance, duration_s)
    rig_motion = common.random_rig_motion(
        rng, motion_cfg.ego_speed_mps, motion_cfg.ego_angular_speed_dps, motion_cfg.motion_period_s
    )
    disparity_range = (2 * MIN_STORABLE_DISPARITY_PX, config.max_disparity_px)
    placed = _try(
        lambda: place_background(
            rng, rig, disparity_range, flying.background_disparity_px, flying.background_max_slant_deg,
            rig_motion, duration_s, log_uniform=True,
        ),
        "the background",
    )  # fmt: skip
    surfaces = [background_surface(rng, rig, bank, placed)]
    count = int(rng.integers(flying.num_objects[0], flying.num_objects[1] + 1))
    t_mid = duration_s / 2
    rotation_mid, centre_mid = rig_motion.pose(t_mid)
    shading_range = config.appearance.shading
    for _ in range(count):
        disparity = rng.uniform(*flying.object_disparity_px)
        depth = rig.focal_baseline / disparity
        pixel = (rng.uniform(-0.1, 1.1) * (rig.width - 1), rng.uniform(-0.1, 1.1) * (rig.height - 1))
        ray = np.array([(pixel[0] - rig.cx) / rig.focal_px, (pixel[1] - rig.cy) / rig.focal_px, 1.0])
        centre = centre_mid + rotation_mid @ (depth * ray)
        texel_m = depth / rig.focal_px
        shading = rng.uniform(*shading_range)
        if rng.random() < flying.thin_fraction:
            surfaces.append(_rod(rng, rig, bank, flying, centre, depth, texel_m, shading, t_mid))
            continue
        radius_px = np.exp(rng.uniform(*np.log(flying.object_size_fraction))) * rig.height
        radius = radius_px * depth / rig.focal_px
        # Keep the nearest point of the object within the disparity limit where it is placed.
        radius = min(radius, 0.8 * (depth - rig.focal_baseline / config.max_disparity_px))
        if radius <= 0:
            continue
        shape = SHAPES[int(rng.choice(len(SHAPES), p=SHAPE_WEIGHTS))]
        motion = _object_motion(rng, rig, flying, centre, depth, t_mid, shape, rotation_mid)
        surfaces.append(_object(rng, bank, shape, motion, radius, texel_m, shading))
    scene = Scene(tuple(surfaces), rig_motion, float(duration_s), lighting)
    return common.enforce_disparity_limit(scene, rig, config.max_disparity_px, 1, "flying scene")


def _object_motion(rng, rig, flying, centre, depth, t_mid, shape, rotation_mid) -> RigidMotion:
    speed = rng.uniform(*flying.object_speed_px_s) * depth / rig.focal_px
    max_speed = np.array([speed, speed, flying.object_depth_speed_fraction * depth])
    position = SmoothPath.random(rng, max_speed, (0.5, 2.5), centre, t_mid)
    angular = np.deg2rad(rng.uniform(0, flying.object_angular_speed_dps)) * np.ones(3)
    if shape in ("sheet", "lattice", "cutout"):
        # Flat things face the camera (within 55 degrees) and turn slowly, so they stay seen face on.
        base = common.facing_rotation(rng, -(rotation_mid @ np.array([0.0, 0.0, 1.0])), 55.0)
        angular = angular / 3
    else:
        base = common.random_rotation(rng)
    rotation = SmoothPath.random(rng, angular, (0.5, 2.5), np.zeros(3), t_mid)
    return RigidMotion(position, rotation, base)


def _object(
    rng, bank: TextureBank, shape: str, motion: RigidMotion, radius: float, texel_m: float, shading: float
):
    if shape in ("sphere", "ellipsoid"):
        radii = (radius,) * 3 if shape == "sphere" else tuple(radius * rng.uniform(0.35, 1.0, 3))
        mean = float(np.mean(radii))
        texture = common.textured(bank, (2 * np.pi * mean, np.pi * mean), texel_m)
        return Ellipsoid(motion=motion, radii=radii, shading=shading, **texture)
    if shape == "box":
        half = tuple(radius * rng.uniform(0.3, 1.0, 3))
        cell = 2 * max(half)
        return Box(
            motion=motion,
            half_size=half,
            shading=shading,
            **common.textured(bank, (3 * cell, 2 * cell), texel_m),
        )
    if shape in ("cylinder", "capsule"):
        r = radius * rng.uniform(0.2, 0.6)
        half = radius * rng.uniform(0.4, 1.0)
        texture = common.textured(bank, (2 * np.pi * r, 2 * (half + 3 * r)), texel_m)
        ends = "round" if shape == "capsule" else "flat"
        return Cylinder(motion=motion, radius=r, half_length=half, ends=ends, shading=shading, **texture)
    if shape == "sheet":
        half = tuple(radius * rng.uniform(0.6, 1.0, 2))
        waves = _sheet_waves(rng, radius)
        return HeightField(
            motion=motion,
            half_size=half,
            waves=waves,
            shading=shading,
            **common.textured(bank, tuple(2 * np.array(half)), texel_m),
        )
    if shape == "lattice":
        half = tuple(radius * rng.uniform(0.6, 1.0, 2))
        pitch = radius * rng.uniform(0.12, 0.35)
        bar = pitch * rng.uniform(0.1, 0.4)
        rails = rng.random() < 0.6
        return Lattice(
            motion=motion,
            half_size=half,
            pitch_x=pitch,
            bar_x=bar,
            pitch_y=pitch * rng.uniform(0.7, 1.4) if rails else 0.0,
            bar_y=bar if rails else 0.0,
            shading=shading,
            **common.textured(bank, tuple(2 * np.array(half)), texel_m),
        )
    outline = random_outline(rng, radius, polygon=rng.random() < 0.5)
    extent = 2 * float(np.abs(outline).max())
    return PlanarSurface(
        motion.position, motion.base[:, 0], motion.base[:, 1], outline, spin=motion.rotation, shading=shading,
        **common.textured(bank, (extent, extent), texel_m),
    )  # fmt: skip


def _sheet_waves(rng, radius: float) -> np.ndarray:
    """Two to four waves whose wavelengths are 0.5-2 object radii, scaled to slope SHEET_MAX_SLOPE at most."""
    count = int(rng.integers(2, 5))
    wavenumber = 2 * np.pi / (radius * rng.uniform(0.5, 2.0, count))
    angle = rng.uniform(0, np.pi, count)
    amplitude = radius * rng.uniform(0.03, 0.12, count)
    slope = float((amplitude * wavenumber).sum())
    amplitude *= min(1.0, SHEET_MAX_SLOPE / slope)
    return np.stack(
        [amplitude, wavenumber * np.cos(angle), wavenumber * np.sin(angle), rng.uniform(0, 2 * np.pi, count)],
        axis=1,
    )


def _rod(rng, rig, bank, flying, centre, depth, texel_m, shading, t_mid) -> Cylinder:
    width_px = float(np.exp(rng.uniform(*np.log(flying.thin_width_px))))
    radius = width_px / 2 * depth / rig.focal_px
    half = rng.uniform(0.3, 0.8) * rig.height * depth / rig.focal_px
    speed = rng.uniform(*flying.object_speed_px_s) * depth / rig.focal_px
    position = SmoothPath.random(
        rng, np.array([speed, speed, flying.object_depth_speed_fraction * depth]), (0.5, 2.5), centre, t_mid
    )
    # A rod turns about axes across it slowly: most of it stays in view.
    rotation = SmoothPath.random(
        rng, np.deg2rad(flying.object_angular_speed_dps) / 3 * np.ones(3), (0.5, 2.5), np.zeros(3), t_mid
    )
    base = common.facing_rotation(
        rng, np.array([1.0, 0.0, 0.0]) if rng.random() < 0.5 else np.array([0.0, 1.0, 0.0]), 70.0
    )
    motion = RigidMotion(position, rotation, base)
    return common.thin_rod(rng, bank, centre, base, radius, half, texel_m, shading, motion)


FAMILY = SceneFamily("flying", FlyingConfig, sample, check)

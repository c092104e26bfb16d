"""The ``planes`` family: textured planes (a background and objects with random outlines).

A surface is a plane through a moving origin ``C(t)`` spanned by unit axes ``u, v`` (world frame,
fixed orientation). A point ``C(t) + s u + t v`` has plane coordinates ``(s, t)`` in metres; its
texture value is read at texel ``texture_origin + (s, t) / texel_m`` (column, row). Objects are bounded
by a star-shaped polygon around the origin; the background is unbounded.

:func:`sample_scene` draws a scene for a rig and a duration such that every visible point keeps its
disparity inside ``planes.disparity_range_px`` and the background fills both views at all times.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from evstereo.data.layout import CAMERAS
from evstereo.disparity_io import MAX_DISPARITY_PNG
from evstereo.synthetic.checks import check_finite, count_range, fail, fraction, value_range
from evstereo.synthetic.families.common import bank_side, random_lighting
from evstereo.synthetic.families.family import SceneFamily, WholeConfig
from evstereo.synthetic.motion import RigTrajectory, SmoothPath
from evstereo.synthetic.primitives import PlanarSurface
from evstereo.synthetic.rig import StereoRig
from evstereo.synthetic.scene import Lighting, Scene, SceneError
from evstereo.synthetic.sections import AppearanceConfig, MotionConfig
from evstereo.synthetic.textures import TextureBank

PLACEMENT_TRIES = 200
# Time step of the checks that a placement keeps its disparities in range over the sequence.
CHECK_STEP_S = 0.01
TEXTURE_MARGIN_TEXELS = 8
# The far background's texture is kept below this many texels a side (coarser texels beyond).
MAX_BACKGROUND_SIDE = 4096


@dataclass(frozen=True)
class PlanesConfig:
    """The ``planes`` family: a textured background plane and textured planar objects in front of it.

    Attributes:
        disparity_range_px: every surface point in view keeps its disparity inside this range for the
            whole sequence (placements that leave it are drawn again).
        background_disparity_px: disparity of the background where the optical axis meets it.
        background_max_slant_deg: largest angle between the background's normal and the optical axis.
        num_objects: inclusive range of the number of objects per sequence.
        object_radius_fraction: object radius in pixels, as a fraction of the image height.
        object_disparity_px: disparity of an object's centre (uniform in disparity, not depth).
        slanted_object_fraction: probability that an object is slanted.
        object_max_slant_deg: largest slant of a slanted object.
        polygon_fraction: probability that an outline is a polygon with 3-8 straight edges; otherwise
            it is a smooth random blob.
    """

    disparity_range_px: tuple[float, float] = (2.0, 40.0)
    background_disparity_px: tuple[float, float] = (2.5, 6.0)
    background_max_slant_deg: float = 35.0
    num_objects: tuple[int, int] = (5, 10)
    object_radius_fraction: tuple[float, float] = (0.15, 0.5)
    object_disparity_px: tuple[float, float] = (5.0, 40.0)
    slanted_object_fraction: float = 0.5
    object_max_slant_deg: float = 60.0
    polygon_fraction: float = 0.5

    def __post_init__(self):
        check_finite(self, "planes.")
        value_range("planes.disparity_range_px", self.disparity_range_px, 0)
        d_min, d_max = self.disparity_range_px
        for name in ("background_disparity_px", "object_disparity_px"):
            value = getattr(self, name)
            value_range(f"planes.{name}", value, 0)
            if value[0] < d_min or value[1] > d_max:
                fail(f"planes.{name}", value, f"inside planes.disparity_range_px {self.disparity_range_px}")
        if not 0 <= self.background_max_slant_deg < 60:
            fail("planes.background_max_slant_deg", self.background_max_slant_deg, "in [0, 60)")
        if not 0 <= self.object_max_slant_deg < 80:
            fail("planes.object_max_slant_deg", self.object_max_slant_deg, "in [0, 80)")
        count_range("planes.num_objects", self.num_objects)
        value_range("planes.object_radius_fraction", self.object_radius_fraction, 0)
        for name in ("slanted_object_fraction", "polygon_fraction"):
            fraction(f"planes.{name}", getattr(self, name))


def check(config: WholeConfig) -> None:
    """The disparity range fits the image and the PNG."""
    d_max = config.planes.disparity_range_px[1]
    if d_max >= min(config.rig.width, MAX_DISPARITY_PNG):
        fail(
            "planes.disparity_range_px",
            config.planes.disparity_range_px,
            f"below the image width ({config.rig.width}) and the PNG limit ({MAX_DISPARITY_PNG:.1f})",
        )


def random_outline(rng: np.random.Generator, radius_m: float, polygon: bool) -> np.ndarray:
    """A random star-shaped outline of about ``radius_m``: float64 (K, 2), sorted by angle.

    ``polygon=True``: 3 to 8 straight edges (vertices at jittered, evenly spaced angles and radii in
    [0.6, 1] * radius); otherwise a smooth blob (64 vertices, radius modulated by 2nd to 4th harmonics).
    """
    if polygon:
        count = int(rng.integers(3, 9))
        spacing = 2 * np.pi / count
        angles = rng.uniform(0, 2 * np.pi) + spacing * (np.arange(count) + rng.uniform(-0.2, 0.2, count))
        radii = radius_m * rng.uniform(0.6, 1.0, count)
    else:
        count = 64
        angles = np.linspace(0, 2 * np.pi, count, endpoint=False)
        radii = np.full(count, radius_m * 0.8)
        for harmonic in (2, 3, 4):
            radii += radius_m * rng.uniform(0, 0.12) * np.cos(harmonic * angles + rng.uniform(0, 2 * np.pi))
    angles = np.angle(np.exp(1j * angles))
    order = np.argsort(angles)
    return np.stack([radii[order] * np.cos(angles[order]), radii[order] * np.sin(angles[order])], axis=1)


def _plane_axes(rng: np.random.Generator, rig_rotation: np.ndarray, slant_rad: float):
    """In-plane axes of a plane facing the camera, its normal tilted ``slant_rad`` from the optical axis."""
    azimuth = rng.uniform(0, 2 * np.pi)
    normal = np.array(
        [np.sin(slant_rad) * np.cos(azimuth), np.sin(slant_rad) * np.sin(azimuth), -np.cos(slant_rad)]
    )
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(helper, normal)
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    spin = rng.uniform(0, 2 * np.pi)
    u, v = np.cos(spin) * u + np.sin(spin) * v, -np.sin(spin) * u + np.cos(spin) * v
    return rig_rotation @ u, rig_rotation @ v


def _check_times(duration_s: float) -> np.ndarray:
    return np.linspace(0.0, duration_s, int(np.ceil(duration_s / CHECK_STEP_S)) + 1)


def _camera_poses(rig: StereoRig, motion: RigTrajectory, times: np.ndarray):
    """``(R, c)`` of both cameras at every time: lists of float64 (3, 3) and (3,)."""
    poses = []
    for t in times:
        rotation, centre = motion.pose(float(t))
        for camera in CAMERAS:
            poses.append((rotation, centre + rotation @ rig.camera_offset(camera)))
    return poses


def _corner_rays(rig: StereoRig) -> np.ndarray:
    """Rays (camera frame, z = 1) through the outer corners of the image, one pixel beyond it: (4, 3)."""
    xs = (np.array([-1.0, rig.width]) - rig.cx) / rig.focal_px
    ys = (np.array([-1.0, rig.height]) - rig.cy) / rig.focal_px
    return np.array([[x, y, 1.0] for x in xs for y in ys])


def place_background(
    rng, rig, disparity_range, background_disparity, max_slant_deg, motion, duration_s, log_uniform=False
):
    """Draw a background plane: (centre, u, v, lowest and highest plane coordinates seen (m), depth),
    or None when it leaves ``disparity_range`` or does not fill both views at some time.

    Its disparity on the optical axis at mid-sequence is drawn from ``background_disparity``
    (log-uniform when ``log_uniform``), its slant up to ``max_slant_deg``."""
    t_mid = duration_s / 2
    rotation_mid, centre_mid = motion.pose(t_mid)
    if log_uniform:
        disparity = float(np.exp(rng.uniform(*np.log(background_disparity))))
    else:
        disparity = rng.uniform(*background_disparity)
    depth = rig.focal_baseline / disparity
    centre = centre_mid + rotation_mid @ np.array([0.0, 0.0, depth])
    slant = np.deg2rad(rng.uniform(0, max_slant_deg))
    u, v = _plane_axes(rng, rotation_mid, slant)
    normal = np.cross(u, v)
    d_min, d_max = disparity_range
    rays = _corner_rays(rig)
    plane_points = []
    for rotation, camera_centre in _camera_poses(rig, motion, _check_times(duration_s)):
        directions = rays @ rotation.T
        lam = (normal @ (centre - camera_centre)) / (directions @ normal)
        disparities = rig.focal_baseline / lam
        if np.any(lam <= 0) or np.any(disparities < d_min) or np.any(disparities > d_max):
            return None
        offsets = camera_centre + lam[:, None] * directions - centre
        plane_points.append(np.stack([offsets @ u, offsets @ v], axis=1))
    plane_points = np.concatenate(plane_points)
    return centre, u, v, plane_points.min(axis=0), plane_points.max(axis=0), depth


def background_surface(rng, rig, bank, placed) -> PlanarSurface:
    """The textured, unbounded plane of a :func:`place_background` placement (one texel: one pixel)."""
    centre, u, v, low, high, depth = placed
    texel_m = depth / rig.focal_px
    low = low - TEXTURE_MARGIN_TEXELS * texel_m
    high = high + TEXTURE_MARGIN_TEXELS * texel_m
    size = np.ceil((high - low) / texel_m).astype(int) + 1
    texture = bank.texture(int(size[1]), int(size[0]))
    scale = max(1.0, float(max(size)) / (MAX_BACKGROUND_SIDE - 1))
    if scale > 1.0:  # a huge far plane: coarser texels, the same look
        texture = texture[:: int(np.ceil(scale)), :: int(np.ceil(scale))]
        texel_m *= int(np.ceil(scale))
    return PlanarSurface(
        path=SmoothPath.fixed(centre),
        axis_u=u,
        axis_v=v,
        outline=None,
        texture=np.ascontiguousarray(texture),
        texel_m=texel_m,
        texture_origin=-low / texel_m,
    )


def _place_object(rng, rig, planes_cfg, motion_cfg, motion, duration_s):
    """Draw one object; returns (path, u, v, outline, depth) or None when it leaves the disparity range."""
    t_mid = duration_s / 2
    rotation_mid, centre_mid = motion.pose(t_mid)
    disparity = rng.uniform(*planes_cfg.object_disparity_px)
    depth = rig.focal_baseline / disparity
    pixel = np.array([rng.uniform(0, rig.width - 1), rng.uniform(0, rig.height - 1)])
    ray = np.array([(pixel[0] - rig.cx) / rig.focal_px, (pixel[1] - rig.cy) / rig.focal_px, 1.0])
    centre = centre_mid + rotation_mid @ (depth * ray)
    radius_m = rng.uniform(*planes_cfg.object_radius_fraction) * rig.height * depth / rig.focal_px
    outline = random_outline(rng, radius_m, polygon=rng.random() < planes_cfg.polygon_fraction)
    slanted = rng.random() < planes_cfg.slanted_object_fraction
    slant = np.deg2rad(rng.uniform(0, planes_cfg.object_max_slant_deg)) if slanted else 0.0
    u, v = _plane_axes(rng, rotation_mid, slant)
    if rng.random() < motion_cfg.moving_object_fraction:
        speed_m_s = rng.uniform(*motion_cfg.object_speed_px_s) * depth / rig.focal_px
        max_speed = speed_m_s * np.array([1.0, 1.0, 0.0])
        path = SmoothPath.random(rng, max_speed, motion_cfg.motion_period_s, centre, t_mid)
    else:
        path = SmoothPath.fixed(centre)
    d_min, d_max = planes_cfg.disparity_range_px
    corners = outline[:, :1] * u + outline[:, 1:] * v
    for t in _check_times(duration_s):
        rotation, rig_centre = motion.pose(float(t))
        depths = ((path.at(float(t)) + corners - rig_centre) @ rotation)[:, 2]
        if np.any(depths <= 0):
            return None
        disparities = rig.focal_baseline / depths
        if np.any(disparities < d_min) or np.any(disparities > d_max):
            return None
    return path, u, v, outline, depth


def sample(rng: np.random.Generator, rig: StereoRig, config: WholeConfig, duration_s: float) -> Scene:
    """A ``planes`` scene (``config.planes``, ``config.motion``, ``config.appearance``)."""
    bank = TextureBank(rng, config.appearance, bank_side(rig))
    lighting = random_lighting(rng, config.appearance, duration_s)
    return sample_scene(rng, rig, config.planes, config.motion, duration_s, bank, lighting)


def sample_scene(
    rng: np.random.Generator,
    rig: StereoRig,
    planes_cfg: PlanesConfig,
    motion_cfg: MotionConfig,
    duration_s: float,
    bank: TextureBank | None = None,
    lighting: Lighting | None = None,
) -> Scene:
    """Draw a random ``planes`` scene and rig trajectory.

    One texel is one pixel at the depth where a surface is placed, so texture features have the same
    size in the image at every depth. Objects move parallel to the image plane at an image speed drawn
    independently of their depth. ``bank`` defaults to the default appearance's textures, ``lighting``
    to a constant light.

    Raises:
        SceneError: when no placement keeps the disparities in range after many tries.
    """
    if bank is None:
        bank = TextureBank(rng, AppearanceConfig())
    motion = RigTrajectory(
        SmoothPath.random(rng, motion_cfg.ego_speed_mps, motion_cfg.motion_period_s),
        SmoothPath.random(rng, np.deg2rad(motion_cfg.ego_angular_speed_dps), motion_cfg.motion_period_s),
    )
    placed = _try(
        lambda: place_background(
            rng, rig, planes_cfg.disparity_range_px, planes_cfg.background_disparity_px,
            planes_cfg.background_max_slant_deg, motion, duration_s,
        ),
        "the background",
    )  # fmt: skip
    surfaces = [background_surface(rng, rig, bank, placed)]
    num_objects = int(rng.integers(planes_cfg.num_objects[0], planes_cfg.num_objects[1] + 1))
    for index in range(num_objects):
        path, u, v, outline, depth = _try(
            lambda: _place_object(rng, rig, planes_cfg, motion_cfg, motion, duration_s), f"object {index}"
        )
        texel_m = depth / rig.focal_px
        half = int(np.ceil(np.abs(outline).max() / texel_m)) + TEXTURE_MARGIN_TEXELS
        surfaces.append(
            PlanarSurface(
                path=path,
                axis_u=u,
                axis_v=v,
                outline=outline,
                texture=bank.texture(2 * half + 1, 2 * half + 1),
                texel_m=texel_m,
                texture_origin=np.array([half, half], np.float64),
            )
        )
    return Scene(tuple(surfaces), motion, float(duration_s), lighting or Lighting())


def _try(place, what: str):
    for _ in range(PLACEMENT_TRIES):
        placed = place()
        if placed is not None:
            return placed
    raise SceneError(
        f"could not place {what} with its disparities inside planes.disparity_range_px in "
        f"{PLACEMENT_TRIES} tries: widen the range or slow down the motion (motion.ego_speed_mps)"
    )


FAMILY = SceneFamily("planes", PlanesConfig, sample, check)

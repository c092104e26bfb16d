"""Ray casting of scenes: per-pixel depth, visible primitive and intensity for one camera at one time.

The ray through pixel centre ``(x, y)`` has direction ``r = ((x - cx) / f, (y - cy) / f, 1)`` in
camera coordinates, so its parameter at a hit is the depth ``Z`` of the point. Every primitive is
intersected exactly in its own frame (:mod:`evstereo.synthetic.raycast`) inside the image region its
bounding sphere can cover, and the nearest positive hit wins (z-buffer over all primitives): that
is the depth, the ground truth and the visible-point map.

Intensity: the opaque primitives are shaded at the hit through the pixel centre (mip-mapped texture
times the Lambertian shading), then the coverage primitives (thin rods, lattices) are blended on,
farthest first, by the fraction of each pixel's footprint they cover, where they lie in front of
the opaque surface. Last the scene's global gain multiplies the whole image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from evstereo.synthetic import raycast
from evstereo.synthetic.packing import PackedScene, packed_scene
from evstereo.synthetic.rig import StereoRig
from evstereo.synthetic.scene import Scene

NEAR_M = raycast.NEAR_M
# Coverage primitives limit the sub-frame step by the motion of these local points.
_COVERAGE_MARGIN_PX = 2.0


@dataclass(frozen=True)
class View:
    """One camera's image of a scene at one time.

    Attributes:
        intensity: float32 (H, W) linear intensity, or None for a depth-only render; 0 where no surface.
        depth: float64 (H, W) depth Z in metres along the optical axis; inf where no surface.
        surface: int32 (H, W) index of the visible primitive in ``scene.surfaces``; -1 where none.
        rotation, centre: the camera's pose (world from camera, float64 (3, 3) and (3,)).
        t_s: the time, seconds since the sequence start.
    """

    intensity: np.ndarray | None
    depth: np.ndarray
    surface: np.ndarray
    rotation: np.ndarray
    centre: np.ndarray
    t_s: float


def camera_pose(scene: Scene, rig: StereoRig, camera: str, t_s: float) -> tuple[np.ndarray, np.ndarray]:
    """World-from-camera rotation (3, 3) and centre (3,) of ``camera`` (``"left"``/``"right"``) at ``t_s``."""
    rotation, centre = scene.rig_motion.pose(t_s)
    return rotation, centre + rotation @ rig.camera_offset(camera)


def _frames(packed: PackedScene, t_s: float, rotation: np.ndarray, centre: np.ndarray):
    """Per primitive: (P, 4, 3) camera-to-local rotation and camera centre in local coordinates;
    and the primitives' origins in camera coordinates (P, 3)."""
    world_from_local, origins = packed.poses(t_s)
    local_from_world = np.transpose(world_from_local, (0, 2, 1))
    frames = np.empty((len(origins), 4, 3))
    frames[:, :3] = local_from_world @ rotation
    frames[:, 3] = np.einsum("pij,pj->pi", local_from_world, centre - origins)
    return frames, (origins - centre) @ rotation


def _regions(rig: StereoRig, frames: np.ndarray, extents: np.ndarray) -> np.ndarray:
    """(P, 4) ``(y0, y1, x0, x1)``: the image region each primitive can cover (:func:`raycast.bounding_regions`)."""
    regions = np.empty((len(extents), 4), np.int64)
    raycast.bounding_regions(frames, extents, rig.focal_px, rig.cx, rig.cy, rig.width, rig.height, regions)
    return regions


def render_view(scene: Scene, rig: StereoRig, camera: str, t_s: float, with_intensity: bool = True) -> View:
    """Render ``camera`` at time ``t_s`` (intensity only when ``with_intensity``)."""
    packed = packed_scene(scene)
    rotation, centre = camera_pose(scene, rig, camera, t_s)
    frames, origins_camera = _frames(packed, t_s, rotation, centre)
    regions = _regions(rig, frames, packed.extents)
    xn, yn = (a.ravel() for a in rig.normalized_coordinates())
    shape = (rig.height, rig.width)
    depth = np.full(shape, np.inf)
    index = np.full(shape, -1, np.int32)
    depth_opaque = np.full(shape, np.inf)
    index_opaque = np.full(shape, -1, np.int32)
    raycast.cast_rays(
        packed.kinds, packed.shapes, frames, regions, packed.opaque, packed.outline_start,
        packed.outline_count, packed.outline_xy, packed.outline_angle, packed.outline_lookup, packed.outline_grid, xn, yn, depth, index,
        depth_opaque, index_opaque,
    )  # fmt: skip
    intensity = None
    if with_intensity:
        intensity = np.empty(shape, np.float64)
        light = rotation.T @ scene.lighting.direction
        textures = (packed.atlas, packed.levels, packed.tex_offset, packed.tex_height, packed.tex_width)
        raycast.shade_opaque(
            index_opaque, depth_opaque, packed.kinds, packed.shapes, frames, packed.shading, light,
            *textures, packed.tex_map, xn, yn, rig.focal_px, intensity,
        )  # fmt: skip
        coverage = np.flatnonzero(~packed.opaque)
        if coverage.size:
            order = coverage[np.argsort(-origins_camera[coverage, 2], kind="stable")]
            raycast.composite_coverage(
                order, packed.kinds, packed.shapes, frames, regions, packed.shading, light, *textures,
                packed.tex_map, xn, yn, rig.focal_px, rig.cx, rig.cy, depth_opaque, intensity,
            )  # fmt: skip
        intensity = (intensity * np.exp(scene.lighting.log_gain_at(t_s))).astype(np.float32)
    return View(intensity, depth, index, rotation, centre, float(t_s))


def max_displacement(scene: Scene, rig: StereoRig, view: View, camera: str, t1_s: float) -> float:
    """Largest image motion (pixels) from ``view``'s time to ``t1_s`` of the surface points ``view`` sees.

    Each visible point moves rigidly with its primitive and is projected into the camera's pose at
    ``t1_s``: a point seen along ray ``r`` at depth ``Z`` lands at ``Z M_k r + b_k`` in the new camera
    frame, with ``M_k = R1^T T_k R0``, ``b_k = R1^T (C_k(t1) + T_k (c0 - C_k(t0)) - c1)`` and
    ``T_k = R_k(t1) R_k(t0)^T``. Coverage primitives (thin rods, lattices), which may cover no pixel
    centre, add the motion of their end points and corners while they are in view. Returns inf
    when a point would pass behind the camera, 0 when nothing moves or nothing is visible.
    """
    packed = packed_scene(scene)
    rotation1, centre1 = camera_pose(scene, rig, camera, t1_s)
    r0, c0 = packed.poses(view.t_s)
    r1, c1 = packed.poses(t1_s)
    turn = r1 @ np.transpose(r0, (0, 2, 1))
    mixing = rotation1.T @ turn @ view.rotation
    offsets = (c1 + np.einsum("pij,pj->pi", turn, view.centre - c0) - centre1) @ rotation1
    xn, yn = (a.ravel() for a in rig.normalized_coordinates())
    shift = raycast.max_image_shift(view.surface, view.depth, mixing, offsets, xn, yn, rig.focal_px)
    coverage = np.flatnonzero(~packed.opaque)
    if coverage.size and np.isfinite(shift):
        points = packed.coverage_points[coverage]
        before = np.einsum("pij,pkj->pki", r0[coverage], points) + c0[coverage, None]
        after = np.einsum("pij,pkj->pki", r1[coverage], points) + c1[coverage, None]
        shift = max(
            shift, _visible_point_shift(rig, view.rotation, view.centre, rotation1, centre1, before, after)
        )
    return float(shift)


def _visible_point_shift(rig, rotation0, centre0, rotation1, centre1, before, after) -> float:
    """Largest image motion of world points (..., 3) from pose 0 to pose 1, among those in view."""
    p0 = (before - centre0) @ rotation0
    p1 = (after - centre1) @ rotation1
    in_front = (p0[..., 2] > NEAR_M) & (p1[..., 2] > NEAR_M)
    if not in_front.any():
        return 0.0
    x0, y0 = rig.project(p0[in_front])
    x1, y1 = rig.project(p1[in_front])
    margin = _COVERAGE_MARGIN_PX
    seen = np.zeros(len(x0), bool)
    for x, y in ((x0, y0), (x1, y1)):
        seen |= (x > -margin) & (x < rig.width - 1 + margin) & (y > -margin) & (y < rig.height - 1 + margin)
    if not seen.any():
        return 0.0
    return float(np.hypot(x1 - x0, y1 - y0)[seen].max())

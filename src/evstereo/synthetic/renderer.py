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

import cv2
import numpy as np

from evstereo.synthetic import raycast
from evstereo.synthetic.motion import RigTrajectory
from evstereo.synthetic.primitives import NUM_SHAPE_PARAMS, PlanarSurface
from evstereo.synthetic.rig import StereoRig
from evstereo.synthetic.scene import Scene

NEAR_M = raycast.NEAR_M
MAX_MIP_LEVELS = 12
OUTLINE_LOOKUP_BINS = 128
OUTLINE_GRID = 128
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


@dataclass(frozen=True)
class PackedScene:
    """A scene's primitives as arrays for the kernels (built once per scene).

    Attributes:
        kinds: int64 (P,); shapes: float64 (P, S); opaque: bool (P,); shading: float64 (P,).
        extents: float64 (P, 3) half sizes of a local box holding each primitive (inf: unbounded plane).
        outline_*: the star polygons of the planes: start and count per primitive, vertices and their
            diamond angles (:func:`evstereo.synthetic.raycast.diamond_angle`, increasing), and the
            lookup table of :func:`evstereo.synthetic.raycast._inside_star` per primitive, and its
            grid (:func:`outline_grid`).
        position, rotation: float64 (P, 5, 3) path parameters (offset, velocity, amplitude,
            angular frequency, phase); base: float64 (P, 3, 3).
        atlas: float32 (N,) every texture's mip levels; levels: int64 (P,); tex_offset, tex_height,
            tex_width: int64 (P, L); tex_map: float64 (P, 3) ``(1 / texel_m, origin column, origin row)``.
        coverage_points: float64 (P, 5, 3) local points whose motion bounds the sub-frame step of a
            coverage primitive (unused rows repeat the first).
        attached: bool (P,) poses relative to the rig; ground_truth: bool (P,) surfaces with ground truth.
        rig_motion: the scene's rig trajectory (for the attached primitives).
    """

    kinds: np.ndarray
    shapes: np.ndarray
    opaque: np.ndarray
    shading: np.ndarray
    extents: np.ndarray
    outline_start: np.ndarray
    outline_count: np.ndarray
    outline_xy: np.ndarray
    outline_angle: np.ndarray
    outline_lookup: np.ndarray
    outline_grid: np.ndarray
    position: np.ndarray
    rotation: np.ndarray
    base: np.ndarray
    atlas: np.ndarray
    levels: np.ndarray
    tex_offset: np.ndarray
    tex_height: np.ndarray
    tex_width: np.ndarray
    tex_map: np.ndarray
    coverage_points: np.ndarray
    attached: np.ndarray
    ground_truth: np.ndarray
    rig_motion: RigTrajectory

    def poses(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """World-from-local rotations (P, 3, 3) and origins (P, 3) of every primitive at ``t_s``
        (the last few times are remembered: a sub-frame asks for the same times several times)."""
        cache = self.__dict__.setdefault("_pose_cache", {})
        if t_s not in cache:
            if len(cache) >= 8:
                cache.pop(next(iter(cache)))
            rotations = batch_rotation(_path_at(self.rotation, t_s)) @ self.base
            origins = _path_at(self.position, t_s)
            if self.attached.any():  # poses relative to the rig: composed with the rig's pose
                rig_rotation, rig_centre = self.rig_motion.pose(t_s)
                rotations[self.attached] = rig_rotation @ rotations[self.attached]
                origins[self.attached] = rig_centre + origins[self.attached] @ rig_rotation.T
            cache[t_s] = (rotations, origins)
        return cache[t_s]


def _path_at(params: np.ndarray, t_s: float) -> np.ndarray:
    offset, velocity, amplitude, omega, phase = (params[:, i] for i in range(5))
    return offset + velocity * t_s + amplitude * np.sin(omega * t_s + phase)


def batch_rotation(vectors: np.ndarray) -> np.ndarray:
    """Rodrigues' formula for rotation vectors (P, 3): rotations (P, 3, 3)."""
    angles = np.linalg.norm(vectors, axis=1)
    safe = np.where(angles < 1e-12, 1.0, angles)
    k = vectors / safe[:, None]
    hat = np.zeros((len(vectors), 3, 3))
    hat[:, 0, 1], hat[:, 0, 2] = -k[:, 2], k[:, 1]
    hat[:, 1, 0], hat[:, 1, 2] = k[:, 2], -k[:, 0]
    hat[:, 2, 0], hat[:, 2, 1] = -k[:, 1], k[:, 0]
    sine = np.where(angles < 1e-12, 0.0, np.sin(angles))[:, None, None]
    cosine = np.where(angles < 1e-12, 0.0, 1.0 - np.cos(angles))[:, None, None]
    return np.eye(3) + sine * hat + cosine * (hat @ hat)


def mip_levels(texture: np.ndarray) -> list[np.ndarray]:
    """The texture and its 2x area-averaged reductions down to 2 texels on the short side."""
    levels = [np.ascontiguousarray(texture, np.float32)]
    while min(levels[-1].shape) >= 4 and len(levels) < MAX_MIP_LEVELS:
        level = levels[-1]
        padded = np.pad(level, ((0, level.shape[0] % 2), (0, level.shape[1] % 2)), mode="edge")
        levels.append(
            0.25 * (padded[0::2, 0::2] + padded[1::2, 0::2] + padded[0::2, 1::2] + padded[1::2, 1::2])
        )
    return levels


def _path_params(path) -> np.ndarray:
    return np.stack([path.offset, path.velocity, path.amplitude, path.angular_frequency, path.phase])


def _coverage_points(primitive) -> np.ndarray:
    points = np.zeros((5, 3))
    shape = primitive.shape_params()
    if not primitive.coverage:
        return points
    if primitive.kind == raycast.CYLINDER:
        half = shape[1]
        points[:3] = [[0, 0, -half], [0, 0, half], [0, 0, 0]]
        points[3:] = points[0]
    else:
        a, b = shape[0], shape[1]
        points[:] = [[-a, -b, 0], [a, -b, 0], [-a, b, 0], [a, b, 0], [0, 0, 0]]
    return points


def outline_grid(vertices: np.ndarray, half_side: float, size: int) -> np.ndarray:
    """int8 (size, size) cells over ``[-half_side, half_side]^2`` (row: t, column: s) of a polygon:
    :data:`raycast.GRID_INSIDE` for cells wholly inside, ``GRID_OUTSIDE`` wholly outside, and
    ``GRID_EDGE`` for the cells an edge may cross (the cells the edges are drawn through, grown by
    one cell): only those need the exact point-in-polygon test."""
    scale = size / (2 * half_side)
    points = (np.asarray(vertices) + half_side) * scale - 0.5  # cell centres at integers
    fixed = np.round(points * 16).astype(np.int32).reshape(-1, 1, 2)
    inside = np.zeros((size, size), np.uint8)
    cv2.fillPoly(inside, [fixed], 1, cv2.LINE_8, 4)
    edges = np.zeros((size, size), np.uint8)
    cv2.polylines(edges, [fixed], True, 1, 1, cv2.LINE_8, 4)
    edges = cv2.dilate(edges, np.ones((3, 3), np.uint8))
    grid = np.where(inside > 0, raycast.GRID_INSIDE, raycast.GRID_OUTSIDE).astype(np.int8)
    grid[edges > 0] = raycast.GRID_EDGE
    return grid


def pack_scene(scene: Scene) -> PackedScene:
    """The arrays :func:`render_view` and :func:`max_displacement` work on."""
    surfaces = scene.surfaces
    count = len(surfaces)
    outline_start = np.zeros(count, np.int64)
    outline_count = np.zeros(count, np.int64)
    outline_lookup = np.zeros((count, OUTLINE_LOOKUP_BINS), np.int64)
    grids = np.zeros((count, OUTLINE_GRID, OUTLINE_GRID), np.int8)
    outlines, angles = [np.zeros((0, 2))], [np.zeros(0)]
    total = 0
    for k, surface in enumerate(surfaces):
        if isinstance(surface, PlanarSurface) and surface.outline is not None:
            vertices = np.asarray(surface.outline, np.float64)
            diamond = np.array([raycast.diamond_angle(float(x), float(y)) for x, y in vertices])
            order = np.argsort(diamond, kind="stable")
            outline_start[k], outline_count[k] = total, len(vertices)
            outlines.append(vertices[order])
            angles.append(diamond[order])
            bin_starts = 4.0 * np.arange(OUTLINE_LOOKUP_BINS) / OUTLINE_LOOKUP_BINS
            outline_lookup[k] = np.searchsorted(diamond[order], bin_starts, side="left")
            grids[k] = outline_grid(vertices, surface.shape_params()[2], OUTLINE_GRID)
            total += len(vertices)
    pyramids = [mip_levels(surface.texture) for surface in surfaces]
    depth = max((len(p) for p in pyramids), default=1)
    tex_offset = np.zeros((count, depth), np.int64)
    tex_height = np.ones((count, depth), np.int64)
    tex_width = np.ones((count, depth), np.int64)
    pieces, offset = [], 0
    for k, pyramid in enumerate(pyramids):
        for level, image in enumerate(pyramid):
            tex_offset[k, level] = offset
            tex_height[k, level], tex_width[k, level] = image.shape
            pieces.append(image.ravel())
            offset += image.size
    motions = [surface.motion for surface in surfaces]
    return PackedScene(
        kinds=np.array([s.kind for s in surfaces], np.int64),
        shapes=np.array([s.shape_params() for s in surfaces], np.float64).reshape(count, NUM_SHAPE_PARAMS),
        opaque=np.array([not s.coverage for s in surfaces], np.bool_),
        shading=np.array([float(s.shading) for s in surfaces], np.float64),
        extents=np.array([s.half_extents() for s in surfaces], np.float64).reshape(count, 3),
        outline_start=outline_start,
        outline_count=outline_count,
        outline_xy=np.ascontiguousarray(np.concatenate(outlines)),
        outline_angle=np.ascontiguousarray(np.concatenate(angles)),
        outline_lookup=outline_lookup,
        outline_grid=grids,
        position=np.array([_path_params(m.position) for m in motions]).reshape(count, 5, 3),
        rotation=np.array([_path_params(m.rotation) for m in motions]).reshape(count, 5, 3),
        base=np.array([m.base for m in motions], np.float64).reshape(count, 3, 3),
        atlas=np.concatenate(pieces) if pieces else np.zeros(1, np.float32),
        levels=np.array([len(p) for p in pyramids], np.int64),
        tex_offset=tex_offset,
        tex_height=tex_height,
        tex_width=tex_width,
        tex_map=np.array(
            [[1.0 / s.texel_m, s.texture_origin[0], s.texture_origin[1]] for s in surfaces], np.float64
        ).reshape(count, 3),
        coverage_points=np.array([_coverage_points(s) for s in surfaces]).reshape(count, 5, 3),
        attached=np.array([m.attached for m in motions], np.bool_),
        ground_truth=np.array([s.ground_truth for s in surfaces], np.bool_),
        rig_motion=scene.rig_motion,
    )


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
    packed = scene.packed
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
    packed = scene.packed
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

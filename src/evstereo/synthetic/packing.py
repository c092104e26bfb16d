"""A scene's primitives packed into the arrays the ray-casting kernels read, once per scene."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from evstereo.synthetic import raycast
from evstereo.synthetic.motion import RigTrajectory
from evstereo.synthetic.primitives import NUM_SHAPE_PARAMS, PlanarSurface
from evstereo.synthetic.scene import Scene

MAX_MIP_LEVELS = 12
OUTLINE_LOOKUP_BINS = 128
OUTLINE_GRID = 128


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


def packed_scene(scene: Scene) -> PackedScene:
    """``scene`` packed by :func:`pack_scene`, built on first use and kept with the scene."""
    packed = scene.__dict__.get("_packed")
    if packed is None:
        packed = scene.__dict__["_packed"] = pack_scene(scene)
    return packed

"""The shapes a synthetic scene is made of, each rigid, textured and ray-cast exactly.

Every primitive lives in its own **local frame**, which moves rigidly: a local point ``p`` is
``C(t) + R(t) p`` in the world, with ``C(t)`` the position path and ``R(t)`` the orientation
(:class:`RigidMotion`). In its local frame each shape is canonical:

=====================  ===========================================================================
primitive              local shape (metres)
=====================  ===========================================================================
:class:`PlanarSurface` the plane ``z = 0``, optionally bounded by a star-shaped outline in ``(x, y)``
:class:`Ellipsoid`     ``(x/a)^2 + (y/b)^2 + (z/c)^2 = 1`` (a sphere when ``a = b = c``)
:class:`Cylinder`      ``x^2 + y^2 = r^2`` for ``|z| <= h``, closed by flat caps or, for a capsule,
                       by half-spheres; ``thin=True`` renders it by its pixel coverage (rods, poles,
                       wires down to a fraction of a pixel)
:class:`Box`           ``|x| <= a, |y| <= b, |z| <= c``
:class:`HeightField`   ``z = sum_k A_k sin(kx_k x + ky_k y + phase_k)`` over ``|x| <= a, |y| <= b``
:class:`Lattice`       the plane ``z = 0`` over ``|x| <= a, |y| <= b``, holed: material only on bars
                       of width ``bar_x`` every ``pitch_x`` along x and of width ``bar_y`` every
                       ``pitch_y`` along y (fences, grids, railings); rendered by its pixel coverage
=====================  ===========================================================================

**Texture parametrisation** (``(s, t)`` in metres, read at texel ``texture_origin + (s, t) / texel_m``,
column then row): planes, lattices and height fields ``(x, y)``; ellipsoids ``(m phi, m theta)``
with ``phi`` the azimuth about z, ``theta`` the elevation and ``m`` the mean semi-axis; cylinders
``(r phi, z)`` on the side (a capsule's half-spheres continue it), the caps ``(x, y)`` shifted beyond
the side's texture; boxes one ``(u, v)`` square per face, the six side by side in a 3 x 2 layout.

The surface normal used for shading is turned towards the viewer, so open surfaces (planes,
lattices, height fields) are two-sided.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from evstereo.errors import EvstereoError
from evstereo.synthetic.motion import SmoothPath, rotation_matrix

# Kind codes of the ray-casting kernels (raycast.py).
PLANE, ELLIPSOID, CYLINDER, BOX, HEIGHT_FIELD, LATTICE = range(6)
# Cylinder ends.
OPEN, FLAT, ROUND = 0, 1, 2
MAX_WAVES = 4
NUM_SHAPE_PARAMS = 3 + 4 * MAX_WAVES


class PrimitiveError(EvstereoError, ValueError):
    """A primitive with an impossible shape (a non-positive size, a bad outline); the message names it."""


def _positive(owner: str, name: str, value) -> None:
    values = np.atleast_1d(np.asarray(value, np.float64))
    if values.size == 0 or not np.all(np.isfinite(values)) or not np.all(values > 0):
        raise PrimitiveError(f"{owner}.{name} must be > 0, got {value!r}")


@dataclass(frozen=True)
class RigidMotion:
    """Pose of a primitive's local frame: ``R(t) = rotation_matrix(rotation(t)) @ base``, centre ``position(t)``.

    Attributes:
        position: the local origin in the world (m).
        rotation: a rotation vector (rad) applied on top of ``base`` (zero for a primitive that does
            not turn).
        base: float64 (3, 3), the orientation at zero rotation: its columns are the local axes in
            the world.
        attached: the pose is relative to the rig (the left camera's frame) instead of the world:
            the primitive moves with the cameras (a car's hood).
    """

    position: SmoothPath
    rotation: SmoothPath = field(default_factory=lambda: SmoothPath.fixed(np.zeros(3)))
    base: np.ndarray = field(default_factory=lambda: np.eye(3))
    attached: bool = False

    @classmethod
    def fixed(cls, centre, base=None) -> RigidMotion:
        """A primitive standing still at ``centre`` with orientation ``base`` (identity by default)."""
        return cls(SmoothPath.fixed(centre), base=np.eye(3) if base is None else np.asarray(base, np.float64))

    def pose(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """``(R, C)``: world-from-local rotation (3, 3) and origin (3,) at ``t_s``."""
        return rotation_matrix(self.rotation.at(t_s)) @ self.base, self.position.at(t_s)


@dataclass(frozen=True, kw_only=True)
class _Textured:
    """What every primitive carries besides its shape.

    Attributes:
        texture: float32 (h, w) linear intensity (albedo; 1 = white).
        texel_m: side of one texel in metres.
        texture_origin: float64 (2,) texel coordinates (column, row) of ``(s, t) = (0, 0)``.
        shading: 0 (flat, emits its texture) to 1 (fully lit by the scene's light, by orientation).
        ground_truth: False for a surface without ground truth (the disparity of the pixels it
            covers is invalid, 0), as a lidar-based ground truth has none on the car's own hood.
    """

    texture: np.ndarray
    texel_m: float
    texture_origin: np.ndarray
    shading: float = 0.0
    ground_truth: bool = True

    def _check_texture(self, owner: str) -> None:
        if np.ndim(self.texture) != 2 or min(np.shape(self.texture)) < 2:
            raise PrimitiveError(f"{owner}.texture must be a 2-D array of at least 2x2 texels")
        _positive(owner, "texel_m", self.texel_m)
        if not 0 <= self.shading <= 1:
            raise PrimitiveError(f"{owner}.shading must be in [0, 1], got {self.shading!r}")


@dataclass(frozen=True)
class PlanarSurface:
    """A textured plane, optionally bounded by a star-shaped polygon.

    A point ``C(t) + s u + t v`` has plane coordinates ``(s, t)``; the normal is ``u x v``.

    Attributes:
        path: the plane origin ``C(t)`` in the world (m).
        axis_u, axis_v: float64 (3,) orthonormal in-plane directions.
        outline: float64 (K, 2) polygon vertices ``(s, t)`` in metres, sorted by angle about the
            origin, which lies inside; None for an unbounded plane.
        texture, texel_m, texture_origin: see the module docstring.
        spin: rotation vector path (rad) turning the plane about its origin; None: fixed orientation.
        shading: 0 (flat) to 1 (lit by orientation).
    """

    path: SmoothPath
    axis_u: np.ndarray
    axis_v: np.ndarray
    outline: np.ndarray | None
    texture: np.ndarray
    texel_m: float
    texture_origin: np.ndarray
    spin: SmoothPath | None = None
    shading: float = 0.0
    ground_truth: bool = True

    kind = PLANE
    coverage = False

    def __post_init__(self) -> None:
        _Textured._check_texture(self, "PlanarSurface")
        if self.outline is not None and (np.ndim(self.outline) != 2 or len(self.outline) < 3):
            raise PrimitiveError("PlanarSurface.outline must hold at least 3 vertices (K, 2), or be None")

    @functools.cached_property
    def normal(self) -> np.ndarray:
        """float64 (3,) unit normal ``u x v`` (at zero spin)."""
        return np.cross(self.axis_u, self.axis_v)

    @functools.cached_property
    def motion(self) -> RigidMotion:
        base = np.stack([self.axis_u, self.axis_v, self.normal], axis=1)
        spin = SmoothPath.fixed(np.zeros(3)) if self.spin is None else self.spin
        return RigidMotion(self.path, spin, base)

    def shape_params(self) -> np.ndarray:
        """Squared radii of the circles inside and around the outline, and the half side of the square
        that the outline's cell grid covers (quick tests before the exact one)."""
        params = np.zeros(NUM_SHAPE_PARAMS)
        if self.outline is not None:
            a = np.asarray(self.outline, np.float64)
            b = np.roll(a, -1, axis=0)
            edge = b - a
            along = np.clip(-(a * edge).sum(axis=1) / np.maximum((edge * edge).sum(axis=1), 1e-300), 0, 1)
            nearest = a + along[:, None] * edge
            params[0] = (nearest * nearest).sum(axis=1).min()
            params[1] = (a * a).sum(axis=1).max()
            params[2] = 1.01 * float(np.abs(a).max())  # half side of the square of the outline's grid
        return params

    def half_extents(self) -> np.ndarray:
        """Half sizes (3,) of a box about the local origin, along the local axes, holding the whole
        primitive (inf: unbounded)."""
        if self.outline is None:
            return np.full(3, np.inf)
        return np.array([*np.abs(self.outline).max(axis=0), 0.0])


@dataclass(frozen=True, kw_only=True)
class Ellipsoid(_Textured):
    """An ellipsoid of semi-axes ``radii = (a, b, c)`` along the local x, y, z axes."""

    motion: RigidMotion
    radii: tuple[float, float, float]

    kind = ELLIPSOID
    coverage = False

    def __post_init__(self) -> None:
        self._check_texture("Ellipsoid")
        if len(self.radii) != 3:
            raise PrimitiveError(f"Ellipsoid.radii must be three lengths, got {self.radii!r}")
        _positive("Ellipsoid", "radii", self.radii)

    def shape_params(self) -> np.ndarray:
        params = np.zeros(NUM_SHAPE_PARAMS)
        params[:3] = self.radii
        return params

    def half_extents(self) -> np.ndarray:
        return np.asarray(self.radii, np.float64)


@dataclass(frozen=True, kw_only=True)
class Cylinder(_Textured):
    """A cylinder of ``radius`` along the local z axis, ``|z| <= half_length``.

    Attributes:
        ends: ``"flat"`` (caps), ``"round"`` (a capsule: half-spheres beyond ``|z| = half_length``)
            or ``"open"`` (a tube).
        thin: render the intensity by the pixel area the rod covers (anti-aliased down to rods much
            thinner than a pixel) instead of by the ray through the pixel centre; depth and ground
            truth still come from the ray through the centre.
    """

    motion: RigidMotion
    radius: float
    half_length: float
    ends: str = "flat"
    thin: bool = False

    kind = CYLINDER

    def __post_init__(self) -> None:
        self._check_texture("Cylinder")
        _positive("Cylinder", "radius", self.radius)
        _positive("Cylinder", "half_length", self.half_length)
        if self.ends not in _ENDS:
            raise PrimitiveError(f"Cylinder.ends must be one of {tuple(_ENDS)}, got {self.ends!r}")

    @property
    def coverage(self) -> bool:
        return self.thin

    def shape_params(self) -> np.ndarray:
        params = np.zeros(NUM_SHAPE_PARAMS)
        params[:3] = self.radius, self.half_length, _ENDS[self.ends]
        return params

    def half_extents(self) -> np.ndarray:
        return np.array([self.radius, self.radius, self.half_length + self.radius])


_ENDS = {"open": OPEN, "flat": FLAT, "round": ROUND}


@dataclass(frozen=True, kw_only=True)
class Box(_Textured):
    """A box of half-extents ``half_size = (a, b, c)`` along the local axes."""

    motion: RigidMotion
    half_size: tuple[float, float, float]

    kind = BOX
    coverage = False

    def __post_init__(self) -> None:
        self._check_texture("Box")
        if len(self.half_size) != 3:
            raise PrimitiveError(f"Box.half_size must be three lengths, got {self.half_size!r}")
        _positive("Box", "half_size", self.half_size)

    def shape_params(self) -> np.ndarray:
        params = np.zeros(NUM_SHAPE_PARAMS)
        params[:3] = self.half_size
        params[3] = 2 * max(self.half_size)  # side of one face's square in the texture layout
        return params

    def half_extents(self) -> np.ndarray:
        return np.asarray(self.half_size, np.float64)


@dataclass(frozen=True, kw_only=True)
class HeightField(_Textured):
    """A curved sheet (terrain, draped cloth): ``z = sum_k A_k sin(kx_k x + ky_k y + phase_k)``.

    Attributes:
        half_size: ``(a, b)``: the sheet covers ``|x| <= a, |y| <= b``.
        waves: float64 (K, 4) rows ``(A_k, kx_k, ky_k, phase_k)`` (m, rad/m, rad/m, rad), K <= 4.

    The ray caster finds the crossing inside the bracket where a ray enters and leaves the slab
    ``|z| <= sum |A_k|``; a sheet whose slope along some ray exceeds the ray's own (grazing) slope
    could be crossed more than once, so scenes keep ``max_slope`` below the steepest grazing slope
    that a camera sees the sheet under (the scene samplers check it).
    """

    motion: RigidMotion
    half_size: tuple[float, float]
    waves: np.ndarray

    kind = HEIGHT_FIELD
    coverage = False

    def __post_init__(self) -> None:
        self._check_texture("HeightField")
        if len(self.half_size) != 2:
            raise PrimitiveError(f"HeightField.half_size must be two lengths, got {self.half_size!r}")
        _positive("HeightField", "half_size", self.half_size)
        waves = np.asarray(self.waves, np.float64)
        if waves.ndim != 2 or waves.shape[1] != 4 or not 1 <= len(waves) <= MAX_WAVES:
            raise PrimitiveError(f"HeightField.waves must be (K, 4) with 1 <= K <= {MAX_WAVES}")
        if not np.all(np.isfinite(waves)):
            raise PrimitiveError("HeightField.waves must be finite")

    @property
    def amplitude(self) -> float:
        """The largest height: ``sum |A_k|``."""
        return float(np.abs(np.asarray(self.waves)[:, 0]).sum())

    @property
    def max_slope(self) -> float:
        """An upper bound of ``|grad z|``: ``sum |A_k| |k_k|``."""
        waves = np.asarray(self.waves)
        return float((np.abs(waves[:, 0]) * np.hypot(waves[:, 1], waves[:, 2])).sum())

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """``z`` of the sheet at local ``(x, y)``."""
        waves = np.asarray(self.waves)
        return sum(a * np.sin(kx * np.asarray(x) + ky * np.asarray(y) + phase) for a, kx, ky, phase in waves)

    def shape_params(self) -> np.ndarray:
        params = np.zeros(NUM_SHAPE_PARAMS)
        params[:3] = *self.half_size, self.amplitude
        waves = np.asarray(self.waves, np.float64)
        params[3 : 3 + waves.size] = waves.ravel()
        return params

    def half_extents(self) -> np.ndarray:
        return np.array([*self.half_size, self.amplitude])


@dataclass(frozen=True, kw_only=True)
class Lattice(_Textured):
    """A flat rectangle of bars with holes: ``|x| <= a, |y| <= b`` of the local plane ``z = 0``.

    Bars of width ``bar_x`` repeat every ``pitch_x`` along x starting at ``x = -a`` (vertical bars
    of a fence), bars of width ``bar_y`` every ``pitch_y`` along y starting at ``y = -b`` (rails);
    ``pitch_y = 0`` leaves out the rails (a picket fence), and a pitch of ``2 a - bar_x`` gives
    bars at both edges only. Rendered by the exact fraction of each pixel's footprint that bars
    cover; depth and ground truth are those of the ray through the pixel centre (a hole shows what
    is behind).
    """

    motion: RigidMotion
    half_size: tuple[float, float]
    pitch_x: float
    bar_x: float
    pitch_y: float = 0.0
    bar_y: float = 0.0

    kind = LATTICE
    coverage = True

    def __post_init__(self) -> None:
        self._check_texture("Lattice")
        if len(self.half_size) != 2:
            raise PrimitiveError(f"Lattice.half_size must be two lengths, got {self.half_size!r}")
        _positive("Lattice", "half_size", self.half_size)
        _positive("Lattice", "pitch_x", self.pitch_x)
        _positive("Lattice", "bar_x", self.bar_x)
        if self.bar_x > self.pitch_x:
            raise PrimitiveError(f"Lattice.bar_x ({self.bar_x}) must not exceed pitch_x ({self.pitch_x})")
        if self.pitch_y != 0.0 or self.bar_y != 0.0:
            _positive("Lattice", "pitch_y", self.pitch_y)
            _positive("Lattice", "bar_y", self.bar_y)
            if self.bar_y > self.pitch_y:
                raise PrimitiveError(f"Lattice.bar_y ({self.bar_y}) must not exceed pitch_y ({self.pitch_y})")

    def shape_params(self) -> np.ndarray:
        params = np.zeros(NUM_SHAPE_PARAMS)
        params[:6] = *self.half_size, self.pitch_x, self.bar_x, self.pitch_y, self.bar_y
        return params

    def half_extents(self) -> np.ndarray:
        return np.array([*self.half_size, 0.0])


Primitive = PlanarSurface | Ellipsoid | Cylinder | Box | HeightField | Lattice


def inside_star_polygon(vertices: np.ndarray, s: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Point-in-polygon test for a polygon that is star-shaped about the origin.

    Args:
        vertices: (K, 2) sorted by increasing angle ``atan2(t, s)`` in (-pi, pi].
        s, t: coordinates of the points, arrays of one shape.

    Returns:
        bool array of that shape: inside or on the boundary.
    """
    angles = np.arctan2(vertices[:, 1], vertices[:, 0])
    after = np.searchsorted(angles, np.arctan2(t, s)) % len(vertices)
    before = (after - 1) % len(vertices)
    a, b = vertices[before], vertices[after]
    cross = (b[..., 0] - a[..., 0]) * (t - a[..., 1]) - (b[..., 1] - a[..., 1]) * (s - a[..., 0])
    return cross >= 0

"""Numba kernels of the ray caster: intersections per primitive kind, z-buffers, shading, coverage.

Rays start at the camera centre and go through pixel centres: in camera coordinates the ray of
pixel ``(x, y)`` is ``lam * (xn[x], yn[y], 1)``, so the ray parameter ``lam`` is the depth ``Z``.
Each primitive ``k`` is given, for the camera and time being rendered, as ``frames[k]``: rows 0-2
are the rotation ``M`` from camera to local coordinates, row 3 the camera centre ``o`` in local
coordinates, so the ray in local coordinates is ``o + lam * M (xn, yn, 1)``. Shapes are described
by ``shapes[k]`` (see :mod:`evstereo.synthetic.primitives`).

Two z-buffers come out of :func:`cast_rays`: over all primitives (ground truth, the visible-point
map) and over the opaque ones only (what the coverage primitives, rods and lattices, are then
blended onto by :func:`composite_coverage`).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from evstereo.synthetic.primitives import BOX, CYLINDER, ELLIPSOID, FLAT, HEIGHT_FIELD, LATTICE, PLANE, ROUND

NEAR_M = 1e-6
# Shading of a lit surface: ambient light plus a Lambertian term.
AMBIENT = 0.3
# The smallest |n . r| used to estimate a texture footprint (grazing views).
MIN_FOOTPRINT_COS = 0.05
HEIGHT_FIELD_ITERATIONS = 40
# States of the cells of a plane's outline grid.
GRID_OUTSIDE, GRID_INSIDE, GRID_EDGE = 0, 1, 2

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")
# Called per pixel: inlined, so that no array changes hands (and is reference-counted) per pixel.
_inline = numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")


@_inline
def diamond_angle(x, y):
    """A cheap stand-in for the polar angle: increases with it from 0 (direction +x) to 4 (a full turn)."""
    if y >= 0:
        return y / (x + y) if x >= 0 else 1.0 - x / (y - x)
    return 2.0 - y / (-x - y) if x < 0 else 3.0 + x / (x - y)


@_inline
def _inside_star(px, py, vertices, angles, lookup):
    """Whether local ``(px, py)`` lies inside a star polygon.

    ``vertices`` (K, 2) are sorted by :func:`diamond_angle` ``angles``; ``lookup[b]`` is the number of
    vertices whose angle is below ``4 b / len(lookup)``, so the edge holding the point's direction
    is found without a search.
    """
    count = len(angles)
    angle = diamond_angle(px, py) if (px != 0.0 or py != 0.0) else 0.0
    bins = len(lookup)
    after = lookup[min(int(angle * bins / 4.0), bins - 1)]
    while after < count and angles[after] < angle:
        after += 1
    before = after - 1 if after > 0 else count - 1
    if after == count:
        after = 0
    ax, ay = vertices[before, 0], vertices[before, 1]
    bx, by = vertices[after, 0], vertices[after, 1]
    return (bx - ax) * (py - ay) - (by - ay) * (px - ax) >= 0


@_inline
def _hit_plane(o0, o1, o2, d0, d1, d2, shape, vertices, angles, lookup, grid):
    lam = -o2 / d2
    if not lam > NEAR_M:  # behind, or parallel (inf or nan)
        return np.inf
    if len(angles) == 0:
        return lam
    px, py = o0 + lam * d0, o1 + lam * d1
    # The cell of the outline's grid (OUTSIDE / INSIDE / EDGE); only a cell the outline crosses
    # needs the exact test.
    size = grid.shape[0]
    column = int(math.floor((px + shape[2]) * size / (2 * shape[2])))
    row = int(math.floor((py + shape[2]) * size / (2 * shape[2])))
    if column < 0 or row < 0 or column >= size or row >= size:
        return np.inf
    cell = grid[row, column]
    if cell == GRID_INSIDE or (cell == GRID_EDGE and _inside_star(px, py, vertices, angles, lookup)):
        return lam
    return np.inf


@_inline
def _sphere_roots(o0, o1, o2, d0, d1, d2, radius):
    a = d0 * d0 + d1 * d1 + d2 * d2
    b = o0 * d0 + o1 * d1 + o2 * d2
    c = o0 * o0 + o1 * o1 + o2 * o2 - radius * radius
    disc = b * b - a * c
    if disc < 0.0 or a == 0.0:
        return np.inf, np.inf
    root = math.sqrt(disc)
    return (-b - root) / a, (-b + root) / a


@_inline
def _hit_ellipsoid(o0, o1, o2, d0, d1, d2, shape):
    a, b, c = shape[0], shape[1], shape[2]
    l1, l2 = _sphere_roots(o0 / a, o1 / b, o2 / c, d0 / a, d1 / b, d2 / c, 1.0)
    if l1 > NEAR_M:
        return l1
    if NEAR_M < l2 < np.inf:
        return l2
    return np.inf


@_inline
def _hit_cylinder(o0, o1, o2, d0, d1, d2, shape):
    radius, half, ends = shape[0], shape[1], int(shape[2])
    best = np.inf
    a = d0 * d0 + d1 * d1
    if a > 0.0:
        b = o0 * d0 + o1 * d1
        c = o0 * o0 + o1 * o1 - radius * radius
        disc = b * b - a * c
        if disc >= 0.0:
            root = math.sqrt(disc)
            lam = (-b - root) / a
            if NEAR_M < lam < best and abs(o2 + lam * d2) <= half:
                best = lam
            lam = (-b + root) / a
            if NEAR_M < lam < best and abs(o2 + lam * d2) <= half:
                best = lam
    if ends == FLAT and d2 != 0.0:
        for side in (1.0, -1.0):
            lam = (side * half - o2) / d2
            if NEAR_M < lam < best:
                x = o0 + lam * d0
                y = o1 + lam * d1
                if x * x + y * y <= radius * radius:
                    best = lam
    elif ends == ROUND:
        for side in (1.0, -1.0):
            l1, l2 = _sphere_roots(o0, o1, o2 - side * half, d0, d1, d2, radius)
            for lam in (l1, l2):
                if NEAR_M < lam < best and side * (o2 + lam * d2) >= half:
                    best = lam
    return best


@_inline
def _slab(o0, o1, o2, d0, d1, d2, h0, h1, h2):
    """Entry and exit ray parameters of the box ``|p_i| <= h_i`` (entry > exit: missed)."""
    t_in, t_out = -np.inf, np.inf
    for o, d, half in ((o0, d0, h0), (o1, d1, h1), (o2, d2, h2)):
        if d == 0.0:
            if abs(o) > half:
                return np.inf, -np.inf
            continue
        t1 = (-half - o) / d
        t2 = (half - o) / d
        if t1 > t2:
            t1, t2 = t2, t1
        t_in = max(t_in, t1)
        t_out = min(t_out, t2)
    return t_in, t_out


@_inline
def _hit_box(o0, o1, o2, d0, d1, d2, shape):
    t_in, t_out = _slab(o0, o1, o2, d0, d1, d2, shape[0], shape[1], shape[2])
    if t_in > t_out or t_out <= NEAR_M:
        return np.inf
    return t_in if t_in > NEAR_M else t_out


@_inline
def _height(shape, x, y):
    """Height ``z`` and its gradient at local ``(x, y)`` of a height field."""
    z = gx = gy = 0.0
    for k in range(4):
        amplitude = shape[3 + 4 * k]
        if amplitude == 0.0:
            continue
        kx, ky = shape[4 + 4 * k], shape[5 + 4 * k]
        phase = kx * x + ky * y + shape[6 + 4 * k]
        z += amplitude * math.sin(phase)
        slope = amplitude * math.cos(phase)
        gx += slope * kx
        gy += slope * ky
    return z, gx, gy


@_inline
def _hit_height_field(o0, o1, o2, d0, d1, d2, shape):
    t_in, t_out = _slab(o0, o1, o2, d0, d1, d2, shape[0], shape[1], shape[2] * (1 + 1e-9) + 1e-12)
    if t_in > t_out or t_out <= NEAR_M:
        return np.inf
    lo, hi = max(t_in, NEAR_M), t_out
    z, _, _ = _height(shape, o0 + lo * d0, o1 + lo * d1)
    g_lo = o2 + lo * d2 - z
    z, _, _ = _height(shape, o0 + hi * d0, o1 + hi * d1)
    g_hi = o2 + hi * d2 - z
    if g_lo == 0.0:
        return lo
    if g_lo * g_hi > 0.0:
        return np.inf
    lam = lo + (hi - lo) * g_lo / (g_lo - g_hi)
    for _ in range(HEIGHT_FIELD_ITERATIONS):  # Newton's method, bisection when it leaves the bracket
        z, gx, gy = _height(shape, o0 + lam * d0, o1 + lam * d1)
        g = o2 + lam * d2 - z
        if g == 0.0:
            return lam
        if (g > 0.0) == (g_lo > 0.0):
            lo, g_lo = lam, g
        else:
            hi = lam
        slope = d2 - gx * d0 - gy * d1
        step = lam - g / slope if slope != 0.0 else lo
        if not lo < step < hi:
            step = 0.5 * (lo + hi)
        if abs(step - lam) <= 1e-13 * max(1.0, lam):
            return step
        lam = step
    return lam


@_inline
def _on_bar(x, y, shape):
    a, b, pitch_x, bar_x, pitch_y, bar_y = shape[0], shape[1], shape[2], shape[3], shape[4], shape[5]
    if abs(x) > a or abs(y) > b:
        return False
    if (x + a) % pitch_x < bar_x:
        return True
    return pitch_y > 0.0 and (y + b) % pitch_y < bar_y


@_inline
def _hit_lattice(o0, o1, o2, d0, d1, d2, shape):
    if d2 == 0.0:
        return np.inf
    lam = -o2 / d2
    if lam <= NEAR_M or not _on_bar(o0 + lam * d0, o1 + lam * d1, shape):
        return np.inf
    return lam


def _region_caster(hit):
    """A kernel casting the rays of one primitive's image region with ``hit``, updating a z-buffer.

    One compiled loop per primitive kind: the intersection is inlined into its loop, and nothing but
    numbers is passed per pixel.
    """

    @_jit
    def cast(frame, rect, shape, vertices, angles, lookup, grid, k, xn, yn, depth, index):
        m00, m01, m02 = frame[0, 0], frame[0, 1], frame[0, 2]
        m10, m11, m12 = frame[1, 0], frame[1, 1], frame[1, 2]
        m20, m21, m22 = frame[2, 0], frame[2, 1], frame[2, 2]
        o0, o1, o2 = frame[3, 0], frame[3, 1], frame[3, 2]
        for y in range(rect[0], rect[1]):
            v = yn[y]
            for x in range(rect[2], rect[3]):
                u = xn[x]
                d0 = m00 * u + m01 * v + m02
                d1 = m10 * u + m11 * v + m12
                d2 = m20 * u + m21 * v + m22
                lam = hit(o0, o1, o2, d0, d1, d2, shape, vertices, angles, lookup, grid)
                if lam < depth[y, x]:
                    depth[y, x] = lam
                    index[y, x] = k

    return cast


@_inline
def _plane_hit(o0, o1, o2, d0, d1, d2, shape, vertices, angles, lookup, grid):
    return _hit_plane(o0, o1, o2, d0, d1, d2, shape, vertices, angles, lookup, grid)


@_inline
def _ellipsoid_hit(o0, o1, o2, d0, d1, d2, shape, vertices, angles, lookup, grid):
    return _hit_ellipsoid(o0, o1, o2, d0, d1, d2, shape)


@_inline
def _cylinder_hit(o0, o1, o2, d0, d1, d2, shape, vertices, angles, lookup, grid):
    return _hit_cylinder(o0, o1, o2, d0, d1, d2, shape)


@_inline
def _box_hit(o0, o1, o2, d0, d1, d2, shape, vertices, angles, lookup, grid):
    return _hit_box(o0, o1, o2, d0, d1, d2, shape)


@_inline
def _height_field_hit(o0, o1, o2, d0, d1, d2, shape, vertices, angles, lookup, grid):
    return _hit_height_field(o0, o1, o2, d0, d1, d2, shape)


@_inline
def _lattice_hit(o0, o1, o2, d0, d1, d2, shape, vertices, angles, lookup, grid):
    return _hit_lattice(o0, o1, o2, d0, d1, d2, shape)


_cast_plane = _region_caster(_plane_hit)
_cast_ellipsoid = _region_caster(_ellipsoid_hit)
_cast_cylinder = _region_caster(_cylinder_hit)
_cast_box = _region_caster(_box_hit)
_cast_height_field = _region_caster(_height_field_hit)
_cast_lattice = _region_caster(_lattice_hit)


@_jit
def _cast_primitive(kind, frame, rect, shape, vertices, angles, lookup, grid, k, xn, yn, depth, index):
    if kind == PLANE:
        _cast_plane(frame, rect, shape, vertices, angles, lookup, grid, k, xn, yn, depth, index)
    elif kind == ELLIPSOID:
        _cast_ellipsoid(frame, rect, shape, vertices, angles, lookup, grid, k, xn, yn, depth, index)
    elif kind == CYLINDER:
        _cast_cylinder(frame, rect, shape, vertices, angles, lookup, grid, k, xn, yn, depth, index)
    elif kind == BOX:
        _cast_box(frame, rect, shape, vertices, angles, lookup, grid, k, xn, yn, depth, index)
    elif kind == HEIGHT_FIELD:
        _cast_height_field(frame, rect, shape, vertices, angles, lookup, grid, k, xn, yn, depth, index)
    elif kind == LATTICE:
        _cast_lattice(frame, rect, shape, vertices, angles, lookup, grid, k, xn, yn, depth, index)


@_jit
def cast_rays(
    kinds, shapes, frames, rects, opaque, outline_start, outline_count, outline_xy, outline_angle,
    outline_lookup, outline_grid, xn, yn, depth_all, index_all, depth_opaque, index_opaque,
):  # fmt: skip
    """Nearest hit per pixel over the opaque primitives, then over all (buffers filled in place).

    Args:
        kinds: int64 (P,); shapes: float64 (P, S); frames: float64 (P, 4, 3) (module docstring);
        rects: int64 (P, 4) ``(y0, y1, x0, x1)`` image region each primitive can cover;
        opaque: bool (P,) False for coverage primitives; outline_*: star polygons of planes
            (:func:`_inside_star`);
        xn: float64 (W,), yn: float64 (H,) normalised pixel coordinates.
        depth_*: float64 (H, W) filled with inf, index_*: int32 (H, W) filled with -1.
    """
    for layer in range(2):
        if layer == 1:
            depth_all[:] = depth_opaque
            index_all[:] = index_opaque
        depth = depth_opaque if layer == 0 else depth_all
        index = index_opaque if layer == 0 else index_all
        for k in range(len(kinds)):
            if opaque[k] != (layer == 0):
                continue
            start, count = outline_start[k], outline_count[k]
            _cast_primitive(
                kinds[k], frames[k], rects[k], shapes[k], outline_xy[start : start + count],
                outline_angle[start : start + count], outline_lookup[k], outline_grid[k], k, xn, yn, depth, index,
            )  # fmt: skip


@_inline
def _bilinear(atlas, offset, height, width, col, row):
    col = min(max(col, 0.0), width - 1.0)
    row = min(max(row, 0.0), height - 1.0)
    c0 = min(int(col), width - 2)
    r0 = min(int(row), height - 2)
    fc = col - c0
    fr = row - r0
    i = offset + r0 * width + c0
    top = atlas[i] * (1 - fc) + atlas[i + 1] * fc
    bottom = atlas[i + width] * (1 - fc) + atlas[i + width + 1] * fc
    return top * (1 - fr) + bottom * fr


@_inline
def _sample(atlas, levels, offsets, heights, widths, tex_map, s, t, texels_per_pixel):
    """Trilinear (mip-mapped) texture value at ``(s, t)`` (metres) of one primitive's texture.

    ``offsets, heights, widths``: (L,) of its mip levels; ``tex_map``: (3,) ``(1 / texel, col0, row0)``.
    """
    col = s * tex_map[0] + tex_map[1]
    row = t * tex_map[0] + tex_map[2]
    top = levels - 1
    level = math.log2(texels_per_pixel) if texels_per_pixel > 1.0 else 0.0
    if level > top:
        level = float(top)
    low = int(level)
    weight = level - low
    scale = math.ldexp(1.0, -low)
    high = low + 1 if low < top else top
    half = scale * 0.5 if high > low else scale
    return (1.0 - weight) * _bilinear(
        atlas, offsets[low], heights[low], widths[low], (col + 0.5) * scale - 0.5, (row + 0.5) * scale - 0.5
    ) + weight * _bilinear(
        atlas, offsets[high], heights[high], widths[high], (col + 0.5) * half - 0.5, (row + 0.5) * half - 0.5
    )


@_inline
def _lambert(shading, nx, ny, nz, light):
    """Shading factor of a surface whose normal (camera frame, facing the viewer) is n."""
    if shading == 0.0:
        return 1.0
    norm = math.sqrt(nx * nx + ny * ny + nz * nz)
    if norm == 0.0:
        return 1.0
    cosine = max(0.0, (nx * light[0] + ny * light[1] + nz * light[2]) / norm)
    return 1.0 - shading + shading * (AMBIENT + (1.0 - AMBIENT) * cosine)


@_jit
def shade_opaque(
    index, depth, kinds, shapes, frames, shading, light, atlas, levels, tex_offset, tex_height,
    tex_width, tex_map, xn, yn, focal, intensity,
):  # fmt: skip
    """Linear intensity of the opaque layer: texture times shading, 0 where nothing is hit.

    ``light``: float64 (3,) unit direction towards the light, camera frame. Per pixel only numbers
    are read from the per-primitive arrays (no array views are made).
    """
    lx, ly, lz = light[0], light[1], light[2]
    height, width = index.shape
    for y in range(height):
        v = yn[y]
        for x in range(width):
            k = index[y, x]
            if k < 0:
                intensity[y, x] = 0.0
                continue
            u = xn[x]
            lam = depth[y, x]
            m00, m01, m02 = frames[k, 0, 0], frames[k, 0, 1], frames[k, 0, 2]
            m10, m11, m12 = frames[k, 1, 0], frames[k, 1, 1], frames[k, 1, 2]
            m20, m21, m22 = frames[k, 2, 0], frames[k, 2, 1], frames[k, 2, 2]
            p0 = frames[k, 3, 0] + lam * (m00 * u + m01 * v + m02)
            p1 = frames[k, 3, 1] + lam * (m10 * u + m11 * v + m12)
            p2 = frames[k, 3, 2] + lam * (m20 * u + m21 * v + m22)
            s, t, nx, ny, nz = _surface_of(kinds[k], p0, p1, p2, shapes, k)
            # The normal in camera coordinates (camera = M^T local), turned towards the viewer.
            cx = m00 * nx + m10 * ny + m20 * nz
            cy = m01 * nx + m11 * ny + m21 * nz
            cz = m02 * nx + m12 * ny + m22 * nz
            along = cx * u + cy * v + cz
            if along > 0:
                cx, cy, cz, along = -cx, -cy, -cz, -along
            # A pixel covers lam^2 / (f^2 |n . r|) of the surface (r = (xn, yn, 1), n a unit normal).
            norm = math.sqrt(cx * cx + cy * cy + cz * cz)
            facing = max(-along / norm, MIN_FOOTPRINT_COS) if norm > 0 else 1.0
            texels = lam / (focal * math.sqrt(facing)) * tex_map[k, 0]
            value = _sample_of(atlas, levels, tex_offset, tex_height, tex_width, tex_map, k, s, t, texels)
            w = shading[k]
            if w > 0.0 and norm > 0.0:
                cosine = max(0.0, (cx * lx + cy * ly + cz * lz) / norm)
                value *= 1.0 - w + w * (AMBIENT + (1.0 - AMBIENT) * cosine)
            intensity[y, x] = value


@_inline
def _surface_of(kind, p0, p1, p2, shapes, k):
    """Texture coordinates ``(s, t)`` and the outward (unnormalised) normal at local point ``p`` of
    primitive ``k`` (its row of ``shapes`` read element by element)."""
    if kind == ELLIPSOID:
        a, b, c = shapes[k, 0], shapes[k, 1], shapes[k, 2]
        mean = (a + b + c) / 3.0
        s = mean * math.atan2(p1 / b, p0 / a)
        t = mean * math.asin(min(1.0, max(-1.0, p2 / c)))
        return s, t, p0 / (a * a), p1 / (b * b), p2 / (c * c)
    if kind == CYLINDER:
        radius, half, ends = shapes[k, 0], shapes[k, 1], int(shapes[k, 2])
        if abs(p2) <= half:
            return radius * math.atan2(p1, p0), p2, p0, p1, 0.0
        side = 1.0 if p2 > 0 else -1.0
        if ends == ROUND:
            return radius * math.atan2(p1, p0), p2, p0, p1, p2 - side * half
        return p0, p1 + side * (half + 2 * radius), 0.0, 0.0, side
    if kind == BOX:
        r0, r1, r2 = abs(p0) / shapes[k, 0], abs(p1) / shapes[k, 1], abs(p2) / shapes[k, 2]
        cell = shapes[k, 3]
        if r0 >= r1 and r0 >= r2:
            sign = 1.0 if p0 > 0 else -1.0
            face, u, v, n0, n1, n2 = (1 if p0 > 0 else 0), p1, p2, sign, 0.0, 0.0
        elif r1 >= r2:
            sign = 1.0 if p1 > 0 else -1.0
            face, u, v, n0, n1, n2 = (3 if p1 > 0 else 2), p0, p2, 0.0, sign, 0.0
        else:
            sign = 1.0 if p2 > 0 else -1.0
            face, u, v, n0, n1, n2 = (5 if p2 > 0 else 4), p0, p1, 0.0, 0.0, sign
        return u + (face % 3 - 1) * cell, v + (face // 3 - 0.5) * cell, n0, n1, n2
    if kind == HEIGHT_FIELD:
        gx = gy = 0.0
        for w in range(4):
            amplitude = shapes[k, 3 + 4 * w]
            if amplitude == 0.0:
                continue
            kx, ky = shapes[k, 4 + 4 * w], shapes[k, 5 + 4 * w]
            slope = amplitude * math.cos(kx * p0 + ky * p1 + shapes[k, 6 + 4 * w])
            gx += slope * kx
            gy += slope * ky
        return p0, p1, -gx, -gy, 1.0
    return p0, p1, 0.0, 0.0, 1.0  # planes and lattices


@_inline
def _sample_of(atlas, levels, tex_offset, tex_height, tex_width, tex_map, k, s, t, texels_per_pixel):
    """Trilinear (mip-mapped) texture value of primitive ``k`` at ``(s, t)`` (metres); ``levels``,
    ``tex_*`` (P, L) and ``tex_map`` (P, 3) ``(1 / texel, col0, row0)`` are read element by element."""
    col = s * tex_map[k, 0] + tex_map[k, 1]
    row = t * tex_map[k, 0] + tex_map[k, 2]
    top = levels[k] - 1
    level = math.log2(texels_per_pixel) if texels_per_pixel > 1.0 else 0.0
    if level > top:
        level = float(top)
    low = int(level)
    weight = level - low
    scale = math.ldexp(1.0, -low)
    high = low + 1 if low < top else top
    half = scale * 0.5 if high > low else scale
    return (1.0 - weight) * _bilinear(
        atlas, tex_offset[k, low], tex_height[k, low], tex_width[k, low],
        (col + 0.5) * scale - 0.5, (row + 0.5) * scale - 0.5,
    ) + weight * _bilinear(
        atlas, tex_offset[k, high], tex_height[k, high], tex_width[k, high],
        (col + 0.5) * half - 0.5, (row + 0.5) * half - 0.5,
    )  # fmt: skip


@_inline
def _periodic_measure(x0, x1, half, pitch, bar):
    """Bar length (width ``bar`` every ``pitch`` from ``-half``) in ``[x0, x1]`` within ``|x| <= half``,
    and the length of ``[x0, x1]`` within ``|x| <= half``."""
    x0 = max(x0, -half)
    x1 = min(x1, half)
    if x1 <= x0:
        return 0.0, 0.0
    u1, u0 = x1 + half, x0 + half
    upper = math.floor(u1 / pitch) * bar + min(u1 % pitch, bar)
    lower = math.floor(u0 / pitch) * bar + min(u0 % pitch, bar)
    return upper - lower, x1 - x0


@_inline
def lattice_coverage(p0, p1, extent_s, extent_t, shape):
    """Fraction of the footprint box ``p +- extent / 2`` (local plane) covered by the lattice's bars."""
    a, b, pitch_x, bar_x, pitch_y, bar_y = shape[0], shape[1], shape[2], shape[3], shape[4], shape[5]
    on_x, length_x = _periodic_measure(p0 - extent_s / 2, p0 + extent_s / 2, a, pitch_x, bar_x)
    if pitch_y > 0:
        on_y, length_y = _periodic_measure(p1 - extent_t / 2, p1 + extent_t / 2, b, pitch_y, bar_y)
    else:
        on_y, length_y = 0.0, max(0.0, min(p1 + extent_t / 2, b) - max(p1 - extent_t / 2, -b))
    material = length_x * length_y - (length_x - on_x) * (length_y - on_y)
    return material / (extent_s * extent_t)


@_inline
def _overlap(a0, a1, b0, b1):
    return max(0.0, min(a1, b1) - max(a0, b0))


@_jit
def composite_coverage(
    order,
    kinds,
    shapes,
    frames,
    rects,
    shading,
    light,
    atlas,
    levels,
    tex_offset,
    tex_height,
    tex_width,
    tex_map,
    xn,
    yn,
    focal,
    cx_px,
    cy_px,
    depth_opaque,
    intensity,
):
    """Blend the coverage primitives (``order``: their indices, farthest first) onto ``intensity``.

    A pixel takes ``c * I_primitive + (1 - c) * I`` where the primitive covers the fraction ``c`` of
    its footprint and lies in front of the opaque surface seen through the pixel centre.
    """
    for k in order:
        if kinds[k] == LATTICE:
            _composite_lattice(
                shapes[k],
                frames[k],
                rects[k],
                shading[k],
                light,
                atlas,
                levels[k],
                tex_offset[k],
                tex_height[k],
                tex_width[k],
                tex_map[k],
                xn,
                yn,
                focal,
                depth_opaque,
                intensity,
            )
        else:
            _composite_rod(
                shapes[k],
                frames[k],
                shading[k],
                light,
                atlas,
                levels[k],
                tex_offset[k],
                tex_height[k],
                tex_width[k],
                tex_map[k],
                focal,
                cx_px,
                cy_px,
                depth_opaque,
                intensity,
            )


@_jit
def _composite_lattice(
    shape,
    f,
    rect,
    shading,
    light,
    atlas,
    levels,
    offsets,
    heights,
    widths,
    tex_map,
    xn,
    yn,
    focal,
    depth_opaque,
    intensity,
):
    o0, o1, o2 = f[3, 0], f[3, 1], f[3, 2]
    # The normal that faces the camera, in camera coordinates: the local z axis, signed.
    side = 1.0 if o2 > 0 else -1.0
    nx, ny, nz = side * f[2, 0], side * f[2, 1], side * f[2, 2]
    lit = _lambert(shading, nx, ny, nz, light)
    for y in range(rect[0], rect[1]):
        v = yn[y]
        for x in range(rect[2], rect[3]):
            u = xn[x]
            d0 = f[0, 0] * u + f[0, 1] * v + f[0, 2]
            d1 = f[1, 0] * u + f[1, 1] * v + f[1, 2]
            d2 = f[2, 0] * u + f[2, 1] * v + f[2, 2]
            if d2 == 0.0:
                continue
            lam = -o2 / d2
            if lam <= NEAR_M or lam >= depth_opaque[y, x]:
                continue
            p0, p1 = o0 + lam * d0, o1 + lam * d1
            # Derivatives of the hit point along the image axes (one pixel is 1 / focal in xn and yn).
            ds_dx = lam * (f[0, 0] - d0 * f[2, 0] / d2) / focal
            ds_dy = lam * (f[0, 1] - d0 * f[2, 1] / d2) / focal
            dt_dx = lam * (f[1, 0] - d1 * f[2, 0] / d2) / focal
            dt_dy = lam * (f[1, 1] - d1 * f[2, 1] / d2) / focal
            extent_s = max(abs(ds_dx) + abs(ds_dy), 1e-12)
            extent_t = max(abs(dt_dx) + abs(dt_dy), 1e-12)
            if abs(p0) > shape[0] + extent_s or abs(p1) > shape[1] + extent_t:
                continue
            cover = lattice_coverage(p0, p1, extent_s, extent_t, shape)
            if cover <= 0.0:
                continue
            texels = max(extent_s, extent_t) * tex_map[0]
            value = _sample(atlas, levels, offsets, heights, widths, tex_map, p0, p1, texels) * lit
            intensity[y, x] = cover * value + (1.0 - cover) * intensity[y, x]


@_jit
def _composite_rod(
    shape,
    f,
    shading,
    light,
    atlas,
    levels,
    offsets,
    heights,
    widths,
    tex_map,
    focal,
    cx_px,
    cy_px,
    depth_opaque,
    intensity,
):
    """Blend one thin cylinder by the area of each pixel that its projected band covers.

    Across the rod the band is ``2 f r / Z`` pixels wide; a pixel's square, projected on the band's
    normal, is ``|e_x| + |e_y|`` wide (``e`` the band's direction); the covered fraction is their
    overlap, times the same along the axis at the ends. Depth is interpolated as 1/Z, which is linear
    along the projected axis.
    """
    radius, half, ends = shape[0], shape[1], int(shape[2])
    height, width = intensity.shape
    # Axis end points in camera coordinates: X = M^T (p - o) for p = (0, 0, -+half).
    ends_x = np.empty(2)
    ends_y = np.empty(2)
    ends_z = np.empty(2)
    for e in range(2):
        w0, w1, w2 = -f[3, 0], -f[3, 1], (2 * e - 1) * half - f[3, 2]
        ends_x[e] = f[0, 0] * w0 + f[1, 0] * w1 + f[2, 0] * w2
        ends_y[e] = f[0, 1] * w0 + f[1, 1] * w1 + f[2, 1] * w2
        ends_z[e] = f[0, 2] * w0 + f[1, 2] * w1 + f[2, 2] * w2
    z0, z1 = ends_z[0], ends_z[1]
    if z0 <= NEAR_M and z1 <= NEAR_M:
        return
    u_lo, u_hi = 0.0, 1.0  # the part of the axis in front of the camera
    if z0 <= NEAR_M:
        u_lo = (2 * NEAR_M - z0) / (z1 - z0)
    if z1 <= NEAR_M:
        u_hi = (2 * NEAR_M - z0) / (z1 - z0)
    ax_, ay_, az_ = (ends_x[0] + u_lo * (ends_x[1] - ends_x[0]), ends_y[0] + u_lo * (ends_y[1] - ends_y[0]),
                     z0 + u_lo * (z1 - z0))  # fmt: skip
    bx_, by_, bz_ = (ends_x[0] + u_hi * (ends_x[1] - ends_x[0]), ends_y[0] + u_hi * (ends_y[1] - ends_y[0]),
                     z0 + u_hi * (z1 - z0))  # fmt: skip
    ax, ay = focal * ax_ / az_ + cx_px, focal * ay_ / az_ + cy_px
    bx, by = focal * bx_ / bz_ + cx_px, focal * by_ / bz_ + cy_px
    ex, ey = bx - ax, by - ay
    length = math.sqrt(ex * ex + ey * ey)
    if length < 1e-9:
        ex, ey, length = 1.0, 0.0, 0.0
    else:
        ex, ey = ex / length, ey / length
    reach = focal * radius / min(az_, bz_) + 2.0
    x_lo = max(0, int(math.floor(min(ax, bx) - reach)))
    x_hi = min(width, int(math.ceil(max(ax, bx) + reach)) + 1)
    y_lo = max(0, int(math.floor(min(ay, by) - reach)))
    y_hi = min(height, int(math.ceil(max(ay, by) + reach)) + 1)
    half_box = 0.5 * (abs(ex) + abs(ey))  # half the extent of a pixel square across (and along) the band
    axis_x, axis_y, axis_z = f[2, 0], f[2, 1], f[2, 2]  # the local z axis in camera coordinates
    round_ends = ends == ROUND
    for y in range(y_lo, y_hi):
        for x in range(x_lo, x_hi):
            qx, qy = x - ax, y - ay
            along = qx * ex + qy * ey
            across = qx * ey - qy * ex
            u = min(max(along / length, 0.0), 1.0) if length > 0.0 else 0.0
            inverse = (1.0 - u) / az_ + u / bz_  # 1/Z is linear along the projected segment
            depth = 1.0 / inverse
            if depth >= depth_opaque[y, x]:
                continue
            w = focal * radius * inverse
            cover = _overlap(across - half_box, across + half_box, -w, w) / (2 * half_box)
            extra = w if round_ends else 0.0
            cover *= _overlap(along - half_box, along + half_box, -extra, length + extra) / (2 * half_box)
            if cover <= 0.0:
                continue
            sine = min(1.0, max(-1.0, across / w))
            u3 = u / bz_ * depth  # the fraction along the 3-D segment of the image fraction u
            axial = -half + 2 * half * (u_lo + u3 * (u_hi - u_lo))
            texels = depth / focal * tex_map[0]
            value = _sample(
                atlas, levels, offsets, heights, widths, tex_map, radius * math.asin(sine), axial, texels
            )
            # Normal: from the axis towards the viewer, tilted sideways by the position across the band.
            px = ax_ + u3 * (bx_ - ax_)
            py = ay_ + u3 * (by_ - ay_)
            pz = az_ + u3 * (bz_ - az_)
            dot = px * axis_x + py * axis_y + pz * axis_z
            vx, vy, vz = px - dot * axis_x, py - dot * axis_y, pz - dot * axis_z
            norm = math.sqrt(vx * vx + vy * vy + vz * vz)
            if norm > 0:
                vx, vy, vz = vx / norm, vy / norm, vz / norm
            sx = axis_y * vz - axis_z * vy
            sy = axis_z * vx - axis_x * vz
            sz = axis_x * vy - axis_y * vx
            cosine = math.sqrt(max(0.0, 1.0 - sine * sine))
            nx, ny, nz = -cosine * vx + sine * sx, -cosine * vy + sine * sy, -cosine * vz + sine * sz
            value *= _lambert(shading, nx, ny, nz, light)
            intensity[y, x] = cover * value + (1.0 - cover) * intensity[y, x]


@_jit
def bounding_regions(frames, extents, focal, cx, cy, width, height, regions):
    """The image region ``(y0, y1, x0, x1)`` each primitive's local bounding box projects into.

    The box (half sizes ``extents[k]`` about the local origin; inf: unbounded, the whole image) is
    clipped at the near plane: its corners in front of the camera and the points where its edges
    cross the plane are projected, so a box reaching behind the camera still gets a tight region;
    a box wholly behind gets none. ``regions``: int64 (P, 4), written in place.
    """
    corners = np.empty((8, 3))
    for k in range(len(extents)):
        if not (np.isfinite(extents[k, 0]) and np.isfinite(extents[k, 1]) and np.isfinite(extents[k, 2])):
            regions[k, 0], regions[k, 1], regions[k, 2], regions[k, 3] = 0, height, 0, width
            continue
        for c in range(8):
            l0 = extents[k, 0] * (1.0 if c & 4 else -1.0) - frames[k, 3, 0]
            l1 = extents[k, 1] * (1.0 if c & 2 else -1.0) - frames[k, 3, 1]
            l2 = extents[k, 2] * (1.0 if c & 1 else -1.0) - frames[k, 3, 2]
            for i in range(3):  # camera coordinates: X = M^T (p - o)
                corners[c, i] = frames[k, 0, i] * l0 + frames[k, 1, i] * l1 + frames[k, 2, i] * l2
        x_lo, x_hi, y_lo, y_hi = np.inf, -np.inf, np.inf, -np.inf
        for a in range(8):
            for b in range(a, 8):
                if a == b:
                    z = corners[a, 2]
                    if z <= NEAR_M:
                        continue
                    px, py = corners[a, 0] / z, corners[a, 1] / z
                else:
                    if bin_count(a ^ b) != 1:
                        continue
                    za, zb = corners[a, 2], corners[b, 2]
                    if (za - NEAR_M) * (zb - NEAR_M) >= 0:
                        continue
                    u = (2 * NEAR_M - za) / (zb - za)
                    z = za + u * (zb - za)
                    px = (corners[a, 0] + u * (corners[b, 0] - corners[a, 0])) / z
                    py = (corners[a, 1] + u * (corners[b, 1] - corners[a, 1])) / z
                x_lo, x_hi = min(x_lo, px), max(x_hi, px)
                y_lo, y_hi = min(y_lo, py), max(y_hi, py)
        if x_lo > x_hi:
            regions[k, 0], regions[k, 1], regions[k, 2], regions[k, 3] = 0, 0, 0, 0
            continue
        regions[k, 0] = int(min(max(math.floor(focal * y_lo + cy), 0.0), height))
        regions[k, 1] = int(min(max(math.ceil(focal * y_hi + cy) + 1, 0.0), height))
        regions[k, 2] = int(min(max(math.floor(focal * x_lo + cx), 0.0), width))
        regions[k, 3] = int(min(max(math.ceil(focal * x_hi + cx) + 1, 0.0), width))


@_inline
def bin_count(value):
    count = 0
    while value:
        count += value & 1
        value >>= 1
    return count


@_jit
def max_image_shift(index, depth, mixing, offsets, xn, yn, focal):
    """Largest image motion (pixels) of the visible points when each moves as its primitive does.

    The point seen through pixel ``(x, y)`` at depth ``Z`` by primitive ``k`` lands at
    ``Z mixing[k] (xn, yn, 1) + offsets[k]`` in the camera frame of the later time. Returns inf when
    a point would pass behind the camera.
    """
    height, width = index.shape
    largest = 0.0
    for y in range(height):
        for x in range(width):
            k = index[y, x]
            if k < 0:
                continue
            z = depth[y, x]
            m = mixing[k]
            moved_x = z * (m[0, 0] * xn[x] + m[0, 1] * yn[y] + m[0, 2]) + offsets[k, 0]
            moved_y = z * (m[1, 0] * xn[x] + m[1, 1] * yn[y] + m[1, 2]) + offsets[k, 1]
            moved_z = z * (m[2, 0] * xn[x] + m[2, 1] * yn[y] + m[2, 2]) + offsets[k, 2]
            if moved_z <= NEAR_M:
                return np.inf
            dx = focal * (moved_x / moved_z - xn[x])
            dy = focal * (moved_y / moved_z - yn[y])
            largest = max(largest, dx * dx + dy * dy)
    return math.sqrt(largest)

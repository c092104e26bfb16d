"""Every primitive against hand-computed depth: ray casting, occlusion, coverage of thin rods and lattices."""

from __future__ import annotations

import numpy as np
import pytest

from evstereo.synthetic import (
    Box,
    Cylinder,
    Ellipsoid,
    HeightField,
    Lattice,
    PlanarSurface,
    PrimitiveError,
    RigidMotion,
    RigTrajectory,
    Scene,
    SmoothPath,
    StereoRig,
    ground_truth_disparity,
    render_view,
)

# Odd sizes: pixel (24, 16) is the principal point, its ray is the optical axis.
RIG = StereoRig(height=33, width=49, focal_px=50.0, baseline_m=0.4)
CENTRE = (16, 24)
FLIP = np.diag([1.0, -1.0, -1.0])  # local z towards the camera, local x along the camera's x


def flat(value: float, size: int = 8) -> dict:
    """A uniform texture (intensity ``value``), so that rendered intensities are known exactly."""
    return {
        "texture": np.full((size, size), value, np.float32),
        "texel_m": 1.0,
        "texture_origin": np.array([size / 2, size / 2]),
    }


def backdrop(depth: float, value: float = 0.2) -> PlanarSurface:
    return PlanarSurface(
        SmoothPath.fixed([0, 0, depth]), np.array([1.0, 0, 0]), np.array([0, -1.0, 0]), None, **flat(value)
    )


def scene(*primitives) -> Scene:
    return Scene(tuple(primitives), RigTrajectory.static(), 1.0)


def rays(rig: StereoRig = RIG) -> tuple[np.ndarray, np.ndarray]:
    xn, yn = rig.normalized_coordinates()
    return np.broadcast_to(xn, (rig.height, rig.width)), np.broadcast_to(yn, (rig.height, rig.width))


def sphere_depth(centre, radius) -> np.ndarray:
    """Depth along each pixel ray of a sphere (inf where missed): the smaller root of |lam r - c| = R."""
    xn, yn = rays()
    r2 = xn**2 + yn**2 + 1
    b = xn * centre[0] + yn * centre[1] + centre[2]
    disc = b**2 - r2 * (np.dot(centre, centre) - radius**2)
    with np.errstate(invalid="ignore"):
        return np.where(disc >= 0, (b - np.sqrt(disc)) / r2, np.inf)


def test_a_sphere_centre_pixel_and_every_pixel():
    centre, radius = np.array([0.0, 0.0, 5.0]), 1.5
    ball = Ellipsoid(motion=RigidMotion.fixed(centre), radii=(radius, radius, radius), **flat(0.7))
    view = render_view(scene(backdrop(20.0), ball), RIG, "left", 0.0)
    assert view.depth[CENTRE] == pytest.approx(centre[2] - radius, abs=1e-9)
    expected = np.minimum(sphere_depth(centre, radius), 20.0)
    np.testing.assert_allclose(view.depth, expected, rtol=1e-9)
    assert np.all((view.surface == 1) == np.isfinite(sphere_depth(centre, radius)))
    disparity = ground_truth_disparity(scene(backdrop(20.0), ball), RIG, 0.0)
    assert disparity[CENTRE] == pytest.approx(RIG.focal_baseline / 3.5, rel=1e-6)


def test_an_ellipsoid_is_a_scaled_sphere():
    axes = (0.5, 1.0, 2.0)
    shape = Ellipsoid(motion=RigidMotion.fixed([0.0, 0.0, 6.0]), radii=axes, **flat(0.5))
    view = render_view(scene(backdrop(30.0), shape), RIG, "left", 0.0)
    assert view.depth[CENTRE] == pytest.approx(4.0, abs=1e-9)
    # Scaling x by 1/a, y by 1/b, z by 1/c maps the ellipsoid to the unit sphere: check every hit.
    xn, yn = rays()
    hit = view.surface == 1
    points = np.stack([xn, yn, np.ones_like(xn)], -1)[hit] * view.depth[hit][:, None] - [0, 0, 6.0]
    np.testing.assert_allclose(((points / axes) ** 2).sum(axis=1), 1.0, atol=1e-9)
    assert hit.sum() > 20


def test_a_cylinder_silhouette_and_depth():
    radius, depth = 0.5, 5.0
    pole = Cylinder(
        motion=RigidMotion.fixed([0.3, 0.0, depth], base=[[1, 0, 0], [0, 0, 1], [0, -1, 0]]),  # axis along y
        radius=radius,
        half_length=10.0,
        **flat(0.6),
    )
    view = render_view(scene(backdrop(40.0), pole), RIG, "left", 0.0)
    xn, _ = rays()
    # In the x-z plane the ray (xn, 1) passes at |xn depth - 0.3| / sqrt(1 + xn^2) from the axis.
    distance = np.abs(xn * depth - 0.3) / np.sqrt(1 + xn**2)
    np.testing.assert_array_equal(view.surface == 1, distance <= radius)
    # Depth: the nearer root of (lam xn - 0.3)^2 + (lam - depth)^2 = r^2.
    a, b, c = 1 + xn**2, xn * 0.3 + depth, 0.3**2 + depth**2 - radius**2
    with np.errstate(invalid="ignore"):
        expected = (b - np.sqrt(b**2 - a * c)) / a
    inside = distance <= radius
    np.testing.assert_allclose(view.depth[inside], expected[inside], rtol=1e-9)


def rod(x_offset_px: float, width_px: float, depth: float = 4.0, value: float = 0.8) -> Cylinder:
    """A vertical thin rod ``width_px`` wide in the image, centred ``x_offset_px`` right of the image centre."""
    radius = width_px / 2 * depth / RIG.focal_px
    return Cylinder(
        motion=RigidMotion.fixed(
            [x_offset_px * depth / RIG.focal_px, 0.0, depth], base=[[1, 0, 0], [0, 0, 1], [0, -1, 0]]
        ),
        radius=radius,
        half_length=5.0,
        thin=True,
        **flat(value),
    )


@pytest.mark.parametrize("width_px", [2.0, 1.0, 0.4])
def test_a_thin_rod_covers_its_width_in_every_row_wherever_it_stands(width_px):
    rows = slice(5, 28)  # away from the rod's ends
    covered = []
    for offset in np.linspace(0.0, 1.0, 7):  # sub-pixel positions: no aliasing
        view = render_view(scene(backdrop(20.0), rod(offset, width_px)), RIG, "left", 0.0)
        coverage = (view.intensity[rows] - 0.2) / (0.8 - 0.2)
        assert coverage.min() >= -1e-6 and coverage.max() <= 1 + 1e-6
        covered.append(coverage.sum(axis=1))
        # Ground truth: the rod where the ray through the pixel centre meets it (within the radius).
        x_centre = RIG.cx + offset
        columns = np.abs(np.arange(RIG.width) - x_centre)
        hit = view.surface[16] == 1
        assert np.all(columns[hit] <= width_px / 2 + 0.02) and np.all(columns[~hit] >= width_px / 2 - 0.02)
    # Across the rod the pixels' covered fractions add up to its width.
    np.testing.assert_allclose(np.array(covered), width_px, rtol=0.03)


def test_a_rod_two_pixels_wide_has_its_depth_at_the_pixel_centres_it_covers():
    depth = 3.0
    thin = rod(0.0, 2.0, depth)
    view = render_view(scene(backdrop(10.0), thin), RIG, "left", 0.0)
    hit = view.surface == 1
    assert set(np.flatnonzero(hit[16])) == {23, 24, 25}  # |x - cx| <= 1 px at the rod's radius
    radius = thin.radius
    xn, _ = rays()
    # Hand-computed: the ray (xn, 1) meets x^2 + (z - depth)^2 = r^2 at the nearer root.
    a, b, c = 1 + xn**2, depth, depth**2 - radius**2
    with np.errstate(invalid="ignore"):
        nearest = (b - np.sqrt(b**2 - a * c)) / a
    np.testing.assert_allclose(view.depth[hit], nearest[hit], rtol=1e-9)
    disparity = ground_truth_disparity(scene(backdrop(10.0), thin), RIG, 0.0)
    assert disparity[16, 24] == pytest.approx(RIG.focal_baseline / (depth - radius), rel=1e-9)


def test_a_capsule_has_round_ends():
    capsule = Cylinder(
        motion=RigidMotion.fixed([0.0, 0.0, 6.0], base=FLIP),
        radius=0.8,
        half_length=0.5,
        ends="round",
        **flat(0.5),
    )
    view = render_view(scene(backdrop(30.0), capsule), RIG, "left", 0.0)
    # The axis points at the camera: the centre ray meets the near half-sphere at 6 - 0.5 - 0.8.
    assert view.depth[CENTRE] == pytest.approx(4.7, abs=1e-9)
    expected = sphere_depth(np.array([0.0, 0.0, 5.5]), 0.8)
    np.testing.assert_allclose(view.depth[np.isfinite(expected)], expected[np.isfinite(expected)], rtol=1e-9)


def test_a_box_face_and_its_sides():
    half = (1.0, 0.5, 0.75)
    box = Box(motion=RigidMotion.fixed([0.0, 0.0, 5.0]), half_size=half, **flat(0.4))
    view = render_view(scene(backdrop(30.0), box), RIG, "left", 0.0)
    xn, yn = rays()
    front = (np.abs(xn * 4.25) <= 1.0) & (np.abs(yn * 4.25) <= 0.5)
    np.testing.assert_allclose(view.depth[front], 4.25, rtol=1e-12)
    # Rays that miss the front face but pass inside the box's x range at its back hit a side face.
    side = ~front & (np.abs(xn * 5.75) <= 1.0) & (np.abs(yn * 5.75) <= 0.5)
    assert np.all(view.surface[side] == 1) and np.all(view.depth[side] > 4.25)
    assert np.all(view.surface[~front & ~side] == 0)
    turned = Box(
        motion=RigidMotion(SmoothPath.fixed([0, 0, 5.0]), SmoothPath.fixed([0.0, np.pi / 4, 0.0])),
        half_size=(1.0, 1.0, 1.0),
        **flat(0.4),
    )
    # A cube turned 45 degrees about y shows its vertical edge to the centre ray: 5 - sqrt(2).
    view = render_view(scene(backdrop(30.0), turned), RIG, "left", 0.0)
    assert view.depth[CENTRE] == pytest.approx(5 - np.sqrt(2), abs=1e-9)


def test_a_height_field_point_and_every_hit_on_the_surface():
    waves = np.array([[0.3, 1.2, 0.0, 0.4], [0.15, 0.5, 2.0, 1.0]])
    sheet = HeightField(
        motion=RigidMotion.fixed([0.0, 0.0, 6.0], base=FLIP), half_size=(4.0, 3.0), waves=waves, **flat(0.5)
    )
    assert sheet.max_slope < 1  # seen face on: every ray crosses it once
    view = render_view(scene(backdrop(30.0), sheet), RIG, "left", 0.0)
    # Local z points at the camera, so the centre ray meets the sheet at depth 6 - h(0, 0).
    h0 = 0.3 * np.sin(0.4) + 0.15 * np.sin(1.0)
    assert view.depth[CENTRE] == pytest.approx(6.0 - h0, abs=1e-9)
    xn, yn = rays()
    hit = view.surface == 1
    assert hit.mean() > 0.5
    local_x, local_y = xn[hit] * view.depth[hit], -yn[hit] * view.depth[hit]
    np.testing.assert_allclose(6.0 - view.depth[hit], sheet.height(local_x, local_y), atol=1e-9)


def test_a_lattice_shows_the_background_through_its_holes():
    depth, far = 3.0, 12.0
    grid = Lattice(
        motion=RigidMotion.fixed([0.0, 0.0, depth], base=FLIP),
        half_size=(2.0, 1.5),
        pitch_x=0.3,
        bar_x=0.06,
        pitch_y=0.25,
        bar_y=0.05,
        **flat(0.9),
    )
    view = render_view(scene(backdrop(far), grid), RIG, "left", 0.0)
    xn, yn = rays()
    x, y = xn * depth, -yn * depth
    on_bar = ((x + 2.0) % 0.3 < 0.06) | ((y + 1.5) % 0.25 < 0.05)
    inside = (np.abs(x) <= 2.0) & (np.abs(y) <= 1.5)
    np.testing.assert_array_equal(view.surface == 1, on_bar & inside)
    np.testing.assert_allclose(view.depth[on_bar & inside], depth, rtol=1e-12)
    np.testing.assert_allclose(view.depth[~(on_bar & inside)], far, rtol=1e-12)
    disparity = ground_truth_disparity(scene(backdrop(far), grid), RIG, 0.0)
    holes = ~on_bar & inside & (np.arange(RIG.width) >= 10)
    np.testing.assert_allclose(disparity[holes], RIG.focal_baseline / far, rtol=1e-6)
    # Intensity: each pixel blends bar and background by the area the bars cover (grid: 1 - 0.8 * 0.8).
    coverage = (view.intensity - 0.2) / (0.9 - 0.2)
    assert coverage[inside].mean() == pytest.approx(1 - (1 - 0.06 / 0.3) * (1 - 0.05 / 0.25), abs=0.02)


def test_the_nearest_primitive_wins_whatever_the_order():
    ball = Ellipsoid(motion=RigidMotion.fixed([0.0, 0.0, 4.0]), radii=(1.0, 1.0, 1.0), **flat(0.5))
    box = Box(motion=RigidMotion.fixed([0.0, 0.0, 6.0]), half_size=(2.0, 2.0, 0.5), **flat(0.3))
    a = render_view(scene(backdrop(20.0), ball, box), RIG, "left", 0.0)
    b = render_view(scene(backdrop(20.0), box, ball), RIG, "left", 0.0)
    np.testing.assert_array_equal(a.depth, b.depth)
    assert a.depth[CENTRE] == pytest.approx(3.0) and a.surface[CENTRE] == 1 and b.surface[CENTRE] == 2


def test_the_camera_frame_moves_with_the_rig():
    ball = Ellipsoid(motion=RigidMotion.fixed([0.0, 0.0, 4.0]), radii=(1.0, 1.0, 1.0), **flat(0.5))
    right = render_view(scene(backdrop(20.0), ball), RIG, "right", 0.0)
    # The right camera sits b = 0.4 m to the right: the ball's nearest point is at x = -0.4 for it.
    expected = sphere_depth(np.array([-RIG.baseline_m, 0.0, 4.0]), 1.0)
    hit = np.isfinite(expected)
    np.testing.assert_allclose(right.depth[hit], expected[hit], rtol=1e-9)


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (
            lambda: Ellipsoid(motion=RigidMotion.fixed([0, 0, 1]), radii=(1.0, 0.0, 1.0), **flat(0.5)),
            "Ellipsoid.radii",
        ),
        (
            lambda: Cylinder(motion=RigidMotion.fixed([0, 0, 1]), radius=-0.1, half_length=1.0, **flat(0.5)),
            "Cylinder.radius must be > 0, got -0.1",
        ),
        (
            lambda: Box(motion=RigidMotion.fixed([0, 0, 1]), half_size=(1.0, 1.0, float("nan")), **flat(0.5)),
            "Box.half_size",
        ),
        (
            lambda: HeightField(
                motion=RigidMotion.fixed([0, 0, 1]), half_size=(0.0, 1.0), waves=np.zeros((1, 4)), **flat(0.5)
            ),
            "HeightField.half_size",
        ),
        (
            lambda: Lattice(
                motion=RigidMotion.fixed([0, 0, 1]), half_size=(1, 1), pitch_x=0.1, bar_x=0.2, **flat(0.5)
            ),
            "Lattice.bar_x",
        ),
        (
            lambda: Cylinder(
                motion=RigidMotion.fixed([0, 0, 1]), radius=1.0, half_length=1.0, ends="cone", **flat(0.5)
            ),
            "Cylinder.ends",
        ),
    ],
)
def test_a_primitive_of_non_positive_size_is_refused_naming_the_field(build, message):
    with pytest.raises(PrimitiveError, match=message.replace("(", r"\(")):
        build()

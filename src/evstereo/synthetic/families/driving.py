"""The ``driving`` family: a street seen from a car, as DSEC's (Gehrig et al., RA-L 2021).

World frame: x right, y down, z forward along the road; the road surface is ``y = 0``. The rig
drives along +z in the rightmost lane at ``driving.speed_mps`` (log-uniform), its cameras ``camera_height_m`` above
the road, pitched by ``camera_pitch_deg`` (made shallower when the road in the bottom rows would
exceed ``max_disparity_px``), with yaw, pitch and roll wobble. The street:

* the road and its parking strips and sidewalks: textured tiles (lane markings painted on), their
  texels as small as the nearest view of each tile needs; below them a far ground plane;
* building facades (shaded boxes) along both sides, with gaps;
* poles (thin rods) with signs (planar cut-outs) and overhead wires (rods a fraction of a pixel wide);
* parked cars (boxes) and cars driving in the other lanes, both ways;
* trees (a trunk and a textured ellipsoid canopy) and bushes;
* fences and railings (lattices) along the sidewalks; gentle terrain (height fields) in the gaps;
* the sky: an unbounded plane ``sky_distance_m`` ahead, a fraction of a pixel of disparity;
* the car's own hood over the bottom ``hood_fraction`` of the image: a box attached to the rig,
  without ground truth (it also hides the fastest-moving road, right in front of the car).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from evstereo.synthetic.checks import (
    MIN_STORABLE_DISPARITY_PX,
    check_finite,
    count_range,
    fail,
    fraction,
    non_negative,
    positive,
    value_range,
)
from evstereo.synthetic.families import common
from evstereo.synthetic.families.family import SceneFamily, WholeConfig
from evstereo.synthetic.families.planes import random_outline
from evstereo.synthetic.motion import RigTrajectory, SmoothPath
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
class DrivingConfig:
    """The ``driving`` family: a street as DSEC's car sees it (Gehrig et al., RA-L 2021).

    A straight road with lane markings between sidewalks, building facades (boxes), poles and
    signs, parked and moving cars (boxes), trees and bushes (textured ellipsoids on trunks), fences
    and railings (lattices), terrain beyond the sidewalks (height fields), and the sky (a far plane).
    The rig drives forward at a speed drawn from ``speed_mps`` with yaw and pitch wobble.

    Attributes:
        speed_mps: forward speed of the rig (log-uniform: city traffic is slow more often than fast).
        yaw_wobble_dps, pitch_wobble_dps, roll_wobble_dps: largest angular speed of the wobble.
        wobble_period_s: periods of the wobble (sinusoids).
        camera_height_m: height of the cameras above the road.
        camera_pitch_deg: pitch of the optical axis (negative: looking down).
        lane_width_m, num_lanes: the road.
        sidewalk_width_m: sidewalks on both sides.
        building_height_m: facades (boxes) along both sides, with gaps between them.
        building_gap_fraction: probability of a gap instead of a building.
        pole_spacing_m: distance between poles along each side.
        parked_car_fraction: probability that a parking slot (every 6 m) holds a car.
        moving_cars: inclusive range of the number of cars driving on the road.
        tree_spacing_m: distance between trees along each side.
        fence_fraction: probability that a stretch of sidewalk has a fence or railing.
        sky_distance_m: distance of the sky plane (disparity f b / distance: a fraction of a pixel).
        view_distance_m: how far ahead of the rig's last position the street is built.
        hood_fraction: fraction of the image height, at the bottom, that the car's own hood covers
            (it moves with the cameras; its pixels have no ground truth, as a lidar-based ground
            truth has none on the car itself). 0: no hood.
    """

    speed_mps: tuple[float, float] = (3.0, 15.0)
    yaw_wobble_dps: float = 4.0
    pitch_wobble_dps: float = 1.5
    roll_wobble_dps: float = 0.5
    wobble_period_s: tuple[float, float] = (0.4, 2.5)
    camera_height_m: tuple[float, float] = (1.2, 1.6)
    camera_pitch_deg: tuple[float, float] = (-2.5, 1.0)
    lane_width_m: float = 3.5
    num_lanes: tuple[int, int] = (2, 4)
    sidewalk_width_m: tuple[float, float] = (1.5, 4.0)
    building_height_m: tuple[float, float] = (5.0, 25.0)
    building_gap_fraction: float = 0.25
    pole_spacing_m: tuple[float, float] = (10.0, 30.0)
    parked_car_fraction: float = 0.4
    moving_cars: tuple[int, int] = (0, 4)
    tree_spacing_m: tuple[float, float] = (8.0, 25.0)
    fence_fraction: float = 0.3
    sky_distance_m: tuple[float, float] = (300.0, 3000.0)
    view_distance_m: float = 150.0
    hood_fraction: float = 0.15

    def __post_init__(self):
        check_finite(self, "driving.")
        value_range("driving.speed_mps", self.speed_mps)
        non_negative("driving.speed_mps", self.speed_mps[0])
        for name in ("yaw_wobble_dps", "pitch_wobble_dps", "roll_wobble_dps"):
            non_negative(f"driving.{name}", getattr(self, name))
        for name in ("wobble_period_s", "camera_height_m", "sidewalk_width_m", "building_height_m"):
            value_range(f"driving.{name}", getattr(self, name), 0)
        value_range("driving.pole_spacing_m", self.pole_spacing_m, 0)
        value_range("driving.tree_spacing_m", self.tree_spacing_m, 0)
        value_range("driving.camera_pitch_deg", self.camera_pitch_deg)
        if not (-30 < self.camera_pitch_deg[0] and self.camera_pitch_deg[1] < 30):
            fail("driving.camera_pitch_deg", self.camera_pitch_deg, "inside (-30, 30)")
        positive("driving.lane_width_m", self.lane_width_m)
        value_range("driving.num_lanes", self.num_lanes)
        positive("driving.num_lanes", self.num_lanes[0])
        count_range("driving.moving_cars", self.moving_cars)
        for name in ("building_gap_fraction", "parked_car_fraction", "fence_fraction"):
            fraction(f"driving.{name}", getattr(self, name))
        if not 0 <= self.hood_fraction <= 0.4:
            fail("driving.hood_fraction", self.hood_fraction, "in [0, 0.4]")
        value_range("driving.sky_distance_m", self.sky_distance_m, 0)
        positive("driving.view_distance_m", self.view_distance_m)


def check(config: WholeConfig) -> None:
    """The sky's disparity with the configured rig is still stored by the ground-truth PNG."""
    sky = config.driving.sky_distance_m
    far_disparity = config.rig.focal_px * config.rig.baseline_m / sky[1]
    if far_disparity < 2 * MIN_STORABLE_DISPARITY_PX:
        fail(
            "driving.sky_distance_m",
            sky,
            f"near enough that the sky's disparity f b / distance ({far_disparity:.4f} px) stays "
            f">= {2 * MIN_STORABLE_DISPARITY_PX:.4f} px (the PNG stores round(256 d), 0 = invalid)",
        )


TILE_LENGTH_M = 15.0
PARKING_WIDTH_M = 2.2
CAR_HALF_SIZE = (0.9, 0.75, 2.25)
# Local frames: vertical things have their local z axis pointing up (world -y).
UPRIGHT = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])  # columns: x, y = world z, z = up
FENCE = np.array([[0, 0, 1.0], [0, -1.0, 0], [1.0, 0, 0]]).T  # columns: x = world z, y = up, z = world x
FINEST_TEXEL_M = 0.015
BEHIND_M = 10.0


def _rectangle(half_s: float, half_t: float) -> np.ndarray:
    corners = np.array([[half_s, half_t], [-half_s, half_t], [-half_s, -half_t], [half_s, -half_t]])
    return corners[np.argsort(np.arctan2(corners[:, 1], corners[:, 0]))]


def _pitch_limit(rig: StereoRig, height: float, max_disparity: float) -> float:
    """The largest downward pitch (rad) at which the road in the bottom row stays below 85 % of the limit.

    A ray ``(xn, yn, 1)`` pitched down by ``p`` meets the road at depth ``h / (yn cos p + sin p)``.
    """
    bottom = (rig.height - 1 - rig.cy + 0.5) / rig.focal_px
    allowed = 0.85 * max_disparity * height / rig.focal_baseline
    amplitude = math.hypot(1.0, bottom)
    return math.asin(min(1.0, allowed / amplitude)) - math.atan(bottom)


def sample(rng: np.random.Generator, rig: StereoRig, config: WholeConfig, duration_s: float) -> Scene:
    """A ``driving`` scene."""
    d = config.driving
    bank = TextureBank(rng, config.appearance, common.bank_side(rig))
    lighting = common.random_lighting(rng, config.appearance, duration_s)
    shading_range = config.appearance.shading
    height = rng.uniform(*d.camera_height_m)
    pitch_down = -np.deg2rad(rng.uniform(*d.camera_pitch_deg))
    pitch_down = min(pitch_down, _pitch_limit(rig, height, config.max_disparity_px) - np.deg2rad(0.5))
    num_lanes = int(rng.integers(d.num_lanes[0], d.num_lanes[1] + 1))
    road_half = num_lanes * d.lane_width_m / 2
    lane_x = road_half - d.lane_width_m / 2
    speed = float(np.exp(rng.uniform(*np.log(np.maximum(d.speed_mps, 0.1)))))
    rig_motion = _rig_motion(rng, d, lane_x, height, pitch_down, speed)
    travel = speed * duration_s
    z_far = travel + d.view_distance_m
    sidewalk = rng.uniform(*d.sidewalk_width_m)
    kerb = road_half + PARKING_WIDTH_M
    outer = kerb + sidewalk
    sky_distance = rng.uniform(*d.sky_distance_m)
    surfaces = [_sky(rng, rig, bank, travel + sky_distance), _far_ground(rng, bank, sky_distance + travel)]
    street = _Street(road_half, kerb, outer, num_lanes, d.lane_width_m, height, travel, z_far)
    surfaces += _road_tiles(rng, rig, bank, street)
    for side in (-1.0, 1.0):
        surfaces += _buildings(rng, bank, d, side, outer, z_far, shading_range)
        surfaces += _poles(rng, bank, d, side, kerb, z_far, shading_range)
        surfaces += _trees(rng, bank, d, side, kerb, sidewalk, z_far, shading_range)
        surfaces += _parked_cars(rng, bank, d, side, road_half, z_far, shading_range)
        surfaces += _fences(rng, bank, d, side, outer, z_far, shading_range)
        surfaces += _terrain(rng, bank, side, outer, height, z_far, shading_range)
    surfaces += _moving_cars(rng, bank, d, num_lanes, road_half, z_far, shading_range)
    if d.hood_fraction > 0:
        surfaces.append(_hood(rng, rig, bank, d.hood_fraction, shading_range))
    scene = Scene(tuple(surfaces), rig_motion, float(duration_s), lighting)
    return common.enforce_disparity_limit(scene, rig, config.max_disparity_px, 2, "driving scene")


def _rig_motion(rng, d, lane_x, height, pitch_down, speed) -> RigTrajectory:
    omega = 2 * np.pi / rng.uniform(*d.wobble_period_s, 3)
    rates = np.deg2rad([d.pitch_wobble_dps, d.yaw_wobble_dps, d.roll_wobble_dps]) * rng.uniform(0.3, 1.0, 3)
    rotation = SmoothPath(
        offset=np.array([-pitch_down, 0.0, 0.0]),
        velocity=np.zeros(3),
        amplitude=rates / omega,
        angular_frequency=omega,
        phase=rng.uniform(0, 2 * np.pi, 3),
    )
    sway = 2 * np.pi / rng.uniform(1.0, 4.0, 3)
    position = SmoothPath(
        offset=np.array([lane_x, -height, 0.0]),
        velocity=np.array([0.0, 0.0, speed]),
        amplitude=np.array([0.05, 0.01, 0.0]),
        angular_frequency=sway,
        phase=rng.uniform(0, 2 * np.pi, 3),
    )
    return RigTrajectory(position, rotation)


def _hood(rng, rig, bank, fraction, shading_range) -> Box:
    """The car's hood: a box below and ahead of the cameras, attached to the rig, whose front edge
    is seen ``fraction`` of the image height above the bottom row."""
    top = rng.uniform(0.35, 0.6)  # metres below the cameras
    edge_row = rig.height * (1 - fraction) - 0.5
    front = rig.focal_px * top / (edge_row - rig.cy)
    half = (3.0, 0.3, (front - 0.3) / 2)
    cell = 2 * max(half)
    return Box(
        motion=RigidMotion(SmoothPath.fixed([0.0, top + half[1], (front + 0.3) / 2]), attached=True),
        half_size=half,
        shading=rng.uniform(*shading_range),
        ground_truth=False,
        **common.textured(bank, (3 * cell, 2 * cell), 0.01, weak=True),
    )


def _sky(rng, rig, bank, distance) -> PlanarSurface:
    """A plane facing the rig ``distance`` ahead: a brightness gradient (bright up) with faint clouds."""
    texel = distance / rig.focal_px
    extent = (distance * 3.0 * rig.width / rig.focal_px, distance * 3.0 * rig.height / rig.focal_px)
    texture = common.textured(bank, extent, texel, weak=True, scale_px=rng.uniform(8, 30))
    rows = texture["texture"].shape[0]
    gradient = np.exp(np.linspace(0.8, -0.6, rows, dtype=np.float32))[:, None] * rng.uniform(0.6, 1.5)
    texture["texture"] = np.ascontiguousarray(
        np.clip(texture["texture"] * gradient, 1e-3, 1.0).astype(np.float32)
    )
    return common.backdrop_plane([0.0, -distance * 0.1, distance], [1.0, 0, 0], [0, 1.0, 0], texture)


def _far_ground(rng, bank, extent) -> PlanarSurface:
    """An unbounded plane 1 cm below the road: what lies beyond the tiles, up to the horizon."""
    texture = common.textured(bank, (2 * extent, 2 * extent), max(0.05, 2 * extent / 2000), group="ground")
    return common.backdrop_plane([0.0, 0.01, extent / 2], [1.0, 0, 0], [0, 0, 1.0], texture)


@dataclass(frozen=True)
class _Street:
    """The drawn street, in metres: half the road's width, the kerb's and the sidewalks' outer
    distance from the centre line, the lanes, the camera height, the distance the rig travels and
    the farthest distance drawn."""

    road_half: float
    kerb: float
    outer: float
    num_lanes: int
    lane_width: float
    height: float
    travel: float
    z_far: float


def _road_tiles(rng, rig, bank, street: _Street):
    """Tiles of road, parking strips and sidewalks; markings are painted into the road texture."""
    road_half, kerb, outer = street.road_half, street.kerb, street.outer
    num_lanes, lane_width, height = street.num_lanes, street.lane_width, street.height
    travel, z_far = street.travel, street.z_far
    tiles = []
    road_shade, walk_shade = rng.uniform(0.5, 1.0), rng.uniform(0.8, 1.6)
    dash = rng.uniform(2.0, 4.0)
    z0 = -BEHIND_M
    while z0 < z_far:
        length = min(TILE_LENGTH_M, z_far - z0)
        nearest = max(height, z0 - travel, 0.0) if z0 > 0 else height
        texel = float(np.clip(nearest / rig.focal_px, FINEST_TEXEL_M, 0.5))
        texture = common.textured(bank, (2 * outer, length), texel, group="ground", weak=False)
        image = texture["texture"]
        texel = texture["texel_m"]
        x = (np.arange(image.shape[1]) - texture["texture_origin"][0]) * texel  # column -> metres across
        z = z0 + length / 2 + (np.arange(image.shape[0]) - texture["texture_origin"][1]) * texel
        gain = np.where(np.abs(x) <= kerb, road_shade, walk_shade)[None, :].repeat(len(z), 0)
        half_line = max(0.06, texel)
        for k in range(num_lanes + 1):
            line_x = -road_half + k * lane_width
            solid = k in (0, num_lanes)
            on_line = np.abs(x - line_x) <= half_line
            on_dash = np.ones(len(z), bool) if solid else (np.mod(z, 2 * dash) < dash)
            gain[np.ix_(on_dash, on_line)] = 4.0
        texture["texture"] = np.ascontiguousarray(np.clip(image * gain, 1e-3, 1.0).astype(np.float32))
        tiles.append(
            PlanarSurface(
                SmoothPath.fixed([0.0, 0.0, z0 + length / 2]),
                np.array([1.0, 0, 0]),
                np.array([0, 0, 1.0]),
                _rectangle(outer, length / 2),
                **texture,
            )
        )
        z0 += length
    return tiles


def _buildings(rng, bank, d, side, outer, z_far, shading_range):
    boxes = []
    z = -BEHIND_M - rng.uniform(0, 10)
    while z < z_far:
        length = rng.uniform(8.0, 30.0)
        if rng.random() < d.building_gap_fraction:
            z += rng.uniform(3.0, 15.0)
            continue
        height, depth = rng.uniform(*d.building_height_m), rng.uniform(8.0, 15.0)
        inner = outer + rng.uniform(0.0, 2.0)
        half = (depth / 2, height / 2, length / 2)
        cell = 2 * max(half)
        boxes.append(
            Box(
                motion=RigidMotion.fixed([side * (inner + depth / 2), -height / 2, z + length / 2]),
                half_size=half,
                shading=rng.uniform(*shading_range),
                **common.textured(bank, (3 * cell, 2 * cell), 0.03, group="facade"),
            )
        )
        z += length + rng.uniform(0.0, 2.0)
    return boxes


def _poles(rng, bank, d, side, kerb, z_far, shading_range):
    parts = []
    z = rng.uniform(-BEHIND_M, 5.0)
    previous = None
    top = rng.uniform(5.0, 8.0)
    while z < z_far:
        x = side * (kerb + rng.uniform(0.3, 0.8))
        height = top + rng.uniform(-0.3, 0.3)
        radius = rng.uniform(0.05, 0.12)
        shading = rng.uniform(*shading_range)
        parts.append(
            common.thin_rod(rng, bank, [x, -height / 2, z], UPRIGHT, radius, height / 2, 0.02, shading)
        )
        if rng.random() < 0.35:
            corners = int(rng.choice([3, 4, 8]))
            outline = (
                random_outline(rng, rng.uniform(0.3, 0.5), polygon=True)
                if corners != 4
                else _rectangle(0.35, 0.35)
            )
            parts.append(
                PlanarSurface(
                    SmoothPath.fixed([x, -(height - 0.6), z - 0.05]),
                    np.array([1.0, 0, 0]),
                    np.array([0, -1.0, 0]),
                    outline,
                    shading=shading,
                    **common.textured(bank, (1.2, 1.2), 0.01),
                )
            )
        if previous is not None:  # an overhead wire from the previous pole's top
            start = np.array(previous)
            end = np.array([x, -height + 0.2, z])
            span = end - start
            length = float(np.linalg.norm(span))
            axis = span / length
            helper = np.array([1.0, 0, 0]) if abs(axis[0]) < 0.9 else np.array([0, 1.0, 0])
            ex = np.cross(helper, axis)
            ex /= np.linalg.norm(ex)
            base = np.stack([ex, np.cross(axis, ex), axis], axis=1)
            parts.append(
                common.thin_rod(
                    rng, bank, (start + end) / 2, base, rng.uniform(0.006, 0.015), length / 2, 0.01, shading
                )
            )
        previous = (x, -height + 0.2, z)
        z += rng.uniform(*d.pole_spacing_m)
    return parts


def _trees(rng, bank, d, side, kerb, sidewalk, z_far, shading_range):
    parts = []
    z = rng.uniform(-BEHIND_M, 10.0)
    while z < z_far:
        x = side * (kerb + sidewalk * rng.uniform(0.4, 0.8))
        trunk_half = rng.uniform(0.8, 1.8)
        trunk_radius = rng.uniform(0.12, 0.3)
        shading = rng.uniform(*shading_range)
        parts.append(
            Cylinder(
                motion=RigidMotion.fixed([x, -trunk_half, z], UPRIGHT),
                radius=trunk_radius,
                half_length=trunk_half,
                shading=shading,
                **common.textured(bank, (2 * np.pi * trunk_radius, 2 * trunk_half + 4 * trunk_radius), 0.01),
            )
        )
        radii = tuple(rng.uniform(1.2, 3.0, 3))
        mean = float(np.mean(radii))
        parts.append(
            Ellipsoid(
                motion=RigidMotion.fixed(
                    [x, -(2 * trunk_half + 0.7 * radii[1]), z], common.random_rotation(rng)
                ),
                radii=radii,
                shading=shading,
                **common.textured(bank, (2 * np.pi * mean, np.pi * mean), 0.02, group="ground"),
            )
        )
        if rng.random() < 0.5:  # a bush
            bush = tuple(rng.uniform(0.4, 1.1, 3))
            parts.append(
                Ellipsoid(
                    motion=RigidMotion.fixed(
                        [x + side * rng.uniform(0.8, 2.0), -0.6 * bush[1], z + rng.uniform(-3, 3)]
                    ),
                    radii=bush,
                    shading=shading,
                    **common.textured(bank, (2 * np.pi * max(bush), np.pi * max(bush)), 0.01, group="ground"),
                )
            )
        z += rng.uniform(*d.tree_spacing_m)
    return parts


def _car(rng, bank, motion, shading) -> Box:
    cell = 2 * max(CAR_HALF_SIZE)
    return Box(
        motion=motion,
        half_size=CAR_HALF_SIZE,
        shading=shading,
        **common.textured(bank, (3 * cell, 2 * cell), 0.02, scale_px=rng.uniform(4, 20)),
    )


def _parked_cars(rng, bank, d, side, road_half, z_far, shading_range):
    cars = []
    for z in np.arange(-BEHIND_M + rng.uniform(0, 6), z_far, 6.0):
        if rng.random() < d.parked_car_fraction:
            centre = [
                side * (road_half + PARKING_WIDTH_M / 2),
                -CAR_HALF_SIZE[1] - 0.15,
                z + rng.uniform(-0.5, 0.5),
            ]
            cars.append(_car(rng, bank, RigidMotion.fixed(centre), rng.uniform(*shading_range)))
    return cars


def _moving_cars(rng, bank, d, num_lanes, road_half, z_far, shading_range):
    cars = []
    other_lanes = [k for k in range(num_lanes - 1)]  # the rig drives in the last (rightmost) lane
    for _ in range(int(rng.integers(d.moving_cars[0], d.moving_cars[1] + 1))):
        if not other_lanes:
            break
        lane = int(rng.choice(other_lanes))
        x = -road_half + (lane + 0.5) * d.lane_width_m
        oncoming = x < 0
        speed = rng.uniform(*d.speed_mps) * (-1.0 if oncoming else 1.0)
        z = rng.uniform(15.0, z_far * 0.8)
        position = SmoothPath(
            np.array([x, -CAR_HALF_SIZE[1] - 0.15, z]),
            np.array([0.0, 0.0, speed]),
            np.zeros(3),
            np.zeros(3),
            np.zeros(3),
        )
        cars.append(_car(rng, bank, RigidMotion(position), rng.uniform(*shading_range)))
    return cars


def _fences(rng, bank, d, side, outer, z_far, shading_range):
    fences = []
    z = -BEHIND_M
    while z < z_far:
        length = rng.uniform(5.0, 25.0)
        if rng.random() < d.fence_fraction:
            height = rng.uniform(0.8, 1.3)
            pitch = rng.uniform(0.1, 0.3)
            bar = rng.uniform(0.015, 0.05)
            # Pickets between two rails (top and bottom), or a grid of wires.
            grid = rng.random() < 0.3
            fences.append(
                Lattice(
                    motion=RigidMotion.fixed([side * (outer - 0.1), -height / 2, z + length / 2], FENCE),
                    half_size=(length / 2, height / 2),
                    pitch_x=pitch,
                    bar_x=bar,
                    pitch_y=pitch if grid else height - bar,
                    bar_y=bar,
                    shading=rng.uniform(*shading_range),
                    **common.textured(bank, (length, height), 0.01),
                )
            )
        z += length
    return fences


def _terrain(rng, bank, side, outer, camera_height, z_far, shading_range):
    """Two gentle height-field patches beyond the sidewalk; their slope stays below the grazing slope of
    the farthest ray that can reach them, so each ray crosses a patch once."""
    patches = []
    for _ in range(2):
        z = rng.uniform(0.0, z_far * 0.7)
        half = (rng.uniform(8.0, 20.0), rng.uniform(10.0, 30.0))
        x = side * (outer + 2.0 + half[0])
        farthest = math.hypot(abs(x) + half[0], z + half[1])
        max_slope = 0.5 * camera_height / farthest
        count = 3
        wavenumber = 2 * np.pi / rng.uniform(4.0, 20.0, count)
        amplitude = np.full(count, max_slope / wavenumber.sum())
        angle = rng.uniform(0, np.pi, count)
        waves = np.stack(
            [amplitude, wavenumber * np.cos(angle), wavenumber * np.sin(angle), rng.uniform(0, 6.3, count)], 1
        )
        patches.append(
            HeightField(
                motion=RigidMotion.fixed([x, -float(amplitude.sum()) - 0.02, z], UPRIGHT),
                half_size=half,
                waves=waves,
                shading=rng.uniform(*shading_range),
                **common.textured(bank, (2 * half[0], 2 * half[1]), 0.03, group="ground"),
            )
        )
    return patches


FAMILY = SceneFamily("driving", DrivingConfig, sample, check)

"""The ``indoor`` family: a room, a table with clutter, a hand-held stereo rig (baseline ``indoor.baseline_m``).

World frame: x right, y down, z forward; the floor is ``y = 0``. The room is a box seen from inside
(walls, floor and ceiling with their own textures, posters on the walls); the rig is held 1.1-1.6 m
above the floor near the back wall, pitched down towards a table, and moves as a hand does (bounded
translation and rotation speeds, periods of a fraction of a second to two seconds). Clutter at
``clutter_distance_m``: on the table (balls and fruit, books and boxes, cups and bottles, pens,
cloth draped over it as a height field, a dish rack as a lattice), a chair (a box seat, rod legs, a
railing back) and things on the floor and on a shelf.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from evstereo.synthetic.checks import check_finite, count_range, fail, non_negative, positive, value_range
from evstereo.synthetic.families import common
from evstereo.synthetic.families.driving import UPRIGHT
from evstereo.synthetic.families.family import SceneFamily, WholeConfig, no_cross_checks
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
class IndoorConfig:
    """The ``indoor`` family: a room, a table with clutter, a hand-held rig.

    Attributes:
        baseline_m: the rig's baseline in this family (a hand-held pair: MVSEC's stereo DAVIS rig
            has about 10 cm; Zhu et al., RA-L 2018), replacing ``rig.baseline_m``.
        room_width_m, room_depth_m, room_height_m: the room (walls, floor, ceiling: a box seen from inside).
        clutter_distance_m: distance from the camera of the clutter (objects on and around the table).
        num_clutter: inclusive range of the number of clutter objects.
        speed_mps: largest speed of the hand-held rig along each axis.
        angular_speed_dps: largest angular speed about its x (pitch), y (yaw), z (roll) axes.
        motion_period_s: periods of the hand's motion (sinusoids).
    """

    baseline_m: float = 0.1
    room_width_m: tuple[float, float] = (3.5, 7.0)
    room_depth_m: tuple[float, float] = (4.0, 8.0)
    room_height_m: tuple[float, float] = (2.4, 3.2)
    clutter_distance_m: tuple[float, float] = (0.5, 4.0)
    num_clutter: tuple[int, int] = (8, 25)
    speed_mps: tuple[float, float, float] = (0.3, 0.2, 0.2)
    angular_speed_dps: tuple[float, float, float] = (15.0, 25.0, 8.0)
    motion_period_s: tuple[float, float] = (0.3, 2.0)

    def __post_init__(self):
        check_finite(self, "indoor.")
        positive("indoor.baseline_m", self.baseline_m)
        for name in (
            "room_width_m",
            "room_depth_m",
            "room_height_m",
            "clutter_distance_m",
            "motion_period_s",
        ):
            value_range(f"indoor.{name}", getattr(self, name), 0)
        if self.room_height_m[0] < 2.0 or self.room_width_m[0] < 2.0 or self.room_depth_m[0] < 2.5:
            fail(
                "indoor.room_*_m",
                (self.room_width_m, self.room_depth_m, self.room_height_m),
                "rooms of at least 2 m wide, 2.5 m deep, 2 m high",
            )
        count_range("indoor.num_clutter", self.num_clutter)
        for name in ("speed_mps", "angular_speed_dps"):
            for value in getattr(self, name):
                non_negative(f"indoor.{name}", value)


def hand_held_rig(rig: StereoRig, config: WholeConfig) -> StereoRig:
    """The configured rig with the hand-held baseline ``indoor.baseline_m``."""
    return dataclasses.replace(rig, baseline_m=float(config.indoor.baseline_m))


TEXEL_M = 0.004
# Local frame of an upright lattice facing the rig: x along world x, y up, z towards -z (the rig).
FACING_RIG = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]]).T


def sample(rng: np.random.Generator, rig: StereoRig, config: WholeConfig, duration_s: float) -> Scene:
    """An ``indoor`` scene (``rig`` should already carry ``indoor.baseline_m``)."""
    indoor = config.indoor
    bank = TextureBank(rng, config.appearance, common.bank_side(rig))
    lighting = common.random_lighting(rng, config.appearance, duration_s)
    shading_range = config.appearance.shading
    width, depth, height = (
        rng.uniform(*r) for r in (indoor.room_width_m, indoor.room_depth_m, indoor.room_height_m)
    )
    camera = np.array([rng.uniform(-0.2, 0.2) * width, -rng.uniform(1.1, 1.6), rng.uniform(0.5, 1.0)])
    # The table's near edge is 0.1-1 m beyond the nearest clutter distance: its clutter is near.
    near = indoor.clutter_distance_m[0]
    table_half = (rng.uniform(0.4, 0.8), rng.uniform(0.3, 0.5))
    table_distance = near + table_half[1] + rng.uniform(0.1, 1.0)
    table_distance = float(min(table_distance, depth - camera[2] - table_half[1] - 0.3))
    pitch_down = np.arctan2(-camera[1] - 0.75, table_distance) * rng.uniform(0.7, 1.1)
    rig_motion = RigTrajectory(
        SmoothPath.random(rng, indoor.speed_mps, indoor.motion_period_s, through=camera),
        SmoothPath.random(
            rng, np.deg2rad(indoor.angular_speed_dps), indoor.motion_period_s,
            through=[-pitch_down, rng.uniform(-0.2, 0.2), 0.0],
        ),
    )  # fmt: skip
    surfaces = [_room(rng, bank, width, depth, height, shading_range)]
    surfaces += _posters(rng, bank, width, depth, height)
    table_centre = np.array([camera[0] + rng.uniform(-0.3, 0.3), -0.75, camera[2] + table_distance])
    surfaces += _table(rng, bank, table_centre, table_half, shading_range)
    count = int(rng.integers(indoor.num_clutter[0], indoor.num_clutter[1] + 1))
    for _ in range(count):
        if rng.random() < 0.7:
            spot = table_centre + [
                rng.uniform(-0.9, 0.9) * table_half[0],
                -0.02,
                rng.uniform(-0.9, 0.9) * table_half[1],
            ]
        else:
            distance = rng.uniform(*indoor.clutter_distance_m)
            spot = np.array([camera[0] + rng.uniform(-0.6, 0.6) * distance, 0.0, camera[2] + distance])
            spot[0] = np.clip(spot[0], -width / 2 + 0.3, width / 2 - 0.3)
            spot[2] = np.clip(spot[2], camera[2] + 0.5, depth - 0.3)
        surfaces.append(_clutter(rng, bank, spot, shading_range))
    surfaces += _chair(rng, bank, table_centre, table_half, shading_range)
    scene = Scene(tuple(surfaces), rig_motion, float(duration_s), lighting)
    return common.enforce_disparity_limit(scene, rig, config.max_disparity_px, 1, "indoor scene")


def _room(rng, bank, width, depth, height, shading_range) -> Box:
    """The room: a box seen from inside, one texture per face (floor, ceiling, walls) in the box layout."""
    half = (width / 2, height / 2, depth / 2)
    cell = 2 * max(half)
    texture = common.textured(bank, (3 * cell, 2 * cell), 0.01)
    image = texture["texture"]
    texel = texture["texel_m"]
    side = int(round(cell / texel))
    rows, cols = image.shape
    # Faces in the box layout (raycast._surface): -x, +x, -y (ceiling), +y (floor), -z, +z.
    for face in range(6):
        r0 = int(round(rows / 2 + (face // 3 - 1) * side))
        c0 = int(round(cols / 2 + (face % 3 - 1.5) * side))
        r0, c0 = max(r0, 0), max(c0, 0)
        patch = image[r0 : r0 + side, c0 : c0 + side]
        if patch.size == 0:
            continue
        group = "ground" if face == 3 else None
        weak = face == 2 or rng.random() < 0.4
        patch[:] = bank.texture(patch.shape[0], patch.shape[1], group=group, weak=weak)
    return Box(
        motion=RigidMotion.fixed([0.0, -height / 2, depth / 2]),
        half_size=half,
        shading=rng.uniform(*shading_range),
        **texture,
    )


def _posters(rng, bank, width, depth, height):
    posters = []
    for _ in range(int(rng.integers(1, 4))):
        half = (rng.uniform(0.2, 0.6), rng.uniform(0.2, 0.5))
        corners = np.array(
            [[half[0], half[1]], [-half[0], half[1]], [-half[0], -half[1]], [half[0], -half[1]]]
        )
        outline = corners[np.argsort(np.arctan2(corners[:, 1], corners[:, 0]))]
        centre = [rng.uniform(-0.35, 0.35) * width, -rng.uniform(1.2, height - 0.6), depth - 0.01]
        posters.append(
            PlanarSurface(
                SmoothPath.fixed(centre),
                np.array([1.0, 0, 0]),
                np.array([0, -1.0, 0]),
                outline,
                **common.textured(bank, (2 * half[0], 2 * half[1]), 0.004),
            )
        )
    return posters


def _table(rng, bank, centre, half, shading_range):
    shading = rng.uniform(*shading_range)
    top = (half[0], 0.02, half[1])
    cell = 2 * max(top)
    parts = [
        Box(
            motion=RigidMotion.fixed(centre),
            half_size=top,
            shading=shading,
            **common.textured(bank, (3 * cell, 2 * cell), TEXEL_M * 2),
        )
    ]
    leg_radius = rng.uniform(0.015, 0.035)
    for sx in (-1, 1):
        for sz in (-1, 1):
            foot = centre + [sx * (half[0] - 0.05), 0.375, sz * (half[1] - 0.05)]
            parts.append(common.thin_rod(rng, bank, foot, UPRIGHT, leg_radius, 0.365, TEXEL_M, shading))
    return parts


def _clutter(rng, bank, spot, shading_range):
    """One object standing at ``spot`` (its lowest point there)."""
    shading = rng.uniform(*shading_range)
    kind = rng.choice(
        ["ball", "box", "cup", "capsule", "pen", "cloth", "rack"], p=[0.2, 0.25, 0.2, 0.08, 0.12, 0.08, 0.07]
    )
    spot = np.asarray(spot, np.float64)
    if kind == "ball":
        radii = (rng.uniform(0.03, 0.12),) * 3 if rng.random() < 0.6 else tuple(rng.uniform(0.03, 0.1, 3))
        mean = float(np.mean(radii))
        return Ellipsoid(
            motion=RigidMotion.fixed(spot - [0, radii[1], 0], common.random_rotation(rng)),
            radii=radii,
            shading=shading,
            **common.textured(bank, (2 * np.pi * mean, np.pi * mean), TEXEL_M),
        )
    if kind == "box":
        half = tuple(rng.uniform(0.03, 0.18, 3))
        turn = common.with_rotation(np.eye(3), [0.0, rng.uniform(0, np.pi), 0.0])
        cell = 2 * max(half)
        return Box(
            motion=RigidMotion.fixed(spot - [0, half[1], 0], turn),
            half_size=half,
            shading=shading,
            **common.textured(bank, (3 * cell, 2 * cell), TEXEL_M),
        )
    if kind in ("cup", "capsule"):
        radius, half = rng.uniform(0.025, 0.06), rng.uniform(0.04, 0.14)
        lift = half + (radius if kind == "capsule" else 0.0)
        return Cylinder(
            motion=RigidMotion.fixed(spot - [0, lift, 0], UPRIGHT),
            radius=radius,
            half_length=half,
            ends="round" if kind == "capsule" else "flat",
            shading=shading,
            **common.textured(bank, (2 * np.pi * radius, 2 * (half + 3 * radius)), TEXEL_M),
        )
    if kind == "pen":
        radius, half = rng.uniform(0.003, 0.007), rng.uniform(0.06, 0.12)
        lying = common.with_rotation(
            np.array([[0, 0, 1.0], [0, 1.0, 0], [-1.0, 0, 0]]).T, [0, rng.uniform(0, np.pi), 0]
        )
        return common.thin_rod(rng, bank, spot - [0, radius, 0], lying, radius, half, 0.002, shading)
    if kind == "cloth":
        half = (rng.uniform(0.15, 0.4), rng.uniform(0.15, 0.35))
        count = 3
        wavenumber = 2 * np.pi / rng.uniform(0.08, 0.4, count)
        amplitude = rng.uniform(0.005, 0.02, count)
        amplitude *= min(1.0, 0.3 / float((amplitude * wavenumber).sum()))
        angle = rng.uniform(0, np.pi, count)
        waves = np.stack(
            [amplitude, wavenumber * np.cos(angle), wavenumber * np.sin(angle), rng.uniform(0, 6.3, count)], 1
        )
        return HeightField(
            motion=RigidMotion.fixed(spot - [0, amplitude.sum() + 0.003, 0], UPRIGHT),
            half_size=half,
            waves=waves,
            shading=shading,
            **common.textured(bank, (2 * half[0], 2 * half[1]), TEXEL_M),
        )
    half = (rng.uniform(0.1, 0.25), rng.uniform(0.06, 0.15))
    pitch = rng.uniform(0.012, 0.03)
    bar = rng.uniform(0.002, 0.005)
    return Lattice(
        motion=RigidMotion.fixed(
            spot - [0, half[1], 0], common.with_rotation(FACING_RIG, [0, rng.uniform(-0.6, 0.6), 0])
        ),
        half_size=half,
        pitch_x=pitch,
        bar_x=bar,
        pitch_y=2 * half[1] - bar if rng.random() < 0.5 else pitch,
        bar_y=bar,
        shading=shading,
        **common.textured(bank, (2 * half[0], 2 * half[1]), TEXEL_M),
    )


def _chair(rng, bank, table_centre, table_half, shading_range):
    """A chair beside the table: a box seat on four rod legs, a railing for a back."""
    shading = rng.uniform(*shading_range)
    side = rng.choice([-1.0, 1.0])
    seat = np.array(
        [table_centre[0] + side * (table_half[0] + 0.35), -0.45, table_centre[2] + rng.uniform(-0.2, 0.2)]
    )
    parts = [
        Box(
            motion=RigidMotion.fixed(seat),
            half_size=(0.22, 0.02, 0.22),
            shading=shading,
            **common.textured(bank, (3 * 0.44, 2 * 0.44), TEXEL_M),
        )
    ]
    for sx in (-1, 1):
        for sz in (-1, 1):
            foot = seat + [sx * 0.19, 0.225, sz * 0.19]
            parts.append(common.thin_rod(rng, bank, foot, UPRIGHT, 0.012, 0.215, TEXEL_M, shading))
    parts.append(
        Lattice(
            motion=RigidMotion.fixed(seat + [0, -0.25, 0.21], FACING_RIG),
            half_size=(0.22, 0.23),
            pitch_x=rng.uniform(0.05, 0.11),
            bar_x=0.015,
            pitch_y=0.46 - 0.03,
            bar_y=0.03,
            shading=shading,
            **common.textured(bank, (0.44, 0.46), TEXEL_M),
        )
    )
    return parts


FAMILY = SceneFamily("indoor", IndoorConfig, sample, no_cross_checks, hand_held_rig)

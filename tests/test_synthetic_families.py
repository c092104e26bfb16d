"""The scene families (planes, flying, driving, indoor), their mixture, and the natural textures."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from evstereo.synthetic import (
    FAMILIES,
    FamilyWeights,
    family_rig,
    generate,
    get_preset,
    ground_truth_disparity,
    read_meta,
    render_view,
    sample_family,
    sequence_jobs,
    simulate_job,
)
from evstereo.synthetic.config import MIN_STORABLE_DISPARITY_PX
from evstereo.synthetic.generator import family_counts
from evstereo.synthetic.natural import PHOTO_FILES, available_photos, dead_leaves, power_law_noise
from evstereo.synthetic.primitives import Cylinder, HeightField, Lattice

DURATION_S = 0.3
SRC = str(Path(__file__).resolve().parents[1] / "src")


@pytest.fixture(scope="module", params=FAMILIES)
def family_scene(request):
    config = get_preset("tiny")
    rig = family_rig(config, request.param)
    return (
        request.param,
        config,
        rig,
        sample_family(request.param, np.random.default_rng(11), rig, config, DURATION_S),
    )


def test_every_pixel_sees_a_surface_whose_disparity_stays_in_range(family_scene):
    family, config, rig, scene = family_scene
    high = config.planes.disparity_range_px[1] if family == "planes" else config.max_disparity_px
    for t in np.linspace(0, DURATION_S, 3):
        for camera in ("left", "right"):
            view = render_view(scene, rig, camera, float(t), with_intensity=False)
            assert np.all(view.surface >= 0), (family, camera, t)
        disparity = ground_truth_disparity(scene, rig, float(t))
        valid = disparity[disparity > 0]
        assert valid.size > 0.75 * disparity.size
        assert valid.min() >= 2 * MIN_STORABLE_DISPARITY_PX and valid.max() <= high + 1e-4, family


def test_families_have_their_kinds_of_things(family_scene):
    family, config, rig, scene = family_scene
    kinds = {type(s).__name__ for s in scene.surfaces}
    if family == "flying":
        # A background and the objects (some dropped when they come nearer than the disparity limit).
        assert 1 <= len(scene.surfaces) - 1 <= config.flying.num_objects[1]
    if family == "driving":
        # Poles and wires (thin rods), fences (lattices), terrain (height fields), and the sky.
        assert {"Cylinder", "Lattice", "HeightField", "Box", "PlanarSurface"} <= kinds
        assert any(isinstance(s, Cylinder) and s.thin for s in scene.surfaces)
    if family == "indoor":
        assert rig.baseline_m == config.indoor.baseline_m
        assert {"Box", "Cylinder"} <= kinds
    if family == "planes":
        assert kinds == {"PlanarSurface"}


def test_driving_sees_the_sky_below_half_a_pixel_and_its_hood_has_no_ground_truth():
    config = get_preset("demo")
    rig = family_rig(config, "driving")
    scene = sample_family("driving", np.random.default_rng(3), rig, config, 0.5)
    disparity = ground_truth_disparity(scene, rig, 0.2)
    valid = disparity[disparity > 0]
    assert valid.min() < 0.5  # the sky and the far road: disparities near 0 are in the data
    hood_rows = int(round(config.driving.hood_fraction * rig.height))
    assert np.all(disparity[-hood_rows + 1 :] == 0)
    assert (disparity[: rig.height // 2] > 0).mean() > 0.9


def test_the_height_fields_of_a_scene_are_crossed_once_by_every_ray():
    config = get_preset("demo")
    for family in ("driving", "indoor", "flying"):
        rig = family_rig(config, family)
        scene = sample_family(family, np.random.default_rng(5), rig, config, 0.5)
        for sheet in (s for s in scene.surfaces if isinstance(s, HeightField)):
            assert sheet.max_slope < 1.0


def test_flying_objects_come_in_every_shape():
    config = get_preset("demo")
    rig = family_rig(config, "flying")
    kinds = set()
    for seed in range(3):
        scene = sample_family("flying", np.random.default_rng(seed), rig, config, 0.5)
        kinds |= {type(s).__name__ for s in scene.surfaces}
    assert kinds == {"PlanarSurface", "Ellipsoid", "Box", "Cylinder", "HeightField", "Lattice"}


def test_lattices_and_thin_rods_appear_in_the_mixture():
    config = get_preset("demo")
    found = set()
    for family in ("flying", "driving", "indoor"):
        rig = family_rig(config, family)
        scene = sample_family(family, np.random.default_rng(7), rig, config, 0.5)
        found |= {
            type(s).__name__ for s in scene.surfaces if isinstance(s, (Lattice, Cylinder)) and s.coverage
        }
    assert found == {"Lattice", "Cylinder"}


def test_sequences_are_shared_among_families_by_weight():
    assert family_counts({"planes": 1, "flying": 1, "driving": 1, "indoor": 1}, 6) == {
        "planes": 2,
        "flying": 2,
        "driving": 1,
        "indoor": 1,
    }
    assert family_counts({"planes": 2, "flying": 0, "driving": 0, "indoor": 1}, 2) == {
        "planes": 1,
        "flying": 0,
        "driving": 0,
        "indoor": 1,
    }
    config = get_preset("demo")
    names = [job.name for job in sequence_jobs(config)]
    assert len(names) == 32 and len(set(names)) == 32
    assert sum(n.startswith("synth_indoor_test_") for n in names) == 2
    assert all(n.split("_")[1] in FAMILIES for n in names)


def test_a_family_sequence_does_not_depend_on_the_other_families():
    mixture = get_preset("tiny")
    dataset = dataclasses.replace(mixture.dataset, num_train_sequences=1, num_test_sequences=0)
    alone = dataclasses.replace(mixture, families=FamilyWeights.only("indoor"), dataset=dataset)
    job = next(j for j in sequence_jobs(mixture) if j.family == "indoor" and j.split == "train")
    assert job == sequence_jobs(alone)[0]
    a, b = simulate_job(mixture, job, seed=4), simulate_job(alone, job, seed=4)
    np.testing.assert_array_equal(a.events["left"].t, b.events["left"].t)
    np.testing.assert_array_equal(a.disparity, b.disparity)


@pytest.mark.parametrize("family", FAMILIES)
def test_each_family_generates_a_tree_that_records_its_family(family, tmp_path):
    tiny = get_preset("tiny")
    dataset = dataclasses.replace(
        tiny.dataset, num_train_sequences=1, num_test_sequences=0, frames_per_sequence=3
    )
    config = dataclasses.replace(tiny, families=FamilyWeights.only(family), dataset=dataset)
    root = generate(config, tmp_path / family, seed=2, workers=1, progress=False)
    meta = read_meta(root)
    (summary,) = meta.sequences
    assert summary["family"] == family and summary["name"] == f"synth_{family}_train_00"
    assert summary["events_left"] > 100 and summary["valid_disparity_fraction"] > 0.75
    assert list(meta.summary["families"]) == [family]


def test_the_photographs_come_from_the_allow_list_and_are_installed():
    allowed = {
        "astronaut.png", "brick.png", "camera.png", "chelsea.png", "coffee.png", "coins.png", "grass.png",
        "gravel.png", "hubble_deep_field.jpg", "moon.png", "page.png", "rocket.jpg", "text.png",
        "grace_hopper.jpg", "jacksboro_fault_dem.npz", "topobathy.npz",
    }  # fmt: skip
    assert {name for _, name in PHOTO_FILES} == allowed
    photos = available_photos()
    assert set(photos) <= allowed and {"brick.png", "grace_hopper.jpg", "gravel.png"} <= set(photos)
    for image in photos.values():
        assert image.dtype == np.float32 and 0 <= image.min() and image.max() <= 1 and image.std() > 0.05


def test_power_law_noise_has_the_requested_spectrum():
    alpha = 2.0
    field = power_law_noise(np.random.default_rng(0), 256, 256, alpha)
    spectrum = np.abs(np.fft.rfft2(field - field.mean())) ** 2
    fy = np.fft.fftfreq(256)[:, None]
    fx = np.fft.rfftfreq(256)[None, :]
    radius = np.sqrt(fx**2 + fy**2)
    bands = np.geomspace(0.01, 0.3, 12)
    power = [spectrum[(radius >= a) & (radius < b)].mean() for a, b in zip(bands[:-1], bands[1:])]
    slope = np.polyfit(np.log(np.sqrt(bands[:-1] * bands[1:])), np.log(power), 1)[0]
    assert slope == pytest.approx(-alpha, abs=0.3)  # clipping at the percentiles bends it a little


def test_dead_leaves_are_flat_patches_with_edges_at_many_scales():
    texture = dead_leaves(np.random.default_rng(1), 200, 200, 1.0, 40.0)
    assert texture.dtype == np.float32 and texture.shape == (200, 200)
    assert 0 <= texture.min() and texture.max() <= 1 and texture.std() > 0.1
    # Flat inside the leaves: most neighbouring pixels are (almost) equal; edges everywhere else.
    steps = np.abs(np.diff(texture, axis=1))
    assert 0.3 < (steps < 1e-3).mean() < 0.95


def test_the_configuration_is_built_from_the_family_registry():
    from dataclasses import FrozenInstanceError, fields

    from evstereo.synthetic.config import SynthConfig
    from evstereo.synthetic.families import REGISTRY

    config = SynthConfig()
    names = [f.name for f in fields(SynthConfig)]
    assert names[names.index("appearance") + 1 : names.index("motion")] == list(REGISTRY) == list(FAMILIES)
    assert [f.name for f in fields(FamilyWeights)] == list(REGISTRY)
    for name, family in REGISTRY.items():
        assert family.name == name and isinstance(getattr(config, name), family.config)
        with pytest.raises(FrozenInstanceError):
            setattr(getattr(config, name), fields(family.config)[0].name, None)


def test_reading_the_bundled_photographs_prints_nothing_on_standard_error():
    """libpng writes its iCCP warning straight to file descriptor 2: only a real process sees it."""
    import subprocess
    import sys

    from evstereo.synthetic.natural import _data_folder

    with_profile = [
        name
        for package, name in PHOTO_FILES
        if name.endswith(".png")
        and (_data_folder(package) / name).is_file()
        and b"iCCP" in (_data_folder(package) / name).read_bytes()
    ]
    if not with_profile:
        pytest.skip("this scikit-image ships no photograph with an ICC profile")
    code = "from evstereo.synthetic.natural import available_photos; print(len(available_photos()))"
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env={**os.environ, "PYTHONPATH": SRC}
    )
    assert done.returncode == 0, done.stderr
    assert done.stderr == "" and int(done.stdout) >= len(with_profile)


def test_a_photograph_without_its_colour_profile_decodes_to_the_same_pixels():
    from evstereo.synthetic.natural import _data_folder, without_colour_profile

    folder = _data_folder("skimage")
    png = (folder / "page.png").read_bytes() if folder is not None else b""
    if b"iCCP" not in png:
        pytest.skip("scikit-image's page.png is absent or has no ICC profile here")
    stripped = without_colour_profile(png)
    assert b"iCCP" not in stripped and len(stripped) < len(png)

    def decode(data: bytes) -> np.ndarray:
        return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)

    np.testing.assert_array_equal(decode(stripped), decode(png))
    # Bytes that are no chunk sequence are left to the decoder: unchanged.
    assert without_colour_profile(png[:40]) == png[:40]
    assert without_colour_profile(b"not a png") == b"not a png"

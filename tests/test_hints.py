"""Hints: the network's three ways of reading them, their sources, the data set and the files."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import yaml

from evstereo.config import ConfigError
from evstereo.data import DsecStereo
from evstereo.data.config import HintConfig
from evstereo.data.hint_files import HintFolder, HintFrame, LidarHints, lidar_transform, project_points
from evstereo.data.hints import HintError, HintMaps, HintRequest, SimulatedLidar, check_hint_maps
from evstereo.disparity_io import write_disparity_png
from evstereo.errors import InvalidArgumentError
from evstereo.experiment.config import experiment_from_dict
from evstereo.guidance import TrainingHints, hint_source_from_spec
from evstereo.models import create_model
from evstereo.models.config import ModelConfig
from evstereo.models.hints import HintCostModulation, hallucinate, pool_hints


def batch(height=48, width=64, hints: tuple[torch.Tensor, torch.Tensor] | None = None) -> dict:
    generator = torch.Generator().manual_seed(0)
    values = {
        f"{side}_mes": torch.randint(-1, 2, (1, 10, height, width), generator=generator).float()
        for side in ("left", "right")
    }
    values |= {
        f"{side}_motion": torch.rand(1, 1, height, width, generator=generator) for side in ("left", "right")
    }
    if hints is not None:
        values["hint_disparity"], values["hint_confidence"] = hints
    return values


def sparse_hints(height=48, width=64, value=6.0, step=5) -> tuple[torch.Tensor, torch.Tensor]:
    confidence = torch.zeros(1, 1, height, width)
    confidence[..., ::step, ::step] = 1
    return torch.full((1, 1, height, width), value) * confidence, confidence


def test_a_model_without_hint_support_refuses_hints():
    model = create_model(ModelConfig(preset="small"))
    with pytest.raises(InvalidArgumentError, match="without hint support"):
        model(batch(hints=sparse_hints()))


@pytest.mark.parametrize("switch", ["hint_cost", "hint_refinement", "hint_hallucination"])
def test_each_hint_switch_changes_the_output_and_runs_without_hints(switch):
    torch.manual_seed(0)
    model = create_model(ModelConfig(preset="small", **{switch: True})).eval()
    with torch.no_grad():
        plain = model(batch())["disparity"]
        guided = model(batch(hints=sparse_hints()))["disparity"]
        empty = model(batch(hints=(torch.zeros(1, 1, 48, 64), torch.zeros(1, 1, 48, 64))))["disparity"]
    assert plain.shape == guided.shape == (1, 1, 48, 64)
    assert not torch.allclose(plain, guided)
    torch.testing.assert_close(plain, empty)  # confidence 0 everywhere: no hint at all


def test_the_cost_gains_learn():
    model = create_model(ModelConfig(preset="small", hint_cost=True))
    model(batch(hints=sparse_hints()))["disparity"].mean().backward()
    assert model.hint_modulation.gains.grad is not None and model.hint_modulation.gains.grad.abs().sum() > 0


def test_pooling_keeps_the_most_confident_hint_in_units_of_the_stride():
    disparity = torch.zeros(1, 1, 6, 6)
    confidence = torch.zeros(1, 1, 6, 6)
    disparity[0, 0, 1, 2], confidence[0, 0, 1, 2] = 9.0, 0.4
    disparity[0, 0, 2, 0], confidence[0, 0, 2, 0] = 12.0, 0.9
    pooled, weight = pool_hints(disparity, confidence, 3)
    assert pooled[0, 0, 0, 0] == pytest.approx(4.0) and weight[0, 0, 0, 0] == pytest.approx(0.9)
    assert weight[0, 0, 1, 1] == 0


def test_cost_modulation_peaks_at_the_hinted_candidate():
    modulation = HintCostModulation((3,), gain=5.0, width=1.0)
    volume = torch.zeros(1, 8, 4, 4)
    disparity = torch.zeros(1, 1, 12, 12)
    confidence = torch.zeros(1, 1, 12, 12)
    disparity[0, 0, 3, 3], confidence[0, 0, 3, 3] = 15.0, 1.0  # 5 candidates at stride 3
    (out,) = modulation([volume], (disparity, confidence))
    assert int(out[0, :, 1, 1].argmax()) == 5
    assert out[0, :, 0, 0].abs().max() == 0


def test_hallucination_writes_the_same_pattern_at_both_ends_of_each_hint():
    height, width, levels = 20, 30, 4
    mes = torch.zeros(2, levels, height, width)
    disparity = torch.zeros(1, 1, height, width)
    confidence = torch.zeros(1, 1, height, width)
    disparity[0, 0, 10, 20], confidence[0, 0, 10, 20] = 7.0, 1.0
    out, motion = hallucinate(mes, torch.zeros(2, 1, height, width), (disparity, confidence), radius=1)
    left, right = out[0], out[1]
    patch_left = left[:, 9:12, 19:22]
    patch_right = right[:, 9:12, 12:15]
    assert patch_left.abs().sum() > 0
    torch.testing.assert_close(patch_left, patch_right)
    assert left.abs().sum() == patch_left.abs().sum() and right.abs().sum() == patch_right.abs().sum()
    assert motion[0, 0, 10, 20] == 1 and motion[1, 0, 10, 13] == 1
    assert mes.abs().sum() == 0  # the inputs are not changed


def request(truth: np.ndarray | None, sequence="seq", timestamp=1000) -> HintRequest:
    height, width = truth.shape if truth is not None else (8, 8)
    return HintRequest(
        sequence, 0, timestamp, 0, height, width, truth, lambda: (_ for _ in ()).throw(AssertionError)
    )


def test_simulated_lidar_draws_its_density_and_noise_the_same_way_for_a_frame():
    truth = np.full((100, 100), 20.0, np.float32)
    truth[:50] = 0  # half the pixels have no ground truth
    lidar = SimulatedLidar(density=0.1, noise_px=0.5, outliers=0.0, max_disparity=48)
    hints = lidar(request(truth))
    assert hints.density == pytest.approx(0.05, abs=1e-3)
    assert (hints.confidence[:50] == 0).all()
    errors = hints.disparity[hints.confidence > 0] - 20
    assert 0.3 < errors.std() < 0.7
    np.testing.assert_array_equal(lidar(request(truth)).disparity, hints.disparity)
    assert not np.array_equal(lidar(request(truth, timestamp=2000)).disparity, hints.disparity)


def test_simulated_lidar_needs_ground_truth():
    with pytest.raises(HintError, match="need ground truth"):
        SimulatedLidar(0.05)(request(None))


def test_training_hints_mix_nothing_lidar_and_proxies():
    truth = np.full((40, 40), 10.0, np.float32)
    never = TrainingHints(HintConfig(probability=0.0), 48)
    assert never(request(truth), torch.Generator().manual_seed(0)).density == 0
    lidar_only = TrainingHints(HintConfig(probability=1.0, proxy_share=0.0, density=(0.02, 0.2)), 48)
    densities = [lidar_only(request(truth), torch.Generator().manual_seed(s)).density for s in range(20)]
    assert min(densities) >= 0.019 and max(densities) <= 0.201 and len(set(densities)) > 5


@pytest.mark.parametrize(
    "spec, message",
    [
        ("gt:0", "DENSITY in"),
        ("gt:x", "with numbers"),
        ("gt:0.1:2:3", "DENSITY"),
        ("lidar", "expected one of"),
    ],
)
def test_bad_hint_specs_are_refused(spec, message):
    with pytest.raises(HintError, match=message):
        hint_source_from_spec(spec, 48)


def test_hint_specs():
    assert hint_source_from_spec("none", 48) is None
    lidar = hint_source_from_spec("gt:0.05", 48)
    assert (lidar.density, lidar.noise_px) == (0.05, 0.5)
    assert "ground truth" in lidar.describe()


@pytest.mark.parametrize(
    "disparity, confidence, message",
    [
        (np.zeros((4, 5)), np.zeros((4, 4)), "the frame is 4x4"),
        (np.full((4, 4), np.nan), np.ones((4, 4)), "NaN"),
        (np.full((4, 4), -1.0), np.ones((4, 4)), "must be in"),
        (np.full((4, 4), 60.0), np.ones((4, 4)), "must be in"),
        (np.zeros((4, 4)), np.full((4, 4), 2.0), "confidence"),
    ],
)
def test_bad_hint_maps_are_refused(disparity, confidence, message):
    hints = HintMaps(disparity.astype(np.float32), confidence.astype(np.float32))
    with pytest.raises(HintError, match=message):
        check_hint_maps(hints, 4, 4, 48, "frame 3")


def test_experiment_refuses_training_hints_for_an_unguided_model():
    with pytest.raises(ConfigError, match="model reads none"):
        experiment_from_dict({"model": {"preset": "small"}, "data": {"hints": {"probability": 0.5}}})
    experiment_from_dict({"model": {"preset": "small_guided"}, "data": {"hints": {"probability": 0.5}}})


def test_dataset_hints_are_cropped_and_flipped_with_the_ground_truth(tiny_tree):
    dataset = DsecStereo(tiny_tree, "train", augment=True, crop=(32, 48), vflip_probability=0.5)
    dataset.augmentation_seed = 3
    dataset.hint_source = SimulatedLidar(density=1.0, max_disparity=1000)
    for index in range(3):
        sample = dataset[index]
        hinted = sample["hint_confidence"] > 0
        assert sample["hint_disparity"].shape == sample["disparity"].shape == (1, 32, 48)
        torch.testing.assert_close(hinted, sample["valid"])
        torch.testing.assert_close(sample["hint_disparity"][hinted], sample["disparity"][hinted])


def frames_of(dataset: DsecStereo) -> list[HintFrame]:
    return [
        HintFrame(s.name, int(t), int(i))
        for s in dataset.sequences
        for t, i in zip(s.timestamps, s.file_indices)
    ]


def test_a_hint_folder_of_dsec_pngs_and_depth_maps(tiny_tree, tmp_path):
    dataset = DsecStereo(tiny_tree, "test")
    sequence = dataset.sequences[0]
    folder = tmp_path / "hints" / sequence.name
    folder.mkdir(parents=True)
    truth = sequence.disparity(1)
    sparse = np.where(np.arange(truth.size).reshape(truth.shape) % 7 == 0, truth, 0)
    write_disparity_png(folder / f"{int(sequence.file_indices[1]):06d}.png", sparse)
    depth = np.where(sparse > 0, 50.0 / np.maximum(sparse, 1e-6), 0)
    np.save(folder / f"{int(sequence.timestamps[2])}.npy", depth)
    source = HintFolder(tmp_path / "hints", frames_of(dataset), dataset.height, dataset.width, 1000, 50.0)
    dataset.hint_source = source
    by_png, by_depth, without = dataset[1], dataset[2], dataset[0]
    kept = sparse > 0
    np.testing.assert_allclose(by_png["hint_disparity"][0].numpy()[kept], sparse[kept], atol=1 / 256)
    np.testing.assert_allclose(by_depth["hint_disparity"][0].numpy()[kept], sparse[kept], rtol=1e-5)
    assert without["hint_confidence"].sum() == 0


@pytest.mark.parametrize(
    "name, content, message",
    [
        ("999999.png", "png", "names no frame"),
        ("notes.txt", "text", "not a hint file"),
        ("FIRST.npy", "nan", "NaN"),
        ("FIRST.npy", "negative", "negative depth"),
        ("FIRST.npy", "small", "shape"),
        ("FIRST.png", "big", "expected"),
        ("FIRST.npy", "near", "must be in"),
    ],
)
def test_bad_hint_files_are_refused_naming_the_file(tiny_tree, tmp_path, name, content, message):
    dataset = DsecStereo(tiny_tree, "test")
    sequence = dataset.sequences[0]
    folder = tmp_path / "hints" / sequence.name
    folder.mkdir(parents=True)
    path = folder / name.replace("FIRST", str(int(sequence.timestamps[0])))
    shape = (dataset.height, dataset.width)
    if content == "png":
        write_disparity_png(path, np.ones(shape, np.float32))
    elif content == "big":
        write_disparity_png(path, np.ones((shape[0] + 1, shape[1]), np.float32))
    elif content == "text":
        path.write_text("hello")
    else:
        values = {"nan": np.full(shape, np.nan), "negative": -np.ones(shape), "small": np.ones((2, 2))}
        np.save(path, values.get(content, np.full(shape, 0.01)))
    with pytest.raises(HintError, match=message) as error:
        HintFolder(tmp_path / "hints", frames_of(dataset), dataset.height, dataset.width, 48, 50.0)
    assert str(path) in str(error.value) or content == "big"


def test_depth_hints_without_a_calibration_are_refused(tiny_tree, tmp_path):
    dataset = DsecStereo(tiny_tree, "test")
    sequence = dataset.sequences[0]
    folder = tmp_path / sequence.name
    folder.mkdir()
    np.save(folder / f"{int(sequence.timestamps[0])}.npy", np.ones((dataset.height, dataset.width)))
    with pytest.raises(HintError, match="need the rig's calibration"):
        HintFolder(tmp_path, frames_of(dataset), dataset.height, dataset.width, 48, None)


def identity_lidar(folder, shared_data):
    calibration = folder / "cam_to_cam.yaml"
    calibration.write_bytes((shared_data / "dsec_calibration" / "cam_to_cam.yaml").read_bytes())
    (folder / "cam_to_lidar.yaml").write_text(yaml.safe_dump({"T_lidar_camRect1": np.eye(4).tolist()}))
    return calibration


def test_lidar_points_project_to_the_pixel_and_disparity_of_the_rectified_camera(shared_data, tmp_path):
    from evstereo.calibration import StereoCalibration

    calibration_file = identity_lidar(tmp_path, shared_data)
    calibration = StereoCalibration.from_dsec_yaml(calibration_file)
    transform = lidar_transform(calibration_file)
    target = np.array([0.5, -0.3, 10.0])  # in the rectified left camera, metres
    points = (np.linalg.inv(transform) @ np.append(target, 1.0))[:3][None]
    behind = np.array([[0.0, 0.0, -5.0]]) @ np.linalg.inv(transform)[:3, :3].T
    hints = project_points(np.concatenate([points, behind]), transform, calibration, 192, "scan")
    matrix = calibration.left.rect_camera_matrix
    u = round(matrix[0, 0] * target[0] / target[2] + matrix[0, 2])
    v = round(matrix[1, 1] * target[1] / target[2] + matrix[1, 2])
    assert hints.confidence[v, u] == 1 and hints.density == pytest.approx(1 / hints.confidence.size)
    assert hints.disparity[v, u] == pytest.approx(calibration.focal_baseline / 10.0, rel=1e-5)
    with pytest.raises(HintError, match="none of its 1 LiDAR points"):
        project_points(behind, transform, calibration, 192, "scan")


def test_lidar_without_its_extrinsics_is_refused(shared_data, tmp_path):
    calibration_file = identity_lidar(tmp_path, shared_data)
    (tmp_path / "cam_to_lidar.yaml").unlink()
    with pytest.raises(HintError, match="cam_to_lidar.yaml: not found"):
        LidarHints(tmp_path / "scan.npy", [], calibration_file, 192)
    (tmp_path / "cam_to_lidar.yaml").write_text("T_other: 1\n")
    with pytest.raises(HintError, match="missing field 'T_lidar_camRect1'"):
        lidar_transform(calibration_file)

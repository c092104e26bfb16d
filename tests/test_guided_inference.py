"""Hints through the commands: predict (proxy, a folder), evaluate (gt, proxy), adapt and ONNX export."""

from __future__ import annotations

import importlib.util
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from evstereo.apps.adapt import AdaptJob, AdaptTarget, adapt
from evstereo.cli import main
from evstereo.config import to_dict
from evstereo.disparity_io import read_disparity_png, write_disparity_png
from evstereo.experiment.checkpoint import save_checkpoint
from evstereo.experiment.config import load_experiment
from evstereo.guidance import ProxyHints
from evstereo.inference.onnx_runtime import GUIDED_INPUT_NAMES, OnnxDisparityModel
from evstereo.inference.predictor import Predictor, PredictorOptions
from evstereo.inference.stream import StereoStream
from evstereo.models import create_model
from evstereo.training.trainer import resolve

REPO = Path(__file__).resolve().parents[1]
SEQUENCE = "synth_planes_test_00"
GUIDED = ["model.hint_cost=true", "model.hint_refinement=true"]


@pytest.fixture(scope="module")
def guided_checkpoint(tiny_tree, tmp_path_factory) -> Path:
    """A real checkpoint of the ``tiny`` config reading hints (fresh weights, the cost gains raised
    so that hints visibly change an untrained model's output)."""
    config = resolve(load_experiment(REPO / "configs" / "tiny.yaml", [f"data.root={tiny_tree}", *GUIDED]))
    torch.manual_seed(0)
    model = create_model(config.model)
    with torch.no_grad():
        model.hint_modulation.gains.fill_(50.0)
    path = tmp_path_factory.mktemp("guided") / "guided.pt"
    return save_checkpoint(path, config=to_dict(config), model=model)


def recording(tiny_tree) -> list[str]:
    folder = tiny_tree / "test" / SEQUENCE
    return [str(folder / "events" / c / "events.h5") for c in ("left", "right")] + [
        "--calibration",
        str(folder / "calibration" / "cam_to_cam.yaml"),
        "--rate",
        "40",
        "--max-frames",
        "3",
        "--quiet",
    ]


def disparities(folder: Path) -> list[np.ndarray]:
    return [read_disparity_png(p) for p in sorted((folder / "disparity").glob("*.png"))]


@pytest.mark.slow
def test_predict_with_proxy_hints_and_a_hint_folder(guided_checkpoint, tiny_tree, tmp_path):
    args = ["predict", str(guided_checkpoint), *recording(tiny_tree)]
    assert main([*args, "--out", str(tmp_path / "plain")]) == 0
    assert main([*args, "--out", str(tmp_path / "proxy"), "--hints", "proxy"]) == 0
    plain, proxy = disparities(tmp_path / "plain"), disparities(tmp_path / "proxy")
    assert len(plain) == len(proxy) == 3
    assert all(not np.array_equal(a, b) for a, b in zip(plain, proxy))

    hints = tmp_path / "hints"
    hints.mkdir()
    write_disparity_png(hints / "000001.png", np.full(plain[1].shape, 12.0, np.float32))
    assert main([*args, "--out", str(tmp_path / "folder"), "--hints", str(hints)]) == 0
    folder = disparities(tmp_path / "folder")
    assert np.array_equal(folder[0], plain[0]) and np.array_equal(folder[2], plain[2])
    assert not np.array_equal(folder[1], plain[1])


def test_predict_with_lidar_points(guided_checkpoint, tiny_tree, tmp_path):
    """``--lidar`` alone (no ``--hints``) on a model that reads hints: the points change the frames."""
    calibration = tmp_path / "calibration" / "cam_to_cam.yaml"
    calibration.parent.mkdir()
    shutil.copy(tiny_tree / "test" / SEQUENCE / "calibration" / "cam_to_cam.yaml", calibration)
    (calibration.parent / "cam_to_lidar.yaml").write_text(f"T_lidar_camRect1: {np.eye(4).tolist()}\n")
    grid = np.stack(np.meshgrid(np.linspace(-1, 1, 20), np.linspace(-0.7, 0.7, 15)), -1).reshape(-1, 2)
    points = tmp_path / "points.npy"
    np.save(points, np.concatenate([grid, np.full((len(grid), 1), 2.0)], 1))
    args = ["predict", str(guided_checkpoint), *recording(tiny_tree)]
    args[args.index("--calibration") + 1] = str(calibration)  # the same calibration, with a LiDAR beside it
    assert main([*args, "--out", str(tmp_path / "plain")]) == 0
    assert main([*args, "--out", str(tmp_path / "lidar"), "--lidar", str(points)]) == 0
    plain, lidar = disparities(tmp_path / "plain"), disparities(tmp_path / "lidar")
    assert len(plain) == len(lidar) == 3
    assert all(not np.array_equal(a, b) for a, b in zip(plain, lidar))


def test_the_stream_takes_a_hint_source_per_frame(guided_checkpoint, tiny_tree):
    folder = tiny_tree / "test" / SEQUENCE
    events = [folder / "events" / c / "events.h5" for c in ("left", "right")]
    maps = tuple(p.parent / "rectify_map.h5" for p in events)
    predictor = Predictor(PredictorOptions(guided_checkpoint, rectify_maps=maps, hints="proxy"))
    source = predictor.open_recording(*events)
    first = source.common_range[0]
    timestamp = first + 40_000
    expected = predictor.predict(source, timestamp, "frame")
    seen = []

    def hints(request, generator):
        seen.append(request.timestamp_us)
        return ProxyHints(int(predictor.max_disparity))(request, generator)

    predictor.use_hints(hints)
    assert np.array_equal(predictor.predict(source, timestamp, "frame").disparity, expected.disparity)
    assert seen == [timestamp]


def test_hints_for_a_model_without_hint_support_are_refused_before_anything_is_written(
    untrained_checkpoint, tiny_tree, tmp_path, capsys
):
    out = tmp_path / "out"
    args = [
        "predict",
        str(untrained_checkpoint),
        *recording(tiny_tree),
        "--out",
        str(out),
        "--hints",
        "proxy",
    ]
    assert main(args) == 2
    assert "without hint support" in capsys.readouterr().err and not out.exists()
    code = main(
        [
            "evaluate",
            str(untrained_checkpoint),
            "--data",
            str(tiny_tree),
            "--split",
            "test",
            "--hints",
            "gt:0.05",
        ]
    )
    assert code == 2 and "without hint support" in capsys.readouterr().err
    with pytest.raises(ValueError, match="without hint support"):
        StereoStream.from_checkpoint(untrained_checkpoint, sensor_size=(48, 64), hints="proxy")


def test_a_bad_hint_file_is_named_before_anything_is_written(guided_checkpoint, tiny_tree, tmp_path, capsys):
    hints = tmp_path / "hints"
    hints.mkdir()
    write_disparity_png(hints / "000001.png", np.full((10, 10), 3.0, np.float32))
    out = tmp_path / "out"
    args = [
        "predict",
        str(guided_checkpoint),
        *recording(tiny_tree),
        "--out",
        str(out),
        "--hints",
        str(hints),
    ]
    assert main(args) == 2
    assert str(hints / "000001.png") in capsys.readouterr().err and not out.exists()


@pytest.mark.slow
def test_evaluate_with_simulated_lidar_and_proxy_hints(guided_checkpoint, tiny_tree, tmp_path):
    results = {}
    for spec in ("none", "gt:0.05:0.5", "proxy"):
        out = tmp_path / spec.replace(":", "_")
        args = [
            "evaluate",
            str(guided_checkpoint),
            "--data",
            str(tiny_tree),
            "--split",
            "test",
            "--device",
            "cpu",
        ]
        assert main([*args, "--out", str(out), "--hints", spec]) == 0
        results[spec] = json.loads((out / "metrics.json").read_text())
    assert results["gt:0.05:0.5"]["hints_use_ground_truth"] is True
    assert results["proxy"]["hints_use_ground_truth"] is False and "proxy" in results["proxy"]["hints"]
    maes = {spec: r["disparity"]["All"]["pooled"]["mae"] for spec, r in results.items()}
    assert len(set(maes.values())) == 3


@pytest.mark.slow
def test_a_guided_model_adapts_with_half_its_proxies_as_hints(guided_checkpoint, tiny_tree, tmp_path):
    quick = ("adapt.min_proxy_density=0.001", "adapt.checkpoint_every_steps=1", "adapt.agreement_frames=1")
    result = adapt(
        AdaptJob(
            str(guided_checkpoint), AdaptTarget(str(tiny_tree), "train"), str(tmp_path / "run"), 0.5, quick
        )
    )
    assert result.steps > 0 and np.isfinite(result.after["mae_px"])


@pytest.mark.slow
@pytest.mark.skipif(
    any(importlib.util.find_spec(m) is None for m in ("onnx", "onnxscript", "onnxruntime")),
    reason="ONNX export needs onnx, onnxscript and onnxruntime (pip install evstereo[onnx])",
)
def test_the_onnx_graph_of_a_guided_model_takes_hints(guided_checkpoint, untrained_checkpoint, tmp_path):
    out = tmp_path / "guided.onnx"
    assert (
        main(["export", str(guided_checkpoint), "--onnx", str(out), "--height", "48", "--width", "64"]) == 0
    )
    graph = OnnxDisparityModel(out)
    assert graph.takes_hints and graph.input_names == GUIDED_INPUT_NAMES
    plain = tmp_path / "plain.onnx"
    assert (
        main(["export", str(untrained_checkpoint), "--onnx", str(plain), "--height", "48", "--width", "64"])
        == 0
    )
    batch = {name: torch.zeros(1, 10 if "mes" in name else 1, 48, 64) for name in GUIDED_INPUT_NAMES}
    with pytest.raises(ValueError, match="without hint inputs"):
        OnnxDisparityModel(plain)(batch)

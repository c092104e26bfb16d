"""ONNX export: the gather formulation of the deformable attention, ``evstereo export`` and
``predict --onnx`` (skipped without onnx, onnxscript and onnxruntime: ``pip install evstereo[onnx]``)."""

from __future__ import annotations

import importlib
import importlib.util
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import REPO_ROOT
from evstereo.cli import main
from evstereo.disparity_io import read_disparity_png
from evstereo.events import read_events
from evstereo.experiment.loading import load_trained_model
from evstereo.inference import onnx_export
from evstereo.inference.onnx_export import TOLERANCE_PX, verification_input
from evstereo.inference.onnx_runtime import OnnxDisparityModel
from evstereo.models import create_model, random_batch
from evstereo.models.ops import export_mode, ms_deform_attn
from evstereo.models.ops.export import exporting
from test_prophesee import encode_evt2

MISSING = [m for m in ("onnx", "onnxscript", "onnxruntime") if importlib.util.find_spec(m) is None]
needs_onnx = pytest.mark.skipif(
    bool(MISSING), reason=f"{', '.join(MISSING)} not installed (pip install evstereo[onnx])"
)


def attention_inputs(seed: int, spatial_shapes=((5, 7), (3, 4), (2, 2)), heads=2, points=3, head_dim=4):
    """float64 inputs with a third of the samples on pixel centres or cell edges (where bilinear
    sampling has kinks) and some outside the levels."""
    gen = torch.Generator().manual_seed(seed)
    levels = len(spatial_shapes)
    value = torch.randn(
        2, sum(h * w for h, w in spatial_shapes), heads, head_dim, generator=gen, dtype=torch.float64
    )
    shape = (2, 6, heads, levels, points, 2)
    locations = torch.rand(*shape, generator=gen, dtype=torch.float64) * 1.6 - 0.3
    size = torch.tensor([[w, h] for h, w in spatial_shapes], dtype=torch.float64).view(1, 1, 1, levels, 1, 2)
    on_grid = torch.randint(-2, 2 * 8 + 2, shape, generator=gen).double() / 2 / size
    pick = torch.rand(shape[:-1], generator=gen) < 1 / 3
    locations = torch.where(pick.unsqueeze(-1), on_grid, locations)
    weights = torch.rand(*shape[:-1], generator=gen, dtype=torch.float64)
    return value, list(spatial_shapes), locations, weights


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gather_formulation_equals_the_pytorch_one_in_values_and_gradients(seed):
    value, shapes, locations, weights = attention_inputs(seed)
    assert ((locations < 0) | (locations > 1)).any(), "some samples must lie outside the levels"
    results = []
    for implementation in ("pytorch", "gather"):
        inputs = [t.clone().requires_grad_() for t in (value, locations, weights)]
        out = ms_deform_attn(inputs[0], shapes, inputs[1], inputs[2], implementation=implementation)
        upstream = torch.randn(out.shape, generator=torch.Generator().manual_seed(seed), dtype=out.dtype)
        results.append([out, *torch.autograd.grad(out, inputs, upstream)])
    for name, ours, theirs in zip(("output", "value", "locations", "weights"), *results):
        torch.testing.assert_close(ours, theirs, rtol=0, atol=1e-10, msg=name)


def test_export_mode_selects_the_gather_formulation(monkeypatch):
    attention_module = importlib.import_module("evstereo.models.ops.ms_deform_attn")

    calls = []
    original = attention_module.ms_deform_attn_gather
    monkeypatch.setattr(
        attention_module, "ms_deform_attn_gather", lambda *args: calls.append(1) or original(*args)
    )
    value, shapes, locations, weights = attention_inputs(3)
    ms_deform_attn(value, shapes, locations, weights)
    assert not calls and not exporting()
    with export_mode():
        assert exporting()
        ms_deform_attn(value, shapes, locations, weights)
    assert calls == [1] and not exporting()


@pytest.fixture(scope="module")
def exported(untrained_checkpoint, tmp_path_factory) -> tuple[Path, str, str]:
    """The tiny config's untrained checkpoint exported for the tiny preset's 48x64 sensor by a real
    ``python -m evstereo export`` process, and what it printed on stdout and on stderr (about 90 s on
    one thread: the tests that use it are slow)."""
    if MISSING:
        pytest.skip(f"{', '.join(MISSING)} not installed (pip install evstereo[onnx])")
    path = tmp_path_factory.mktemp("onnx") / "tiny.onnx"
    args = ["export", str(untrained_checkpoint), "--onnx", str(path), "--height", "48", "--width", "64"]
    done = subprocess.run(
        [sys.executable, "-m", "evstereo", *args],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "PYTHONPATH": str(REPO_ROOT / "src")},
    )
    assert done.returncode == 0, done.stderr[-4000:]
    return path, done.stdout, done.stderr


@needs_onnx
@pytest.mark.slow
def test_a_valid_export_prints_only_its_result(exported):
    """torch's exporter logs that it skips torchvision's operators and warns about its own
    deprecated pytree class on every export: neither may reach the user."""
    path, printed, errors = exported
    assert errors.splitlines() == []
    assert printed.splitlines() == [printed.strip()] and printed.startswith(f"{path}: inputs 48x64;")


@needs_onnx
@pytest.mark.slow
def test_exported_graph_runs_in_onnxruntime_like_the_pytorch_model(exported, untrained_checkpoint):
    path, printed, _ = exported
    reported = float(re.search(r"matches PyTorch to (\S+) px", printed).group(1))
    assert 0 <= reported <= TOLERANCE_PX
    onnx_model = OnnxDisparityModel(path)
    assert onnx_model.expected_shape("left_mes") == (1, 10, 48, 64)
    assert onnx_model.expected_shape("right_motion") == (1, 1, 48, 64)
    model, config, _ = load_trained_model(untrained_checkpoint)
    batch = verification_input(48, 64, config.data.representation, seed=5)
    with torch.no_grad():
        expected = model(batch)["disparity"]
    got = onnx_model(batch)["disparity"]
    assert got.shape == (1, 1, 48, 64)
    assert float(expected.abs().max()) > 1, "an untrained model that predicts about 0 proves nothing"
    assert float((got - expected).abs().max()) <= TOLERANCE_PX


@needs_onnx
@pytest.mark.slow
def test_onnx_model_names_its_size_when_given_another(exported):
    batch = random_batch(1, 48, 72)
    with pytest.raises(ValueError, match=r"exported for left_mes of shape 1x10x48x64, got 1x10x48x72"):
        OnnxDisparityModel(exported[0])(batch)


@needs_onnx
@pytest.mark.slow
def test_failed_verification_leaves_no_file(exported, untrained_checkpoint, tmp_path, monkeypatch):
    """The graph on file is another model's (other weights): onnxruntime and PyTorch disagree."""
    monkeypatch.setattr(onnx_export, "write_onnx", lambda graph, inputs, path: shutil.copy(exported[0], path))
    _, config, _ = load_trained_model(untrained_checkpoint)
    torch.manual_seed(1)
    other = create_model(config.model)
    out = tmp_path / "out" / "model.onnx"
    with pytest.raises(onnx_export.ExportVerificationError, match=r"differs from PyTorch's by up to .* px"):
        onnx_export.export_model(other, config.data.representation, out, 48, 64)
    assert list(out.parent.iterdir()) == []


@needs_onnx
@pytest.mark.slow
def test_predict_through_onnxruntime_writes_the_pngs_of_the_pytorch_model(
    exported, untrained_checkpoint, tiny_tree, tmp_path
):
    sequence = tiny_tree / "test" / "synth_planes_test_00"
    events = [str(sequence / "events" / side / "events.h5") for side in ("left", "right")]
    common = ["predict", str(untrained_checkpoint), *events, "--rate", "20", "--max-frames", "3"]
    assert main([*common, "--out", str(tmp_path / "torch")]) == 0
    assert main([*common, "--out", str(tmp_path / "onnx"), "--onnx", str(exported[0])]) == 0
    pngs = sorted((tmp_path / "torch" / "disparity").glob("*.png"))
    assert len(pngs) == 3
    for png in pngs:
        expected = read_disparity_png(png)
        got = read_disparity_png(tmp_path / "onnx" / "disparity" / png.name)
        assert np.count_nonzero(expected) > expected.size / 2
        np.testing.assert_allclose(got, expected, rtol=0, atol=1 / 256 + TOLERANCE_PX)
    assert (tmp_path / "onnx" / "timestamps.csv").read_text() == (
        tmp_path / "torch" / "timestamps.csv"
    ).read_text()


@needs_onnx
@pytest.mark.slow
def test_follow_runs_the_onnx_model_as_predict_does(exported, untrained_checkpoint, tiny_tree, tmp_path):
    sequence = tiny_tree / "test" / "synth_planes_test_00"
    raws = [tmp_path / f"{side}.raw" for side in ("left", "right")]
    for side, raw in zip(("left", "right"), raws):
        events = read_events(sequence / "events" / side / "events.h5", 48, 64)
        raw.write_bytes(encode_evt2(events, b"% evt 2.0\n% geometry 64x48\n% end\n"))
    common = [
        "predict",
        str(untrained_checkpoint),
        *map(str, raws),
        "--rate",
        "20",
        "--onnx",
        str(exported[0]),
    ]
    assert main([*common, "--out", str(tmp_path / "predict")]) == 0
    assert main([*common, "--out", str(tmp_path / "follow"), "--follow", "--follow-idle", "0.3"]) == 0
    written = {
        p.relative_to(tmp_path / "predict"): p for p in (tmp_path / "predict").rglob("*") if p.is_file()
    }
    assert len(written) > 10
    for name, path in written.items():
        assert (tmp_path / "follow" / name).read_bytes() == path.read_bytes(), name


@pytest.mark.parametrize(
    "option", [["--inference", "wta"], ["--precision", "bf16"], ["--compile"], ["--device", "cuda"]]
)
def test_predict_refuses_onnx_with_options_of_the_pytorch_model(
    untrained_checkpoint, tmp_path, capsys, option
):
    args = ["predict", str(untrained_checkpoint), "l.h5", "r.h5", "--out", str(tmp_path / "p")]
    assert main([*args, "--onnx", "m.onnx", *option]) == 2
    assert (
        "an ONNX model runs on the CPU in float32 with the inference it was exported with"
        in capsys.readouterr().err
    )


def test_export_names_the_sizes_that_work(untrained_checkpoint, tmp_path, capsys):
    out = tmp_path / "model.onnx"
    assert (
        main(["export", str(untrained_checkpoint), "--onnx", str(out), "--height", "0", "--width", "64"]) == 2
    )
    assert (
        "cannot export for 0x64: height and width must be at least 1; any size works"
        in capsys.readouterr().err
    )
    assert not out.exists()


def test_export_refuses_dynamic_sizes_saying_why(untrained_checkpoint, tmp_path, capsys):
    out = tmp_path / "model.onnx"
    assert main(["export", str(untrained_checkpoint), "--onnx", str(out), "--dynamic"]) == 2
    assert "--dynamic is not supported: the deformable attention's level sizes" in capsys.readouterr().err
    assert not out.exists()


def test_export_and_predict_say_what_to_install_without_onnxruntime(
    untrained_checkpoint, tmp_path, monkeypatch, capsys
):
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # makes `import onnxruntime` fail
    out = tmp_path / "model.onnx"
    args = ["export", str(untrained_checkpoint), "--onnx", str(out), "--height", "48", "--width", "64"]
    assert main(args) == 2
    assert "need onnxruntime: pip install evstereo[onnx]" in capsys.readouterr().err
    assert not out.exists()
    out.write_bytes(b"a file named as a graph: the missing runtime is said first")
    args = [
        "predict",
        str(untrained_checkpoint),
        "l.h5",
        "r.h5",
        "--out",
        str(tmp_path / "p"),
        "--onnx",
        str(out),
    ]
    assert main(args) == 2
    assert "need onnxruntime: pip install evstereo[onnx]" in capsys.readouterr().err


@needs_onnx
@pytest.mark.slow
def test_an_onnx_graph_of_another_checkpoint_is_refused(
    exported, untrained_checkpoint, tiny_tree, tmp_path, capsys
):
    other = tmp_path / "other.pt"
    state = torch.load(untrained_checkpoint, weights_only=True)
    state["metrics"]["note"] = "another checkpoint"
    torch.save(state, other)
    sequence = tiny_tree / "test" / "synth_planes_test_00"
    events = [str(sequence / "events" / side / "events.h5") for side in ("left", "right")]
    args = ["predict", str(other), *events, "--max-frames", "1", "--onnx", str(exported[0])]
    assert main([*args, "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err
    assert "exported from a checkpoint of SHA-256" in err and "not from the given checkpoint" in err, err
    assert not (tmp_path / "p").exists()

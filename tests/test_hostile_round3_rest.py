"""Hostile inputs, round 3 (issue 33): the messages an audit found vague, misleading or unbounded.

Each case is one clear line that names the user's file, field or value, and nothing is written.
"""

import os
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO_ROOT
from evstereo.calibration import CalibrationError, StereoCalibration
from evstereo.cli import main
from evstereo.config import ConfigError
from evstereo.experiment.checkpoint import CheckpointError, safe_load
from evstereo.experiment.device import DeviceError, resolve_device
from evstereo.inference.predictor import PredictorOptions

TINY = str(REPO_ROOT / "configs" / "tiny.yaml")
UNWRITABLE = Path("/proc")  # creating an entry there fails for every user, root included
needs_proc = pytest.mark.skipif(not (UNWRITABLE / "self").is_dir(), reason="needs Linux's /proc")


def sequence_events(tree: Path, camera: str) -> str:
    return str(tree / "test" / "synth_planes_test_00" / "events" / camera / "events.h5")


def one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err[-2000:]
    return lines[0]


# -- calibrations: YAML problems in the words configs get -------------------------------------------


@pytest.fixture
def dsec_calibration_text(shared_data) -> str:
    """The real DSEC calibration (``shared_data`` skips, saying why, where the fixtures are absent)."""
    return (shared_data / "dsec_calibration" / "cam_to_cam.yaml").read_text()


def test_a_calibration_key_given_twice_is_named_with_both_lines(tmp_path, dsec_calibration_text):
    path = tmp_path / "cam_to_cam.yaml"
    path.write_text(dsec_calibration_text + "disparity_to_depth: {}\n")
    first = 1 + next(
        n
        for n, line in enumerate(dsec_calibration_text.splitlines())
        if line.startswith("disparity_to_depth:")
    )
    last = len(dsec_calibration_text.splitlines()) + 1
    with pytest.raises(CalibrationError) as raised:
        StereoCalibration.from_dsec_yaml(path)
    message = str(raised.value)
    assert message == (
        f"{path}: not valid YAML (the key 'disparity_to_depth' is given twice (first at line {first}) "
        f"at line {last}, column 1)"
    )


def test_a_calibration_alias_bomb_is_refused_in_a_short_line(tmp_path):
    levels = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    levels += [f"a{n}: &a{n} [{', '.join([f'*a{n - 1}'] * 10)}]" for n in range(1, 8)]
    path = tmp_path / "cam_to_cam.yaml"
    path.write_text("\n".join(levels) + "\n")
    with pytest.raises(CalibrationError) as raised:
        StereoCalibration.from_dsec_yaml(path)
    message = str(raised.value)
    assert message.startswith(f"{path}: not valid YAML (its aliases expand to more than 1,000,000 values")
    assert len(message) < 300 and "\n" not in message


# -- checkpoints ---------------------------------------------------------------------------------


def test_a_truncated_checkpoint_is_called_damaged_or_truncated(untrained_checkpoint, tmp_path):
    truncated = tmp_path / "trunc.pt"
    truncated.write_bytes(untrained_checkpoint.read_bytes()[:30000])
    with pytest.raises(CheckpointError) as raised:
        safe_load(truncated)
    assert str(raised.value) == (
        f"{truncated}: a damaged or truncated checkpoint (it starts as the zip archive torch.save writes, "
        "but the archive cannot be read: 30,000 bytes, no end of archive)"
    )


def test_a_file_that_is_no_zip_at_all_is_still_not_a_torch_checkpoint(tmp_path):
    path = tmp_path / "notes.pt"
    path.write_bytes(b"hello, this is text\n" * 100)
    with pytest.raises(CheckpointError, match="not a torch checkpoint"):
        safe_load(path)


# -- evaluate --set ------------------------------------------------------------------------------


def test_evaluate_set_of_a_model_key_says_what_evaluate_accepts(
    untrained_checkpoint, tiny_tree, tmp_path, capsys
):
    argv = ["evaluate", str(untrained_checkpoint), "--data", str(tiny_tree), "--split", "test"]
    argv += ["--out", str(tmp_path / "eval"), "--set", "model.fpn_channels=8"]
    assert main(argv) == 2
    line = one_error_line(capsys.readouterr().err)
    assert (
        "--set 'model.fpn_channels=8': evaluate changes only the checkpoint's data config "
        "(data.KEY=VALUE, e.g. data.representation.num_events=1000000); the model is the checkpoint's"
    ) in line
    assert not (tmp_path / "eval").exists()


def test_evaluate_still_takes_data_keys_with_or_without_their_prefix(untrained_checkpoint, tiny_tree):
    from evstereo.apps.evaluate import EvaluationInputs

    inputs = EvaluationInputs(("data.representation.num_events=1000", "dataset=dsec"))
    assert inputs.data_overrides == ("data.representation.num_events=1000", "dataset=dsec")


# -- outputs that cannot be written: the user's path, before any work -----------------------------


@needs_proc
@pytest.mark.parametrize(
    ("name", "argv"),
    [
        ("synth", lambda ck, tree, out: ["synth", "--preset", "tiny", "--out", out]),
        ("predict", lambda ck, tree, out: ["predict", ck, sequence_events(tree, "left"), sequence_events(tree, "right"), "--out", out]),
        ("submit", lambda ck, tree, out: ["submit", ck, "--dsec-root", str(tree), "--out", out + ".zip"]),
        ("export", lambda ck, tree, out: ["export", ck, "--weights", out + ".pt"]),
        ("export-onnx", lambda ck, tree, out: ["export", ck, "--onnx", out + ".onnx"]),
    ],
)  # fmt: skip
def test_an_output_that_cannot_be_created_is_named_as_given_before_any_work(
    name, argv, untrained_checkpoint, tiny_tree, capsys, monkeypatch
):
    from evstereo.experiment import loading

    def no_model(*args, **kwargs):
        raise AssertionError("a model was loaded before the output was checked")

    monkeypatch.setattr(loading, "load_checkpoint", no_model)
    out = str(UNWRITABLE / f"evout-{name}")
    args = argv(str(untrained_checkpoint), tiny_tree, out)
    assert main(args) == 2
    line = one_error_line(capsys.readouterr().err)
    # Root may write anywhere os.access can see, so for root the folder is tried for real.
    reason = (
        f"creating an entry in {UNWRITABLE} fails" if os.geteuid() == 0 else f"{UNWRITABLE} is not writable"
    )
    expected = f"evstereo {args[0]}: error: {args[-1]}: cannot be written: {reason}"
    assert line.startswith(expected), line
    assert ".creating-" not in line and f"/.evout-{name}" not in line


def test_an_output_folder_that_can_be_written_leaves_no_trace_of_the_check(tmp_path):
    from evstereo.io_utils import check_output_path

    check_output_path(tmp_path / "new" / "folder", "folder")
    check_output_path(tmp_path / "file.pt", "file")
    assert list(tmp_path.iterdir()) == []


# -- API errors name the field, with the flag beside it ------------------------------------------


@pytest.mark.parametrize(
    ("options", "expected"),
    [
        ({"sensor_size": (0, 64)}, "sensor_size (--sensor-size) must be two positive numbers (height width), got 0 64"),
        ({"sensor_size": (100000, 100000)}, "sensor_size (--sensor-size) must be two whole numbers of pixels from 1 to 8192, got 100000 100000"),
        ({"lidar": "points.npy"}, "lidar (--lidar) points.npy: LiDAR points need the rig's calibration (--calibration)"),
        ({"onnx_model": "m.onnx", "device": "cuda"}, "device (--device), inference (--inference), precision (--precision) or compiled (--compile)"),
        ({"hints": "proxy", "lidar": "points.npy", "calibration": "c.yaml"}, "give one hint source: hints (--hints) or lidar (--lidar), not both"),
        ({"fast": True, "hints": "proxy"}, "fast (--fast) runs without hints: give no hints (--hints) or lidar (--lidar) with it"),
        ({"fast": True, "compiled": True}, "fast (--fast) and compiled (--compile): torch.compile has not been measured in the fast mode"),
    ],
)  # fmt: skip
def test_predictor_options_name_the_field_and_its_flag(options, expected):
    with pytest.raises(Exception) as raised:
        PredictorOptions("small-synthetic", **options)
    assert expected in str(raised.value)


def test_a_stream_of_a_huge_sensor_names_sensor_size(untrained_checkpoint):
    from evstereo.inference.stream import StereoStream

    with pytest.raises(Exception) as raised:
        StereoStream.from_checkpoint(untrained_checkpoint, sensor_size=(100000, 100000))
    assert "sensor_size (--sensor-size) must be two whole numbers of pixels from 1 to 8192" in str(
        raised.value
    )


def test_a_stereo_source_of_a_huge_sensor_names_sensor_size(tiny_tree):
    from evstereo.data.source import StereoEventSource

    with pytest.raises(Exception) as raised:
        StereoEventSource.from_files(
            sequence_events(tiny_tree, "left"), sequence_events(tiny_tree, "right"), sensor_size=(9000, 9000)
        )
    assert "sensor_size (--sensor-size) must be two whole numbers of pixels" in str(raised.value)


# -- messages quote at most 120 characters of what the user typed ---------------------------------


@pytest.mark.parametrize(
    ("key", "quoted_start"),
    [("optim." + "k" * 100_000, "'optim.kkkk"), ("optim." + "k." * 50_000 + "lr", "'optim.k")],
    ids=["long", "nested"],
)
def test_a_huge_set_key_is_quoted_in_a_bounded_line(key, quoted_start, tiny_tree, tmp_path, capsys):
    argv = ["train", TINY, "--set", f"data.root={tiny_tree}", "--out", str(tmp_path / "run")]
    assert main([*argv, "--set", f"{key}=1"]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert f"unknown config key {quoted_start}" in line and len(line) < 1000, len(line)
    assert not (tmp_path / "run").exists()


def test_a_huge_config_file_key_is_quoted_in_a_bounded_line(tmp_path):
    from evstereo.config import from_dict
    from evstereo.experiment.config import ExperimentConfig

    with pytest.raises(ConfigError) as raised:
        from_dict(ExperimentConfig, {"optim": {"x" * 100_000: 1}})
    assert "unknown config key 'optim.xxx" in str(raised.value) and len(str(raised.value)) < 1000


@pytest.mark.parametrize("make", [lambda: "z" * 100_000, lambda: "cuda:" + "9" * 100_000])
def test_a_huge_device_name_is_quoted_in_a_bounded_line(make):
    with pytest.raises(DeviceError) as raised:
        resolve_device(make())
    assert len(str(raised.value)) < 400, len(str(raised.value))


def test_predict_set_of_a_huge_item_is_quoted_in_a_bounded_line(
    untrained_checkpoint, tiny_tree, tmp_path, capsys
):
    argv = [
        "predict",
        str(untrained_checkpoint),
        sequence_events(tiny_tree, "left"),
        sequence_events(tiny_tree, "right"),
    ]
    argv += ["--out", str(tmp_path / "pred"), "--set", "model." + "m" * 100_000 + "=1"]
    assert main(argv) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "predict changes only the checkpoint's event representation" in line and len(line) < 1000


# -- an .npz whose arrays do not fit the memory ---------------------------------------------------


def test_an_npz_whose_arrays_exceed_the_available_memory_is_refused_before_inflating(tmp_path, monkeypatch):
    from evstereo.events import npz
    from evstereo.events.container import EventsError

    path = tmp_path / "events.npz"
    n = 10_000
    np.savez_compressed(
        path,
        x=np.zeros(n, np.uint16),
        y=np.zeros(n, np.uint16),
        t=np.arange(n, dtype=np.int64),
        p=np.ones(n, np.uint8),
        height=np.int64(48),
        width=np.int64(64),
    )
    declared = n * (2 + 2 + 8 + 1) + 8 + 8
    monkeypatch.setattr(npz, "available_memory_bytes", lambda: declared - 1)
    inflated = []
    original_load = np.load
    monkeypatch.setattr(np, "load", lambda *a, **k: inflated.append(a) or original_load(*a, **k))
    with pytest.raises(EventsError) as raised:
        npz.read_npz(path)
    assert str(raised.value) == (
        f"{path}: its arrays declare {declared:,} bytes, and {declared - 1:,} bytes of memory are available "
        "(MemAvailable; nothing was inflated)"
    )
    assert inflated == []
    monkeypatch.setattr(npz, "available_memory_bytes", lambda: declared)
    assert len(npz.read_npz(path).t) == n  # at the bound: read


@pytest.mark.parametrize(
    "lookup",
    [
        "evstereo.synthetic.presets:get_preset",
        "evstereo.synthetic.sections:sensor_preset",
        "evstereo.synthetic.families:scene_family",
        "evstereo.data.datasets:get_benchmark",
        "evstereo.models.pretrained:shipped_path",
        "evstereo.inference.predictor:check_precision",
    ],
)
def test_a_huge_name_is_quoted_in_a_bounded_line(lookup):
    """Presets, families, data sets, shipped models and precisions are looked up by name: an
    unknown one is named within 120 characters, however long it is."""
    import importlib

    module, function = lookup.split(":")
    with pytest.raises(Exception) as raised:
        getattr(importlib.import_module(module), function)("n" * 100_000)
    assert "nnnnnnnn" in str(raised.value) and len(str(raised.value)) < 600, len(str(raised.value))

"""The Predictor: predict, ``--follow`` and the stream give its frames; ``predict --set`` fills its options."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import numpy as np
import pytest

import evstereo
from evstereo.cli import main
from evstereo.config import ConfigError
from evstereo.events import read_events
from evstereo.inference.follow import FollowOptions, follow_recording
from evstereo.inference.predict import PredictOptions, predict_recording, write_frame
from evstereo.inference.predictor import Predictor, PredictorOptions
from evstereo.inference.stream import StereoStream
from test_prophesee import encode_evt2

SEQUENCE = "synth_planes_test_00"
CAMERAS = ("left", "right")
HEADER = b"% evt 2.0\n% geometry 64x48\n% end\n"
RATE_HZ = 40.0


def sequence_files(tiny_tree):
    folder = tiny_tree / "test" / SEQUENCE
    events = [folder / "events" / camera / "events.h5" for camera in CAMERAS]
    maps = [path.parent / "rectify_map.h5" for path in events]
    return events, maps, folder / "calibration" / "cam_to_cam.yaml"


def files_of(folder) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.slow
def test_predict_follow_and_the_stream_give_the_predictors_frames(untrained_checkpoint, tiny_tree, tmp_path):
    events, maps, calibration = sequence_files(tiny_tree)
    raws = [tmp_path / f"{camera}.raw" for camera in CAMERAS]
    for path, raw in zip(events, raws):
        raw.write_bytes(encode_evt2(read_events(path, 48, 64), HEADER))
    options = PredictorOptions(untrained_checkpoint, rectify_maps=tuple(maps), calibration=calibration)
    predict_recording(PredictOptions(options, *raws, tmp_path / "predict", rate_hz=RATE_HZ))
    follow_recording(FollowOptions(options, *raws, tmp_path / "follow", rate_hz=RATE_HZ, idle_s=0.2))

    predictor = Predictor(options)
    source = predictor.open_recording(*raws)
    rows = (tmp_path / "predict" / "timestamps.csv").read_text().splitlines()[1:]
    times = [int(row.split(",")[1]) for row in rows]
    assert len(times) > 5
    expected = [predictor.predict(source, t, f"frame at {t} us") for t in times]
    for index, prediction in enumerate(expected):
        write_frame(
            tmp_path / "expected", index, prediction.disparity, prediction.depth, predictor.max_disparity
        )
    written = files_of(tmp_path / "predict")
    assert written.pop("timestamps.csv").decode().splitlines()[1:] == rows
    assert written == files_of(tmp_path / "expected")
    assert files_of(tmp_path / "follow") == files_of(tmp_path / "predict")

    stream = StereoStream.from_predictor(predictor, rate_hz=RATE_HZ)
    recorded = [read_events(path) for path in raws]  # EVT 2.0 keeps 34 bits of the times
    cuts = [np.linspace(0, len(e), 13).astype(int) for e in recorded]
    frames = []
    for number in range(12):
        for camera, camera_events, bounds in zip(CAMERAS, recorded, cuts):
            frames += stream.push(camera, camera_events[bounds[number] : bounds[number + 1]])
    assert [frame.timestamp_us for frame in frames] == times
    for frame, prediction in zip(frames, expected):
        assert np.array_equal(frame.disparity, prediction.disparity)
        assert np.array_equal(frame.depth, prediction.depth)


def test_set_changes_the_representation_as_the_shorthand_flags_do(untrained_checkpoint, tiny_tree, tmp_path):
    events, _, _ = sequence_files(tiny_tree)
    common = ["predict", str(untrained_checkpoint), *map(str, events), "--rate", str(RATE_HZ)]
    time_window = ["--set", "data.representation.window=time", "--set", "data.representation.window_us=60000"]
    assert main([*common, "--out", str(tmp_path / "set"), *time_window]) == 0
    assert main([*common, "--out", str(tmp_path / "flags"), "--window", "time", "--window-us", "60000"]) == 0
    assert main([*common, "--out", str(tmp_path / "count")]) == 0
    assert files_of(tmp_path / "set") == files_of(tmp_path / "flags") != files_of(tmp_path / "count")
    changes = {"window": "time", "window_us": 60_000}
    predictor = Predictor(PredictorOptions(untrained_checkpoint, representation=changes))
    assert (predictor.representation.window, predictor.representation.window_us) == ("time", 60_000)


def test_predict_says_how_many_frames_come_and_quiet_says_nothing(
    untrained_checkpoint, tiny_tree, tmp_path, capfd
):
    events, _, _ = sequence_files(tiny_tree)
    common = [
        "predict",
        str(untrained_checkpoint),
        *map(str, events),
        "--rate",
        str(RATE_HZ),
        "--max-frames",
        "3",
    ]
    assert main([*common, "--out", str(tmp_path / "loud")]) == 0
    err = capfd.readouterr().err
    assert re.search(r"predicting 3 frames over 0\.\d+ s of the recording", err) and "3/3" in err
    assert main([*common, "--out", str(tmp_path / "quiet"), "--quiet"]) == 0
    assert capfd.readouterr().err == ""
    assert files_of(tmp_path / "loud") == files_of(tmp_path / "quiet")


@pytest.mark.parametrize(
    "arguments, message",
    [
        (["--set", "data.representation.nope=1"], r"unknown config key 'data.representation.nope'; known keys: "),
        (["--set", "model.max_disparity=10"], r"'model.max_disparity=10': predict changes only the checkpoint's event representation"),
        (["--set", "data.representation.window_us=fast"], r"data.representation.window_us: expected an integer, got 'fast'"),
        (["--set", "data.representation.window=both"], r"data.representation.window: must be one of \['count', 'time'\], got 'both'"),
        (["--set", "data.representation.num_events"], r"--set 'data.representation.num_events' must look like key=value"),
        (["--set", "data.representation.num_events=[1"], r"the value is not YAML"),
        (["--num-events", "5", "--set", "data.representation.num_events=6"], r"data.representation.num_events is given twice, as 5 and 6"),
        (["--set", "data.representation.num_channels=4"], r"model.num_channels=.* but data.representation.num_channels=4"),
    ],
    ids=["unknown key", "outside the representation", "not a number", "no such window", "no value", "not yaml",
         "twice", "other channels"],
)  # fmt: skip
def test_bad_set_items_are_refused_naming_them(
    untrained_checkpoint, tiny_tree, tmp_path, capsys, arguments, message
):
    events, _, _ = sequence_files(tiny_tree)
    out = tmp_path / "pred"
    assert main(["predict", str(untrained_checkpoint), *map(str, events), "--out", str(out), *arguments]) == 2
    error = capsys.readouterr().err
    assert len(error.strip().splitlines()) == 1
    assert re.search(message, error), error
    assert not out.exists()


@pytest.mark.parametrize(
    "options, message",
    [
        (
            {"sensor_size": (0, 64)},
            r"sensor_size \(--sensor-size\) must be two positive numbers \(height width\), got 0 64",
        ),
        (
            {"sensor_size": (48,)},
            r"sensor_size \(--sensor-size\) must be two positive numbers \(height width\), got 48",
        ),
        ({"precision": "fp16"}, r"precision \(--precision\) must be one of fp32, bf16, got 'fp16'"),
        ({"onnx_model": "m.onnx", "precision": "bf16"}, r"an ONNX model runs on the CPU in float32"),
    ],
)
def test_impossible_options_are_refused_before_anything_is_read(options, message):
    with pytest.raises(ConfigError, match=message):
        PredictorOptions("no-such-checkpoint.pt", **options)


def test_predict_and_follow_options_refuse_impossible_numbers():
    predictor = PredictorOptions("no-such-checkpoint.pt")
    with pytest.raises(ConfigError, match=r"--rate must be a positive, finite number .*, got inf"):
        PredictOptions(predictor, "l.h5", "r.h5", "out", rate_hz=float("inf"))
    PredictOptions(predictor, "l.h5", "r.h5", "out", timestamps=[5], rate_hz=float("inf"))  # no rate then
    with pytest.raises(ConfigError, match=r"--max-frames must be >= 1, got 0"):
        FollowOptions(predictor, "l.raw", "r.raw", "out", max_frames=0)
    with pytest.raises(ConfigError, match=r"--follow-idle must be a positive number of seconds, got nan"):
        FollowOptions(predictor, "l.raw", "r.raw", "out", idle_s=float("nan"))


def test_no_function_of_prediction_takes_more_than_ten_parameters():
    package = Path(evstereo.__file__).parent
    files = [*sorted((package / "inference").rglob("*.py")), package / "commands" / "predict.py"]
    counts = {}
    for path in files:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                arguments = node.args
                names = [a.arg for a in (*arguments.posonlyargs, *arguments.args, *arguments.kwonlyargs)]
                names += [a.arg for a in (arguments.vararg, arguments.kwarg) if a is not None]
                counts[f"{path.relative_to(package)}:{node.name}"] = len(
                    [name for name in names if name not in ("self", "cls")]
                )
    assert len(counts) > 30
    assert {name: n for name, n in counts.items() if n > 10} == {}

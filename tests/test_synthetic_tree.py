"""The written data set: DSEC layout and the readers' checks, meta.yaml, determinism, safe writing, CLI."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest

import evstereo.synthetic.generator as generator_module
from evstereo.calibration import StereoCalibration
from evstereo.cli import main
from evstereo.commands import synth as synth_command
from evstereo.config import ConfigError
from evstereo.disparity_io import read_disparity_png
from evstereo.events import DsecEventReader, check_ms_to_idx, identity_rectify_map, load_rectify_map
from evstereo.synthetic import SynthConfigError, generate, get_preset, read_meta

H, W = 48, 64


@pytest.fixture(scope="module")
def tree(tmp_path_factory) -> Path:
    return generate(
        "tiny", tmp_path_factory.mktemp("synth") / "tiny", seed=0, workers=1, progress=False, preview=True
    )


def sequences(root: Path) -> list[Path]:
    return sorted(p for split in ("train", "test") for p in (root / split).iterdir())


TRAIN = ["synth_indoor_train_00", "synth_planes_train_00", "synth_planes_train_01"]
TEST = ["synth_indoor_test_00", "synth_planes_test_00"]


def test_the_tree_has_the_dsec_layout(tree):
    assert [p.name for p in sorted((tree / "train").iterdir())] == TRAIN
    assert [p.name for p in sorted((tree / "test").iterdir())] == TEST
    for seq in sequences(tree):
        for camera in ("left", "right"):
            assert (seq / "events" / camera / "events.h5").is_file()
            assert (seq / "events" / camera / "rectify_map.h5").is_file()
        assert (seq / "calibration" / "cam_to_cam.yaml").is_file()
        assert (seq / f"{seq.name}.csv").is_file() == (seq.parent.name == "test")
    previews = sorted(p.name for p in (tree / "preview").iterdir())
    assert previews == sorted([*(f"{n}.png" for n in TRAIN + TEST), "families.png"])
    overview = cv2.imread(str(tree / "preview" / "families.png"))
    assert overview is not None and overview.shape[0] > overview.shape[1] / 3  # one row per family (two)
    assert not list(tree.parent.glob(".tiny.*"))  # no partial or old tree left beside it


def test_event_files_pass_the_dsec_reader_checks(tree):
    for seq in sequences(tree):
        timestamps = np.loadtxt(seq / "disparity" / "timestamps.txt", dtype=np.int64)
        for camera in ("left", "right"):
            path = seq / "events" / camera / "events.h5"
            check_ms_to_idx(path)
            with h5py.File(path, "r") as f:
                assert f["events/t"].dtype == np.uint32 and f["events/x"].dtype == np.uint16
                assert int(f["t_offset"][()]) == timestamps[0]
            with DsecEventReader(path, H, W) as reader:
                first, last = reader.time_range()
                assert (
                    timestamps[0] < first and last <= timestamps[-1]
                )  # the first map has no event before it
                assert len(reader.read_window(timestamps[0] - 10**6, timestamps[0] + 1)) == 0
                window = reader.read_window(timestamps[-2], timestamps[-1])
                assert len(window) > 0 and window.x.max() < W and window.y.max() < H
            np.testing.assert_array_equal(
                load_rectify_map(path.parent / "rectify_map.h5"), identity_rectify_map(H, W)
            )


def test_disparity_pngs_timestamps_and_csv(tree):
    for seq in sequences(tree):
        pngs = sorted((seq / "disparity" / "event").iterdir())
        timestamps = np.loadtxt(seq / "disparity" / "timestamps.txt", dtype=np.int64)
        assert [p.name for p in pngs] == [f"{2 * i:06d}.png" for i in range(len(timestamps))] and len(
            pngs
        ) == 4
        assert np.all(np.diff(timestamps) == 100_000) and timestamps[0] > 10**9
        for png in pngs:
            raw = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
            assert raw.dtype == np.uint16 and raw.shape == (H, W)
            disparity = read_disparity_png(png, (H, W))
            assert 0.9 < (disparity > 0).mean() and disparity.max() <= 12.0
        if seq.parent.name == "test":
            lines = (seq / f"{seq.name}.csv").read_text().splitlines()
            assert lines[0] == "# timestamp_us, file_index"
            rows = np.loadtxt(seq / f"{seq.name}.csv", delimiter=",", dtype=np.int64, ndmin=2)
            np.testing.assert_array_equal(rows[:, 0], timestamps[1:])
            np.testing.assert_array_equal(rows[:, 1], [2, 4, 6])


def test_calibration_describes_the_rig(tree):
    config = get_preset("tiny")
    for seq in sequences(tree):
        calibration = StereoCalibration.from_dsec_yaml(seq / "calibration" / "cam_to_cam.yaml")
        assert calibration.focal_px == pytest.approx(config.rig.focal_px)
        # The hand-held indoor rig has its own baseline.
        baseline = config.indoor.baseline_m if "_indoor_" in seq.name else config.rig.baseline_m
        assert calibration.baseline_m == pytest.approx(baseline)


def test_meta_holds_every_parameter_and_the_seed(tree):
    meta = read_meta(tree)
    assert meta.config == get_preset("tiny") and meta.seed == 0
    assert [s["name"] for s in meta.sequences] == [
        "synth_planes_train_00",
        "synth_planes_train_01",
        "synth_indoor_train_00",
        "synth_planes_test_00",
        "synth_indoor_test_00",
    ]
    assert [s["family"] for s in meta.sequences] == ["planes", "planes", "indoor", "planes", "indoor"]
    assert set(meta.summary["families"]) == {"planes", "indoor"}
    assert meta.summary["families"]["indoor"]["num_sequences"] == 2
    for summary in meta.sequences:
        seq = tree / summary["split"] / summary["name"]
        for camera in ("left", "right"):
            with DsecEventReader(seq / "events" / camera / "events.h5", H, W) as reader:
                assert len(reader) == summary[f"events_{camera}"]
                assert reader.t_offset == summary["t_offset_us"]
        assert summary["largest_subframe_shift_px"] <= 1.0
    assert meta.summary["num_disparity_maps"] == 20
    assert meta.summary["mean_events_per_camera_per_50ms"] > 0


def tree_contents(root: Path) -> dict:
    """Every PNG's bytes and every event array, by relative path."""
    contents = {}
    for png in sorted(root.glob("*/*/disparity/event/*.png")):
        contents[str(png.relative_to(root))] = png.read_bytes()
    for h5 in sorted(root.glob("*/*/events/*/events.h5")):
        with h5py.File(h5, "r") as f:
            for key in ("events/x", "events/y", "events/t", "events/p", "ms_to_idx", "t_offset"):
                contents[f"{h5.relative_to(root)}:{key}"] = f[key][()].tobytes()
    contents["meta.yaml"] = (root / "meta.yaml").read_bytes()
    return contents


def test_same_seed_gives_identical_data_and_another_seed_other_data(tree, tmp_path):
    reference = tree_contents(tree)
    assert tree_contents(generate("tiny", tmp_path / "again", seed=0, workers=1, progress=False)) == reference
    other = tree_contents(generate("tiny", tmp_path / "other", seed=1, workers=1, progress=False))
    assert other.keys() == reference.keys()
    assert all(other[key] != reference[key] for key in reference if key.endswith("events/t"))


@pytest.mark.slow
def test_worker_processes_give_the_same_data_as_one_process(tree, tmp_path):
    parallel = generate("tiny", tmp_path / "parallel", seed=0, workers=2, progress=False, preview=True)
    assert tree_contents(parallel) == tree_contents(tree)
    assert sorted(p.name for p in (parallel / "preview").iterdir()) == sorted(
        p.name for p in (tree / "preview").iterdir()
    )


def small_config():
    tiny = get_preset("tiny")
    dataset = dataclasses.replace(
        tiny.dataset, num_train_sequences=1, num_test_sequences=0, frames_per_sequence=2
    )
    return dataclasses.replace(tiny, dataset=dataset)


def test_refuses_to_write_into_a_non_empty_folder(tmp_path):
    target = tmp_path / "out"
    target.mkdir()
    (target / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="is not empty; use --force"):
        generate(small_config(), target, progress=False, workers=1)
    with pytest.raises(FileExistsError, match="not a synthetic data set"):
        generate(small_config(), target, progress=False, workers=1, force=True)
    assert (target / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_force_replaces_a_synthetic_tree_and_an_empty_folder_is_used(tmp_path):
    target = tmp_path / "out"
    target.mkdir()
    generate(small_config(), target, seed=3, progress=False, workers=1)
    assert read_meta(target).seed == 3
    generate(small_config(), target, seed=4, progress=False, workers=1, force=True)
    assert read_meta(target).seed == 4
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_failing_run_leaves_no_tree(tmp_path, monkeypatch):
    calls = []
    real = generator_module._generate_sequence

    def fail_on_second(*args):
        calls.append(args)
        if len(calls) == 2:
            raise RuntimeError("disk full")
        return real(*args)

    monkeypatch.setattr(generator_module, "_generate_sequence", fail_on_second)
    with pytest.raises(RuntimeError, match="disk full"):
        generate("tiny", tmp_path / "out", progress=False, workers=1)
    assert list(tmp_path.iterdir()) == []


def test_bad_arguments_are_named(tmp_path):
    with pytest.raises(SynthConfigError, match="unknown synthetic preset 'huge'"):
        generate("huge", tmp_path / "a")
    with pytest.raises(SynthConfigError, match="seed must be a non-negative integer"):
        generate("tiny", tmp_path / "a", seed=-1)
    with pytest.raises(SynthConfigError, match="workers must be a positive integer"):
        generate("tiny", tmp_path / "a", workers=0)
    (tmp_path / "file").write_text("x")
    with pytest.raises(FileExistsError, match="is not a folder"):
        generate("tiny", tmp_path / "file")


def run_cli(*argv: str) -> int:
    parser = argparse.ArgumentParser()
    synth_command.add_arguments(parser)
    return synth_command.run(parser.parse_args(list(argv)))


def test_command_line_generates_with_overrides(tmp_path, capsys):
    out = tmp_path / "cli"
    code = run_cli(
        "--preset", "tiny", "--out", str(out), "--seed", "7", "--workers", "1", "--quiet", "--sensor", "clean",
        "--set", "dataset.num_train_sequences=1", "--set", "dataset.num_test_sequences=0",
        "--set", "events.threshold_on=0.3",
    )  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    assert "wrote 1 sequences, 4 disparity maps" in printed and "planes: 1 sequences" in printed
    meta = read_meta(out)
    assert meta.seed == 7 and meta.config.dataset.num_train_sequences == 1
    # The clean sensor, then the override on top of it.
    assert meta.config.events.shot_noise_rate_hz == 0 and meta.config.events.threshold_on == 0.3


def test_command_line_errors_are_one_line_messages(tmp_path):
    with pytest.raises(ConfigError, match="unknown config key 'dataset.sequences'"):
        run_cli("--preset", "tiny", "--out", str(tmp_path / "x"), "--set", "dataset.sequences=3")
    with pytest.raises(SynthConfigError, match="unknown synthetic preset 'nope'"):
        run_cli("--preset", "nope", "--out", str(tmp_path / "x"))
    with pytest.raises(SynthConfigError, match="dataset.frames_per_sequence must be >= 2"):
        run_cli("--preset", "tiny", "--out", str(tmp_path / "x"), "--set", "dataset.frames_per_sequence=1")


def test_evstereo_synth_reports_errors_in_one_line(tmp_path, capsys):
    assert main(["synth", "--preset", "huge", "--out", str(tmp_path / "x")]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "evstereo synth: error: unknown synthetic preset 'huge'; known presets: tiny, demo, dsec"
    ]
    assert main(["synth", "--preset", "tiny", "--out", str(tmp_path / "y"), "--workers", "1", "--quiet"]) == 0
    assert (tmp_path / "y" / "meta.yaml").is_file()

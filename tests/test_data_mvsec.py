"""MVSEC read from tiny files written in its real layout (groups, dtypes, chunking, compression)."""

from __future__ import annotations

import zipfile

import h5py
import numpy as np
import pytest

from evstereo.data import DsecStereo, mvsec
from evstereo.data.config import DataConfig
from evstereo.data.datasets import resolve_benchmark
from evstereo.data.errors import DatasetError
from evstereo.events import Events

H, W = 26, 34
FOCAL, BASELINE = 22.6, 0.1


def _events(seed: int, n: int = 3000, t0: int = 1_504_000_000_000_000) -> Events:
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(t0, t0 + 400_000, n))
    return Events.from_arrays(rng.integers(0, W, n), rng.integers(0, H, n), t, rng.integers(0, 2, n), H, W)


def _maps(shift: float) -> np.ndarray:
    y, x = np.mgrid[0:H, 0:W].astype(np.float32)
    return np.stack([x + np.float32(shift), y], axis=2)


def _disparity(seed: int, frames: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.5, 30.0, (frames, H, W)).astype(np.float32)
    d[:, :3] = 0  # no depth there
    return d


def write_tree(root, numbers=(1, 2, 3), frames: int = 6):
    written = {}
    for number in numbers:
        name = f"indoor_flying{number}"
        events = {"left": _events(number), "right": _events(10 + number)}
        t0 = int(events["left"].t[0])
        times = t0 + 50_000 * np.arange(1, frames + 1)
        disparity = _disparity(number, frames)
        maps = {"left": _maps(0.25), "right": _maps(-0.25)}
        mvsec.write_sequence(root, name, events, times, disparity, maps, FOCAL, BASELINE)
        written[name] = (events, times, disparity, maps)
    return written


def test_written_files_have_the_real_layout(tmp_path):
    write_tree(tmp_path, numbers=(1,))
    with h5py.File(tmp_path / "indoor_flying" / "indoor_flying1_data.hdf5") as f:
        events = f["davis/left/events"]
        assert events.dtype == np.float64 and events.shape[1] == 4 and events.chunks is None
        assert set(np.unique(events[:, 3])) <= {-1.0, 1.0}
    with h5py.File(tmp_path / "indoor_flying" / "indoor_flying1_gt.hdf5") as f:
        depth = f["davis/left/depth_image_rect"]
        assert depth.dtype == np.float32 and depth.compression == "lzf" and depth.chunks == (1, H, W)
        assert np.isnan(depth[0, 0]).all()
        assert f["davis/left/depth_image_rect_ts"].dtype == np.float64
    names = zipfile.ZipFile(tmp_path / "indoor_flying" / "indoor_flying_calib.zip").namelist()
    assert "camchain-imucam-indoor_flying.yaml" in names and "indoor_flying_right_y_map.txt" in names


def test_a_frame_reads_back_exactly_as_written(tmp_path):
    written = write_tree(tmp_path)
    sequence = mvsec.MvsecSequence(tmp_path, "split1_train_full", "indoor_flying2")
    events, times, disparity, maps = written["indoor_flying2"]
    assert (sequence.height, sequence.width) == (H, W)
    np.testing.assert_array_equal(sequence.timestamps, times)
    for camera in mvsec.CAMERAS:
        np.testing.assert_array_equal(sequence.calibration.maps[camera], maps[camera])
        reader = sequence.source.sources[camera]
        back = reader.read_window(int(times[1]), int(times[3]))
        keep = (events[camera].t >= times[1]) & (events[camera].t < times[3])
        for field in "xytp":
            np.testing.assert_array_equal(getattr(back, field), getattr(events[camera], field)[keep])
    with h5py.File(tmp_path / "indoor_flying" / "indoor_flying2_gt.hdf5") as f:
        depth = f["davis/left/depth_image_rect"][()]
    for i in range(len(sequence)):
        read = sequence.disparity(i)
        has_depth = np.isfinite(depth[i])
        np.testing.assert_array_equal(
            read[has_depth], (FOCAL * BASELINE / depth[i][has_depth].astype(np.float64)).astype(np.float32)
        )
        np.testing.assert_array_equal(read[~has_depth], 0)
        np.testing.assert_array_max_ulp(read, disparity[i], maxulp=1)  # depth is stored as float32 metres
    assert sequence.focal_baseline == pytest.approx(FOCAL * BASELINE)


def test_splits_follow_the_protocol(tmp_path):
    write_tree(tmp_path)
    config = DataConfig(root=str(tmp_path))
    assert resolve_benchmark(config).name == "mvsec"
    assert mvsec.split_sequence_names(config, "split1_train")[2] == ["indoor_flying2", "indoor_flying3"]
    assert mvsec.split_sequence_names(config, "split3_test")[2] == ["indoor_flying3"]
    val = mvsec.split_frames("indoor_flying1", "val", False, 1201, tmp_path)
    test = mvsec.split_frames("indoor_flying1", "test", False, 1201, tmp_path)
    assert len(val) == 200 and len(test) == 1061 - 200 and not set(val) & set(test)
    assert set(val) | set(test) == set(range(140, 1201))
    with pytest.raises(
        DatasetError,
        match=r"holds 6 depth maps, but the protocol's test frames of indoor_flying1 run 140..1200",
    ):
        DsecStereo(tmp_path, "split1_test")


def test_dataset_samples(tmp_path):
    write_tree(tmp_path)
    dataset = DsecStereo(tmp_path, "split1_test_full", representation={"num_events": 500})
    sample = dataset[0]
    assert sample["left_mes"].shape == (10, H, W) and sample["disparity"].shape == (1, H, W)
    assert sample["sequence"] == "indoor_flying1"
    assert len(dataset) == 3  # 6 frames, half to validation


def _rewrite(path, field, value):
    with h5py.File(path, "a") as f:
        del f[field]
        if value is not None:
            f.create_dataset(field, data=value)


@pytest.mark.parametrize(
    "case, expected",
    [
        (
            "missing events",
            r"indoor_flying2_data.hdf5: no dataset 'davis/right/events' \(not an MVSEC _data.hdf5",
        ),
        ("depth negative", r"davis/left/depth_image_rect\[0\]: depth -2.0 m at pixel \(x=4, y=5\)"),
        ("depth zero", r"davis/left/depth_image_rect\[0\]: depth 0.0 m"),
        ("times backwards", r"depth_image_rect_ts: timestamps out of order: entry 3"),
        (
            "no baseline",
            r"camchain-imucam-indoor_flying.yaml: field 'cam1.projection_matrix\[0\]\[3\]' \(the baseline\)",
        ),
        ("dsec file", r"no dataset 'davis/left/events'"),
        (
            "map bomb",
            r"indoor_flying_calib.zip: indoor_flying_left_x_map.txt: inflates to more than 64 MiB, more than "
            r"any calibration file \(nothing more was read\)",
        ),
        ("yaml bomb", r"camchain-imucam-indoor_flying.yaml: not valid YAML \(.*1,000,000 values"),
    ],
)
def test_bad_input_is_named(tmp_path, case, expected):
    write_tree(tmp_path)
    folder = tmp_path / "indoor_flying"
    data, gt = folder / "indoor_flying2_data.hdf5", folder / "indoor_flying2_gt.hdf5"
    if case == "missing events":
        _rewrite(data, "davis/right/events", None)
    elif case in ("depth negative", "depth zero"):
        with h5py.File(gt, "a") as f:
            f["davis/left/depth_image_rect"][0, 5, 4] = -2.0 if case == "depth negative" else 0.0
    elif case == "times backwards":
        with h5py.File(gt, "a") as f:
            times = f["davis/left/depth_image_rect_ts"][()]
            times[3] = times[1]
            f["davis/left/depth_image_rect_ts"][...] = times
    elif case in ("no baseline", "map bomb", "yaml bomb"):
        calib = folder / "indoor_flying_calib.zip"
        members = {n: zipfile.ZipFile(calib).read(n) for n in zipfile.ZipFile(calib).namelist()}
        name = "camchain-imucam-indoor_flying.yaml"
        if case == "no baseline":
            members[name] = members[name].replace(b"- -2.2600000000000002", b"- 0.0")
        elif case == "map bomb":  # 65 MiB of blanks that deflate to a few kB
            members["indoor_flying_left_x_map.txt"] = b" " * (65 * 2**20)
        else:
            levels = "".join(f"l{i + 1}: &l{i + 1} [{', '.join([f'*l{i}'] * 10)}]\n" for i in range(7))
            members[name] = ("l0: &l0 [0, 0, 0, 0, 0, 0, 0, 0, 0, 0]\n" + levels).encode()
        with zipfile.ZipFile(calib, "w", zipfile.ZIP_DEFLATED) as archive:
            for member, content in members.items():
                archive.writestr(member, content)
    elif case == "dsec file":
        from evstereo.events import write_dsec_events

        data.unlink()
        write_dsec_events(data, _events(0))
    with pytest.raises(DatasetError, match=expected):
        dataset = DsecStereo(tmp_path, "split1_train_full", representation={"num_events": 500})
        dataset[0]


def test_a_split_naming_an_absent_sequence(tmp_path):
    write_tree(tmp_path, numbers=(1, 2))
    with pytest.raises(
        DatasetError,
        match=r"indoor_flying3_data.hdf5: sequence 'indoor_flying3' of split 'split1_train' not found",
    ):
        DsecStereo(tmp_path, "split1_train")


def test_unknown_split_lists_the_known_ones(tmp_path):
    write_tree(tmp_path, numbers=(1,))
    with pytest.raises(
        DatasetError, match=r"unknown MVSEC split 'ablation_train'; MVSEC splits: train, train_full"
    ):
        DsecStereo(tmp_path, "ablation_train")

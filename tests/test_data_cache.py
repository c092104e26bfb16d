"""The representation cache and ``evstereo preprocess``: cached samples equal on-the-fly samples."""

from __future__ import annotations

import os
import warnings

import h5py
import numpy as np
import pytest
import torch
import yaml

from evstereo.cli import main
from evstereo.data import (
    CacheError,
    DataConfig,
    DsecStereo,
    RepresentationCache,
    RepresentationConfig,
    SequenceError,
    cache_key,
    preprocess,
)
from test_data_helpers import TEST, TRAIN, build_tree, write_sequence

REPRESENTATION = RepresentationConfig(num_channels=5, num_events=8_000, tau_us=20_000.0)


def config_for(root, cache_dir, **changes) -> DataConfig:
    fields = dict(
        root=str(root),
        cache_dir=str(cache_dir),
        representation=REPRESENTATION,
        crop=(24, 40),
        train_split="train",
        val_split="",
        test_split="test",
    )
    return DataConfig(**{**fields, **changes})


def tree_files(folder) -> dict:
    return {p: p.stat().st_mtime_ns for p in folder.rglob("*")} if folder.exists() else {}


@pytest.fixture(scope="module")
def cached_tree(tmp_path_factory):
    """A tree and its complete cache, written with two worker processes."""
    base = tmp_path_factory.mktemp("cached")
    root, cache_dir = build_tree(base / "dsec"), base / "cache"
    report = preprocess(config_for(root, cache_dir), workers=2, progress=False)
    assert report.written == report.frames == len(TRAIN) * 7 + 3
    return root, cache_dir


def test_cache_key_follows_the_settings_that_shape_the_output():
    base = RepresentationConfig()
    assert cache_key(base) == cache_key(RepresentationConfig(window_us=1))  # unused by count windows
    assert cache_key(base) == cache_key(RepresentationConfig(tau_us=50_000))
    changed = [
        RepresentationConfig(num_channels=9),
        RepresentationConfig(num_events=1_000_000),
        RepresentationConfig(tau_us=20_000.0),
        RepresentationConfig(window="time"),
    ]
    keys = {cache_key(base), *(cache_key(c) for c in changed)}
    assert len(keys) == 5
    assert cache_key(RepresentationConfig(window="time", window_us=1)) != cache_key(
        RepresentationConfig(window="time")
    )


@pytest.mark.parametrize("split, augment", [("train", False), ("train", True), ("test", False)])
def test_cached_samples_equal_on_the_fly_samples(cached_tree, split, augment):
    root, cache_dir = cached_tree
    config = config_for(root, cache_dir)
    cached = DsecStereo.from_config(config, split, augment)
    fresh = DsecStereo.from_config(config_for(root, ""), split, augment)
    assert cached.cached_frames == len(cached) and fresh.cached_frames == 0
    for index in range(len(cached)):
        torch.manual_seed(index)
        a = cached[index]
        torch.manual_seed(index)
        b = fresh[index]
        assert a.keys() == b.keys()
        for key in a:
            same = torch.equal(a[key], b[key]) if isinstance(a[key], torch.Tensor) else a[key] == b[key]
            assert same, (index, key)


def test_reading_writes_nothing(cached_tree, tmp_path):
    root, cache_dir = cached_tree
    before = tree_files(cache_dir)
    for folder in (cache_dir, tmp_path / "absent"):
        data = DsecStereo.from_config(config_for(root, folder), "train", augment=True)
        for index in range(0, len(data), 3):
            data[index]
    assert tree_files(cache_dir) == before and not (tmp_path / "absent").exists()


def test_layout_manifest_and_compact_frames(cached_tree):
    root, cache_dir = cached_tree
    cache = RepresentationCache(cache_dir, REPRESENTATION)
    manifest = yaml.safe_load((cache.directory / "representation.yaml").read_text())
    assert manifest["representation"] == REPRESENTATION.key_fields() and manifest["key"] == cache.key
    frame = cache.directory / "train" / TRAIN[0] / "000002.npz"
    with np.load(frame) as stored:
        assert stored["left_code"].dtype == np.int8 and stored["left_motion"].dtype == np.float32
        assert int(stored["timestamp_us"]) == 1_000_100_000
    assert sorted(p.name for p in (cache.directory / "test" / TEST[0]).iterdir()) == [
        "000002.npz",
        "000006.npz",
        "000010.npz",
        "source.json",
    ]


def test_preprocess_resumes_and_rewrites_only_what_is_missing(tmp_path):
    root = build_tree(tmp_path / "dsec")
    config = config_for(root, tmp_path / "cache")
    first = preprocess(config, workers=1, progress=False)
    folder = RepresentationCache(config.cache_dir, REPRESENTATION).directory / "train" / TRAIN[1]
    (folder / "000004.npz").unlink()
    (folder / "000008.npz").unlink()
    leftover = folder / ".000008.npz.abc123.npz"  # what a killed writer leaves
    leftover.write_bytes(b"partial")
    kept = (folder / "000006.npz").stat().st_mtime_ns
    second = preprocess(config, workers=1, progress=False)
    assert (first.written, second.written, second.already_cached) == (first.frames, 2, first.frames - 2)
    assert not leftover.exists() and (folder / "000006.npz").stat().st_mtime_ns == kept
    assert preprocess(config, workers=1, progress=False).written == 0


def test_a_sequence_whose_files_changed_is_not_read_from_the_cache(tmp_path):
    root = build_tree(tmp_path / "dsec")
    config = config_for(root, tmp_path / "cache")
    preprocess(config, ["train"], workers=1, progress=False)
    write_sequence(root / "train" / TRAIN[2], seed=99)  # new events, same frames
    with pytest.warns(UserWarning, match=f"cache of sequence '{TRAIN[2]}'.*other input files"):
        data = DsecStereo.from_config(config, "train")
    assert data.cached_frames == (len(TRAIN) - 1) * 7
    fresh = DsecStereo.from_config(config_for(root, ""), "train")
    index = 2 * 7 + 3  # a frame of the changed sequence
    assert torch.equal(data[index]["left_mes"], fresh[index]["left_mes"])
    assert preprocess(config, ["train"], workers=1, progress=False).written == 7
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert DsecStereo.from_config(config, "train").cached_frames == len(TRAIN) * 7


def cached_sequence(tmp_path, frame_name: str) -> tuple[DataConfig, object]:
    """The config of a cached one-sequence tree and the path of one of its cached frames."""
    root = build_tree(tmp_path / "dsec")
    config = config_for(root, tmp_path / "cache", sequences=(TRAIN[0],))
    preprocess(config, ["train"], workers=1, progress=False)
    return config, RepresentationCache(config.cache_dir, REPRESENTATION).directory / "train" / TRAIN[
        0
    ] / frame_name


def test_a_damaged_cache_file_is_an_error_naming_it(tmp_path):
    config, frame = cached_sequence(tmp_path, "000002.npz")
    intact = frame.read_bytes()
    frame.write_bytes(intact[:1000])
    data = DsecStereo.from_config(config, "train")
    with pytest.raises(CacheError, match="000002.npz: unreadable cache file"):
        data[0]
    # Rerunning preprocess, as the message says, reads every cached frame back and repairs this one.
    report = preprocess(config, ["train"], workers=1, progress=False)
    assert (report.repaired, report.written, report.already_cached) == (1, 1, report.frames - 1)
    assert frame.read_bytes() == intact
    DsecStereo.from_config(config, "train")[0]


def test_preprocess_repairs_a_flipped_byte_in_parallel_workers(tmp_path):
    config, frame = cached_sequence(tmp_path, "000004.npz")
    intact = bytearray(frame.read_bytes())
    damaged = bytearray(intact)
    damaged[len(damaged) // 2] ^= 0xFF  # inside an array: only its CRC-32 tells
    frame.write_bytes(bytes(damaged))
    report = preprocess(config, ["train"], workers=2, progress=False)
    assert report.repaired == 1 and frame.read_bytes() == bytes(intact)


def write_yaml(path, document) -> str:
    path.write_text(yaml.safe_dump(document))
    return os.fspath(path)


@pytest.mark.parametrize("nested", [False, True])
def test_preprocess_command_reads_a_data_config_or_a_data_section(tmp_path, capsys, nested):
    root = build_tree(tmp_path / "dsec")
    data = {
        "root": str(root),
        "representation": {"num_channels": 3, "num_events": 4_000},
        "sequences": [TRAIN[0]],
    }
    document = {"data": data, "model": {"anything": 1}} if nested else data
    config = write_yaml(tmp_path / "config.yaml", document)
    cache_dir = tmp_path / "cache"
    argv = ["preprocess", config, "--set", f"cache_dir={cache_dir}", "--splits", "train", "--no-progress"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "written: 7 frames" in out
    key = cache_key(RepresentationConfig(num_channels=3, num_events=4_000))
    assert len(list((cache_dir / key / "train" / TRAIN[0]).glob("*.npz"))) == 7
    assert main([*argv, "--workers", "2"]) == 0 and "already cached: 7" in capsys.readouterr().out


def test_preprocess_takes_a_split_with_a_family_filter(tiny_tree, tmp_path, capsys):
    config = write_yaml(
        tmp_path / "config.yaml", {"root": str(tiny_tree), "representation": {"num_events": 2_000}}
    )
    argv = ["preprocess", config, "--set", f"cache_dir={tmp_path / 'cache'}", "--no-progress", "--splits"]
    assert main([*argv, "test:-indoor"]) == 0
    written = capsys.readouterr().out
    assert main([*argv, "test:indoor"]) == 0
    assert "written: 0 frames" not in written and "written: 0 frames" not in capsys.readouterr().out
    cached = {path.name for path in (tmp_path / "cache").glob("*/test/*")}
    assert cached and all(name.startswith("synth_") for name in cached)
    assert any("_indoor_" in name for name in cached) and any("_indoor_" not in name for name in cached)
    assert main([*argv, "tset:-indoor"]) == 2 and "unknown split 'tset:-indoor'" in capsys.readouterr().err


def test_preprocess_command_errors_are_one_line(tmp_path, capsys):
    config = write_yaml(tmp_path / "config.yaml", {"root": str(tmp_path)})
    assert main(["preprocess", config]) == 2
    assert "cache_dir is not set" in capsys.readouterr().err
    assert main(["preprocess", config, "--set", "nonsense=1"]) == 2
    assert "unknown config key 'nonsense'" in capsys.readouterr().err


def test_preprocess_reports_a_damaged_event_file_from_a_worker(tmp_path):
    root = build_tree(tmp_path / "dsec")
    path = root / "train" / TRAIN[1] / "events" / "right" / "events.h5"
    with h5py.File(path) as f:
        chunk = f["events/t"].id.get_chunk_info(1)
    data = bytearray(path.read_bytes())
    data[chunk.byte_offset : chunk.byte_offset + chunk.size] = bytes(chunk.size)
    path.write_bytes(bytes(data))
    with pytest.raises(SequenceError, match=rf"sequence '{TRAIN[1]}': .*right/events.h5: cannot read"):
        preprocess(config_for(root, tmp_path / "cache"), ["train"], workers=2, progress=False)

"""Every command on MVSEC- and M3ED-layout files: ``--dataset`` on the commands that take a data root,
``predict`` and ``info`` on a data file holding both cameras, and their refusals of bad input."""

from __future__ import annotations

import shutil

import h5py
import numpy as np
import pytest
import torch
import yaml

from conftest import REPO_ROOT
from evstereo.cli import main
from evstereo.config import to_dict
from evstereo.data import DsecStereo
from evstereo.data.config import RepresentationConfig
from evstereo.data.recording_files import benchmark_of_file, open_benchmark_recording
from evstereo.disparity_io import read_disparity_png
from evstereo.experiment.checkpoint import save_checkpoint
from evstereo.experiment.config import load_experiment
from evstereo.models import create_model
from evstereo.training.trainer import resolve

REPRESENTATION = RepresentationConfig(num_events=2000)


@pytest.fixture(scope="module")
def dsec_checkpoint(tiny_tree, tmp_path_factory):
    """A fresh ``tiny`` checkpoint whose config says ``data.dataset: dsec``, as one trained on DSEC does."""
    overrides = [f"data.root={tiny_tree}", "data.dataset=dsec"]
    config = resolve(load_experiment(REPO_ROOT / "configs" / "tiny.yaml", overrides))
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("dsec_checkpoint") / "dsec.pt"
    return save_checkpoint(path, config=to_dict(config), model=create_model(config.model))


def _mvsec_file(tree):
    return tree / "indoor_flying" / "indoor_flying1_data.hdf5"


def _m3ed_file(tree):
    name = sorted(p.name for p in tree.iterdir() if "_test_" in p.name)[0]
    return tree / name / f"{name}_data.h5"


# -- --dataset on evaluate, preprocess, adapt, train ----------------------------------------------------
def test_evaluate_reads_the_roots_layout_not_the_checkpoints(dsec_checkpoint, mvsec_tree, capsys):
    argv = ["evaluate", str(dsec_checkpoint), "--data", str(mvsec_tree), "--split", "split1_test_full"]
    argv += ["--set", "crop=null", "--device", "cpu"]
    assert main(argv) == 0
    assert "MVSEC protocol" in capsys.readouterr().out
    assert main([*argv, "--dataset", "dsec"]) == 2
    assert "unknown split 'split1_test_full'; known splits: train, test" in capsys.readouterr().err
    assert main([*argv[:-2], "--dataset", "dsec", "--split", "test"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"{mvsec_tree / 'test'}: folder not found" in err
    assert main([*argv[:-2], "--dataset", "m3ed", "--split", "test"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "holds no sequences" in err and str(mvsec_tree) in err


def test_preprocess_caches_a_split_of_each_layout(mvsec_tree, m3ed_tree, tmp_path, capsys):
    for tree, dataset, split in ((mvsec_tree, "mvsec", "split1_test_full"), (m3ed_tree, "m3ed", "test")):
        config = tmp_path / f"{dataset}.yaml"
        config.write_text(yaml.safe_dump({"root": str(tree), "representation": {"num_events": 2000}}))
        cache = tmp_path / f"cache_{dataset}"
        argv = ["preprocess", str(config), "--set", f"cache_dir={cache}", "--workers", "0", "--no-progress"]
        assert main([*argv, "--dataset", dataset, "--splits", split]) == 0, capsys.readouterr().err
        out = capsys.readouterr().out
        assert "written: 0 frames" not in out and list(cache.rglob("*.npz"))
        # a split name of another data set is refused before anything is opened or written
        assert main([*argv, "--splits", split, "ablation_val"]) == 2
        err = capsys.readouterr().err
        assert f"unknown {dataset.upper()} split 'ablation_val'" in err


@pytest.mark.slow
def test_adapt_takes_an_mvsec_root(dsec_checkpoint, mvsec_tree, tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["adapt", str(dsec_checkpoint), "--data", str(mvsec_tree), "--dataset", "mvsec"]
    argv += ["--split", "split1_train_full", "--out", str(out), "--minutes", "0.05", "--no-progress"]
    argv += ["--set", "adapt.min_proxy_density=0.001", "--set", "adapt.agreement_frames=1"]
    assert main(argv) == 0, capsys.readouterr().err
    assert (out / "checkpoints" / "last.pt").is_file()
    assert yaml.safe_load((out / "adapt.yaml").read_text())["target"]["dataset"] == "mvsec"


def test_dataset_flags_are_refused_where_they_mean_nothing(tmp_path, capsys):
    assert main(["train", "--resume", str(tmp_path), "--dataset", "mvsec"]) == 2
    assert "a resumed run keeps its own" in capsys.readouterr().err
    assert main(["adapt", "--resume", str(tmp_path), "--dataset", "mvsec"]) == 2
    assert "--dataset" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["evaluate", "x.pt", "--data", str(tmp_path), "--dataset", "kitti"])
    assert "invalid choice: 'kitti'" in capsys.readouterr().err


# -- predict and info on a benchmark's data file ---------------------------------------------------------
@pytest.mark.parametrize("dataset", ["mvsec", "m3ed"])
def test_a_data_file_reads_as_its_data_sets_sequence(dataset, mvsec_tree, m3ed_tree):
    """The recording of a data file gives the events and rectification of the data set's reader."""
    tree, path = (
        (mvsec_tree, _mvsec_file(mvsec_tree)) if dataset == "mvsec" else (m3ed_tree, _m3ed_file(m3ed_tree))
    )
    assert benchmark_of_file(path) == dataset
    recording = open_benchmark_recording(path)
    split = "split1_test_full" if dataset == "mvsec" else "test"
    name = path.name.split("_data.")[0]
    sequence = DsecStereo(tree, split, sequences=(name,), representation=REPRESENTATION).sequences[0]
    assert recording.focal_baseline == sequence.focal_baseline
    assert recording.source.common_range == sequence.common_range
    for timestamp in sequence.timestamps[:3]:
        ours = recording.source.windows(int(timestamp), REPRESENTATION)
        theirs = sequence.source.windows(int(timestamp), REPRESENTATION)
        for a, b in zip(ours, theirs):
            assert len(a) > 0
            for field in ("x", "y", "t", "p"):
                np.testing.assert_array_equal(getattr(a, field), getattr(b, field))


@pytest.mark.parametrize("dataset", ["mvsec", "m3ed"])
def test_predict_writes_disparity_and_depth_of_a_data_file(
    dataset, untrained_checkpoint, mvsec_tree, m3ed_tree, tmp_path, capsys
):
    path = _mvsec_file(mvsec_tree) if dataset == "mvsec" else _m3ed_file(m3ed_tree)
    out = tmp_path / "out"
    assert (
        main(
            [
                "predict",
                str(untrained_checkpoint),
                str(path),
                "--out",
                str(out),
                "--max-frames",
                "2",
                "--quiet",
            ]
        )
        == 0
    )
    assert "depth in metres" in capsys.readouterr().out
    focal_baseline = open_benchmark_recording(path).focal_baseline
    disparity = read_disparity_png(out / "disparity" / "000000.png")
    depth = np.load(out / "depth" / "000000.npy")
    assert depth.shape == disparity.shape and (depth > 0).any()
    # the PNG holds disparity in 1/256 px; the depth is f * b over the unrounded disparity
    positive = depth > 0
    np.testing.assert_allclose(focal_baseline / depth[positive], disparity[positive], atol=1 / 256 + 1e-4)
    assert not (depth[~positive]).any()


def test_predict_refuses_what_a_data_file_does_not_take(
    untrained_checkpoint, mvsec_tree, m3ed_tree, tmp_path, capsys
):
    mvsec_file, m3ed_file = _mvsec_file(mvsec_tree), _m3ed_file(m3ed_tree)
    base = ["predict", str(untrained_checkpoint)]
    (tmp_path / "x_calib.zip").write_bytes(b"a file that exists: a missing one is named first")
    cases = [
        ([str(mvsec_file), str(m3ed_file)], "holds both cameras; give it once"),
        ([str(m3ed_file), "--calibration", str(tmp_path / "x_calib.zip")], "holds its own calibration"),
        ([str(mvsec_file), "--sensor-size", "260", "346"], "--sensor-size"),
        ([str(mvsec_file), "--follow"], "give LEFT and RIGHT"),
    ]
    alone = tmp_path / "alone" / "indoor_flying1_data.hdf5"
    alone.parent.mkdir()
    shutil.copy(mvsec_file, alone)
    cases.append(([str(alone)], "no calibration beside it"))
    for i, (args, message) in enumerate(cases):
        out = tmp_path / f"out{i}"
        assert main([*base, *args, "--out", str(out), "--quiet"]) == 2, args
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and message in err, (args, err)
        assert not out.exists()
    # the calibration given explicitly makes the lone file readable
    calib = mvsec_tree / "indoor_flying" / "indoor_flying_calib.zip"
    out = tmp_path / "given"
    assert (
        main(
            [
                *base,
                str(alone),
                "--calibration",
                str(calib),
                "--out",
                str(out),
                "--max-frames",
                "1",
                "--quiet",
            ]
        )
        == 0
    )
    assert (out / "depth" / "000000.npy").is_file()


def test_info_sums_up_each_camera_of_a_data_file(mvsec_tree, m3ed_tree, tmp_path, capsys):
    for path, kind in ((_mvsec_file(mvsec_tree), "MVSEC davis/"), (_m3ed_file(m3ed_tree), "M3ED prophesee/")):
        recording = open_benchmark_recording(path)
        assert main(["info", str(path)]) == 0
        out = capsys.readouterr().out
        assert f"{kind}left" in out and f"{kind}right" in out
        for camera in ("left", "right"):
            assert f"events      {len(recording.source.sources[camera]):,}" in out
        assert f"resolution  {recording.source.height}x{recording.source.width}" in out
        assert main(["info", str(path), "--camera", "right"]) == 0
        out = capsys.readouterr().out
        assert f"{kind}right" in out and f"{kind}left" not in out
    # a timestamp going back in time is named with its row
    broken = tmp_path / "indoor_flying" / "indoor_flying1_data.hdf5"
    broken.parent.mkdir()
    shutil.copy(_mvsec_file(mvsec_tree), broken)
    with h5py.File(broken, "a") as f:
        f["davis/right/events"][7, 2] = 0.0
    assert main(["info", str(broken)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "davis/right/events: timestamps out of order: row 7" in err


@pytest.mark.slow
@pytest.mark.parametrize(
    "layout, splits", [("mvsec", ("split1_train_full", "split1_test_full")), ("m3ed", ("train", "test"))]
)
def test_train_runs_on_each_layout_from_the_command_line(layout, splits, mvsec_tree, m3ed_tree, tmp_path):
    root = {"mvsec": mvsec_tree, "m3ed": m3ed_tree}[layout]
    settings = [
        f"data.root={root}",
        f"data.train_split={splits[0]}",
        "data.val_split=",
        f"data.test_split={splits[1]}",
    ]
    settings += ["train.max_steps=2", "data.crop=null"]
    args = [
        "train",
        str(REPO_ROOT / "configs" / "tiny.yaml"),
        "--out",
        str(tmp_path / "run"),
        "--dataset",
        layout,
    ]
    assert main([*args, *[item for s in settings for item in ("--set", s)]]) == 0
    run = yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())
    assert run["data"]["dataset"] == layout and (tmp_path / "run" / "checkpoints" / "last.pt").is_file()

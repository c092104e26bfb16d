"""A synthetic tree in MVSEC's layout gives the DSEC layout's frames, and ``evaluate`` its protocol."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from evstereo.apps.evaluate import EvaluationInputs, evaluate_checkpoint
from evstereo.data import DsecStereo
from evstereo.synthetic.layouts import write_names

REPRESENTATION = {"num_events": 2000}


def test_mvsec_frames_equal_the_dsec_frames(tiny_tree, mvsec_tree):
    names = {new: key for key, new in write_names(tiny_tree, "mvsec").items()}
    mvsec_set = DsecStereo(mvsec_tree, "split1_test_full", representation=REPRESENTATION)
    split_dir, dsec_name = names["indoor_flying1"]
    dsec_set = DsecStereo(tiny_tree, split_dir, sequences=(dsec_name,), representation=REPRESENTATION)
    by_time = {int(t): i for i, t in enumerate(dsec_set.sequences[0].timestamps)}
    assert len(mvsec_set) >= 1
    for index in range(len(mvsec_set)):
        ours = mvsec_set[index]
        theirs = dsec_set[by_time[ours["timestamp_us"]]]
        for key in ("left_mes", "right_mes", "left_motion", "right_motion", "valid"):
            assert torch.equal(ours[key], theirs[key]), key
        np.testing.assert_array_max_ulp(ours["disparity"].numpy(), theirs["disparity"].numpy(), maxulp=1)


def test_evaluate_prints_the_protocol_beside_ours(untrained_checkpoint, mvsec_tree):
    content = evaluate_checkpoint(
        untrained_checkpoint, mvsec_tree, "split1_test_full", inputs=EvaluationInputs(["crop=null"])
    )
    assert content["dataset"] == "mvsec"
    protocol = content["protocol"]
    assert protocol["frames"] == content["frames"]
    # the protocol's mean disparity error is our per-image mean MAE
    assert protocol["mean_disparity_error_px"] == pytest.approx(
        content["disparity"]["All"]["per_image_mean"]["mae"], rel=1e-6
    )
    assert "MVSEC protocol" in content["markdown"] and "1PA [%]" in content["markdown"]


def test_m3ed_frames_equal_the_dsec_frames(tiny_tree, m3ed_tree):
    m3ed_set = DsecStereo(m3ed_tree, "test", representation=REPRESENTATION)
    dsec_set = DsecStereo(tiny_tree, "test", representation=REPRESENTATION)
    assert m3ed_set.sequences[0].source.rectification.startswith("none")
    dsec_index = {
        (s["sequence"], s["timestamp_us"]): i for i, s in ((i, dsec_set[i]) for i in range(len(dsec_set)))
    }
    checked = 0
    for index in range(len(m3ed_set)):
        ours = m3ed_set[index]
        key = (ours["sequence"], ours["timestamp_us"])
        if key not in dsec_index:
            continue  # DSEC's test csv lists every few maps; M3ED's depth file has them all
        theirs = dsec_set[dsec_index[key]]
        for field in ("left_mes", "right_mes", "left_motion", "right_motion", "valid"):
            assert torch.equal(ours[field], theirs[field]), field
        np.testing.assert_array_max_ulp(ours["disparity"].numpy(), theirs["disparity"].numpy(), maxulp=1)
        checked += 1
    assert checked >= 1


def test_m3ed_files_have_the_real_layout_and_bad_input_is_named(m3ed_tree, tmp_path):
    import shutil

    import h5py

    from evstereo.data.errors import DatasetError

    name = sorted(p.name for p in m3ed_tree.iterdir())[0]
    with h5py.File(m3ed_tree / name / f"{name}_data.h5") as f:
        assert f["prophesee/left/t"].dtype == np.int64 and f["prophesee/left/p"].dtype == np.int8
        assert (
            f["prophesee/left/x"].compression == "lzf" and f["prophesee/left/ms_map_idx"].dtype == np.uint64
        )
        assert f["prophesee/right/calib/T_to_prophesee_left"].shape == (4, 4)
    with h5py.File(m3ed_tree / name / f"{name}_depth_gt.h5") as f:
        assert f["depth/prophesee/left"].chunks[0] == 1 and np.isinf(f["depth/prophesee/left"][()]).any()
    copy = tmp_path / "m3ed"
    shutil.copytree(m3ed_tree, copy)
    with h5py.File(copy / name / f"{name}_data.h5", "a") as f:
        f["prophesee/right/calib/T_to_prophesee_left"][0, 3] = 0.0
    split = "test" if "_test_" in name else "train"
    with pytest.raises(DatasetError, match=r"T_to_prophesee_left has no baseline"):
        DsecStereo(copy, split, representation=REPRESENTATION)
    with pytest.raises(DatasetError, match=r"unknown M3ED split 'ablation_val'"):
        DsecStereo(copy, "ablation_val")

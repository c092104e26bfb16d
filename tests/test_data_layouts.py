"""A synthetic tree in MVSEC's layout gives the DSEC layout's frames, and ``evaluate`` its protocol."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from evstereo.apps.evaluate import evaluate_checkpoint
from evstereo.data import DsecStereo
from evstereo.synthetic.layouts import convert_tree, write_names

REPRESENTATION = {"num_events": 2000}


@pytest.fixture(scope="module")
def mvsec_tree(tiny_tree, tmp_path_factory):
    return convert_tree(tiny_tree, tmp_path_factory.mktemp("layouts") / "mvsec", "mvsec")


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
        untrained_checkpoint, mvsec_tree, "split1_test_full", data_overrides=["crop=null"]
    )
    assert content["dataset"] == "mvsec"
    protocol = content["protocol"]
    assert protocol["frames"] == content["frames"]
    # the protocol's mean disparity error is our per-image mean MAE
    assert protocol["mean_disparity_error_px"] == pytest.approx(
        content["disparity"]["All"]["per_image_mean"]["mae"], rel=1e-6
    )
    assert "MVSEC protocol" in content["markdown"] and "1PA [%]" in content["markdown"]

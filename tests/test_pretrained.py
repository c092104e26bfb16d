"""The shipped ``small-synthetic`` weights: found by name, loaded safely, used by every command."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from evstereo.cli import main
from evstereo.experiment.checkpoint import safe_load
from evstereo.experiment.loading import load_trained_model
from evstereo.models import load_pretrained, shipped_names
from evstereo.models.pretrained import UnknownModelError, shipped_path


def test_every_shipped_model_is_in_the_package_and_small():
    assert shipped_names() == ("small-synthetic",)
    path = shipped_path("small-synthetic")
    assert path.is_file()
    assert path.stat().st_size < 3e6
    state = safe_load(path)  # weights_only: nothing in it can run code
    assert set(state) == {"format", "evstereo_version", "config", "model", "step", "metrics"}
    assert state["step"] > 0
    assert state["config"]["data"]["root"] == ""  # no path of the machine it was trained on


def test_load_pretrained_gives_the_trained_small_model_in_eval_mode():
    model = load_pretrained("small-synthetic")
    assert model.config.preset == "small_guided" and model.config.uses_hints and not model.training
    weights = safe_load(shipped_path("small-synthetic"))["model"]
    for key, value in model.state_dict().items():
        assert torch.equal(value, weights[key]), key


def test_an_unknown_name_lists_the_shipped_models():
    with pytest.raises(
        UnknownModelError, match="'small-dsec' is not a shipped model; shipped models: small-synthetic"
    ):
        load_pretrained("small-dsec")


def test_a_file_of_a_shipped_models_name_is_preferred(untrained_checkpoint, tmp_path, monkeypatch):
    (tmp_path / "small-synthetic").write_bytes(untrained_checkpoint.read_bytes())
    monkeypatch.chdir(tmp_path)
    model, config, _ = load_trained_model("small-synthetic")
    assert config.name == "tiny"


def test_the_shipped_model_beats_a_constant_disparity_on_unseen_synthetic_data(tiny_tree, tmp_path):
    """The tiny preset is not what the weights were trained on (48x64, disparities up to 12 px, its
    own sequences): a trained model must still beat the best constant disparity there (the median of
    the ground truth), which fresh weights miss by a factor of ten (docs/weights.md)."""
    out = tmp_path / "eval"
    assert (
        main(["evaluate", "small-synthetic", "--data", str(tiny_tree), "--split", "test", "--out", str(out)])
        == 0
    )
    metrics = json.loads((out / "metrics.json").read_text())
    model_mae = metrics["disparity"]["All"]["pooled"]["mae"]
    targets = []
    from evstereo.data import DsecStereo

    data = DsecStereo(tiny_tree, "test")
    for index in range(len(data)):
        sample = data[index]
        targets.append(sample["disparity"][sample["valid"]].numpy())
    target = np.concatenate(targets)
    constant_mae = float(np.abs(target - np.median(target)).mean())
    assert model_mae < 0.95 * constant_mae, (model_mae, constant_mae)


def test_predict_takes_the_name(tiny_tree, tmp_path):
    left, right = (
        tiny_tree / "train" / "synth_planes_train_00" / "events" / side / "events.h5"
        for side in ("left", "right")
    )
    out = tmp_path / "pred"
    assert (
        main(["predict", "small-synthetic", str(left), str(right), "--out", str(out), "--max-frames", "2"])
        == 0
    )
    assert len(list((out / "disparity").glob("*.png"))) == 2


def test_export_weights_writes_a_checkpoint_without_training_state(untrained_checkpoint, tmp_path):
    out = tmp_path / "weights.pt"
    assert main(["export", str(untrained_checkpoint), "--weights", str(out)]) == 0
    state = safe_load(out)
    assert "optimizer" not in state and "rng" not in state
    assert state["config"]["data"]["root"] == "" and safe_load(untrained_checkpoint)["config"]["data"]["root"]
    original, _, _ = load_trained_model(untrained_checkpoint)
    exported, _, _ = load_trained_model(out)
    for key, value in original.state_dict().items():
        assert torch.equal(value, exported.state_dict()[key]), key


def test_export_weights_of_a_damaged_checkpoint_writes_nothing(tmp_path):
    damaged = tmp_path / "damaged.pt"
    damaged.write_bytes(b"not a checkpoint")
    out = tmp_path / "weights.pt"
    assert main(["export", str(damaged), "--weights", str(out)]) == 2
    assert list(tmp_path.iterdir()) == [damaged]

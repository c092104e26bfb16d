"""``evstereo evaluate --set``: a checkpoint evaluated with another representation than it trained on."""

from __future__ import annotations

import pytest

from evstereo.apps.evaluate import evaluate_checkpoint
from evstereo.cli import main
from evstereo.data import DsecStereo
from evstereo.experiment.loading import load_trained_model


def test_representation_overrides_change_what_the_model_sees(untrained_checkpoint, tiny_tree, monkeypatch):
    seen = []
    original = DsecStereo.from_config

    def recording(config, *args, **kwargs):
        seen.append(config)
        return original(config, *args, **kwargs)

    monkeypatch.setattr(DsecStereo, "from_config", staticmethod(recording))
    trained = load_trained_model(untrained_checkpoint)[1].data.representation
    as_trained = evaluate_checkpoint(untrained_checkpoint, tiny_tree, "test")
    other = evaluate_checkpoint(
        untrained_checkpoint, tiny_tree, "test", data_overrides=["data.representation.num_events=500"]
    )
    assert seen[0].representation == trained and seen[1].representation.num_events == 500
    assert seen[1].representation.num_channels == trained.num_channels
    assert as_trained["disparity"]["All"] != other["disparity"]["All"]


def test_representation_overrides_must_keep_the_networks_channels(untrained_checkpoint, tiny_tree, capsys):
    args = ["evaluate", str(untrained_checkpoint), "--data", str(tiny_tree), "--split", "test"]
    assert main([*args, "--set", "representation.num_channels=4"]) == 2
    assert "model.num_channels=10 but data.representation.num_channels=4" in capsys.readouterr().err
    assert main([*args, "--set", "data.representation.no_such_field=1"]) == 2
    assert "unknown config key 'representation.no_such_field'" in capsys.readouterr().err


@pytest.mark.parametrize("bad", ["data.representation.num_events=0", "representation.window=sliding"])
def test_bad_override_values_name_the_field(untrained_checkpoint, tiny_tree, bad):
    with pytest.raises(ValueError, match="representation.(num_events|window)"):
        evaluate_checkpoint(untrained_checkpoint, tiny_tree, "test", data_overrides=[bad])

"""``evstereo evaluate --set``: a checkpoint evaluated with another representation than it trained on."""

from __future__ import annotations

import pytest

from evstereo.apps.evaluate import EvaluationInputs, evaluate_checkpoint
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
        untrained_checkpoint,
        tiny_tree,
        "test",
        inputs=EvaluationInputs(["data.representation.num_events=500"]),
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
        evaluate_checkpoint(untrained_checkpoint, tiny_tree, "test", inputs=EvaluationInputs([bad]))


@pytest.mark.slow
def test_evaluate_writes_a_video_of_every_frame_and_a_report_page_with_its_figures(
    untrained_checkpoint, tiny_tree, tmp_path, capsys
):
    import cv2

    out, video = tmp_path / "eval", tmp_path / "eval.mp4"
    args = ["evaluate", str(untrained_checkpoint), "--data", str(tiny_tree), "--split", "test:indoor"]
    assert main([*args, "--out", str(out), "--figures", "2", "--video", str(video)]) == 0
    assert f"video: {video}" in capsys.readouterr().out
    frames = evaluate_checkpoint(untrained_checkpoint, tiny_tree, "test:indoor")["frames"]
    capture = cv2.VideoCapture(str(video))
    count = 0
    while capture.read()[0]:
        count += 1
    assert count == frames == int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
    page = (out / "report.html").read_text()
    figures = sorted((out / "figures").glob("*.png"))
    assert len(figures) == 2 and page.count('src="data:image/png;base64,') == 2
    assert all(f"](figures/{path.name})" in (out / "report.md").read_text() for path in figures)
    # The video is written again only with --force.
    assert main([*args, "--video", str(video)]) == 2
    assert "the file exists (--force replaces it)" in capsys.readouterr().err

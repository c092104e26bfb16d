"""``evstereo demo`` end to end on the tiny preset (a smoke run; the real demo trains for minutes)."""

import json

import cv2
import pytest

from evstereo.cli import main


@pytest.mark.slow
def test_demo_on_the_tiny_preset_writes_report_metrics_pictures_and_a_usable_checkpoint(
    tiny_tree, tmp_path, capsys
):
    out = tmp_path / "demo"
    assert (
        main(["demo", "--preset", "tiny", "--minutes", "0.5", "--data", str(tiny_tree), "--out", str(out)])
        == 0
    )
    printed = capsys.readouterr().out
    assert "ev_mgdispnet_small" in printed and "sgbm" in printed and "median" in printed
    content = json.loads((out / "metrics.json").read_text())
    assert set(content["methods"]) == {"ev_mgdispnet_small", "sgbm", "sgbm_filled", "median"}
    for method in content["methods"].values():
        assert method["pooled"]["num_images"] == content["test_frames"] > 0
    assert content["methods"]["ev_mgdispnet_small"]["pooled"]["density"] == 1.0
    assert 0 < content["methods"]["sgbm"]["pooled"]["density"] < 1
    assert set(content["target"]["checks"]) == {
        "mae_vs_sgbm",
        "mae_vs_sgbm_filled",
        "mae_vs_median",
        "density",
    }
    report = (out / "report.md").read_text()
    for picture in ("training_curve.png", "network_input.png"):
        assert f"figures/{picture}" in report and cv2.imread(str(out / "figures" / picture)) is not None
    assert len(list((out / "figures").glob("panel_*.png"))) >= 1
    checkpoint = out / "run" / "checkpoints" / "last.pt"
    assert main(["evaluate", str(checkpoint), "--data", str(tiny_tree), "--split", "test"]) == 0


def test_demo_refuses_a_data_set_of_another_preset(tiny_tree, tmp_path, capsys):
    assert main(["demo", "--data", str(tiny_tree), "--out", str(tmp_path / "d"), "--minutes", "0.1"]) == 2
    assert "holds the synthetic preset 'tiny', not 'demo'" in capsys.readouterr().err

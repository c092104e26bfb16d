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
    methods = {"ev_mgdispnet_small", "ev_mgdispnet_small_on_sgbm_pixels", "sgbm", "sgbm_filled", "median"}
    assert set(content["methods"]) == methods
    assert content["train_split"] == "ablation_train:-indoor" and content["test_split"] == "test:-indoor"
    for method in content["methods"].values():
        assert method["pooled"]["num_images"] == content["test_frames"] > 0
    assert content["methods"]["ev_mgdispnet_small"]["pooled"]["density"] == 1.0
    sgbm = content["methods"]["sgbm"]["pooled"]
    like = content["methods"]["ev_mgdispnet_small_on_sgbm_pixels"]["pooled"]
    assert 0 < sgbm["density"] < 1
    # The like-for-like row is the model on exactly SGBM's pixels.
    assert like["num_pixels"] == sgbm["num_pixels"] and like["density"] == sgbm["density"]
    held = content["held_out"]
    assert held["families"] == ["indoor"] and held["test_split"] == "test:indoor" and held["test_frames"] == 3
    assert set(held["methods"]) == methods
    for method in held["methods"].values():
        assert method["pooled"]["num_images"] == held["test_frames"]
    assert set(content["target"]["checks"]) == {
        "mae_vs_sgbm",
        "mae_vs_sgbm_filled",
        "mae_vs_median",
        "density",
        "mae_on_sgbm_pixels_vs_sgbm",
        "1pe_on_sgbm_pixels_vs_sgbm",
        "held_out_mae_vs_sgbm_filled",
        "held_out_mae_vs_in_family",
    }
    adapted = content["held_out_adapted"]
    assert adapted["adapt_split"] == "train:indoor" and adapted["test_split"] == "test:indoor"
    assert set(adapted["methods"]) == {"before", "after", "after_on_sgbm_pixels", "sgbm", "sgbm_filled"}
    assert adapted["methods"]["before"] == held["methods"]["ev_mgdispnet_small"]
    assert adapted["methods"]["after"]["pooled"]["num_images"] == held["test_frames"]
    assert set(adapted["checks"]) == {
        "mae_below_sgbm_on_its_pixels",
        "1pe_below_sgbm",
        "not_worse_than_before",
    }
    assert (out / "adapt" / "checkpoints" / "last.pt").is_file()
    report = (out / "report.md").read_text()
    assert "A scene family never seen in training: indoor" in report
    assert "After adapting to indoor without its ground truth" in report
    assert "EV-MGDispNet on the pixels SGBM answers" in report
    assert "held-out family (test:indoor)" in printed
    for picture in ("training_curve.png", "network_input.png"):
        assert f"figures/{picture}" in report and cv2.imread(str(out / "figures" / picture)) is not None
    assert len(list((out / "figures").glob("panel_*.png"))) >= 1
    checkpoint = out / "run" / "checkpoints" / "last.pt"
    assert main(["evaluate", str(checkpoint), "--data", str(tiny_tree), "--split", "test:indoor"]) == 0


def test_demo_refuses_a_data_set_of_another_preset(tiny_tree, tmp_path, capsys):
    assert main(["demo", "--data", str(tiny_tree), "--out", str(tmp_path / "d"), "--minutes", "0.1"]) == 2
    assert "holds the synthetic preset 'tiny', not 'demo'" in capsys.readouterr().err


def test_held_out_split_follows_the_training_split():
    from evstereo.apps.demo import held_out_split

    assert held_out_split("train:-indoor", "test:-indoor") == "test:indoor"
    assert held_out_split("ablation_train:-indoor+driving", "test") == "test:indoor+driving"
    assert held_out_split("train", "test") is None and held_out_split("train:planes", "test:planes") is None


def test_demo_refuses_a_data_set_of_an_older_format(tiny_tree, tmp_path, capsys):
    import shutil

    import yaml

    old = tmp_path / "old"
    shutil.copytree(tiny_tree, old)
    meta = yaml.safe_load((old / "meta.yaml").read_text())
    meta["format_version"] = 1
    (old / "meta.yaml").write_text(yaml.safe_dump(meta))
    args = ["demo", "--preset", "tiny", "--data", str(old), "--out", str(tmp_path / "d"), "--minutes", "0.1"]
    assert main(args) == 2
    assert "format version 1" in capsys.readouterr().err


@pytest.mark.slow
def test_the_demo_prints_no_warning_and_no_traceback_from_data_generation_to_report(tmp_path):
    """Every stage in a real process (generation of the tiny set, training, evaluation, baselines,
    adaptation, report): standard error holds progress bars only, and report.html is written."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    source = str(Path(__file__).resolve().parents[1] / "src")
    out = tmp_path / "demo"
    done = subprocess.run(
        [sys.executable, "-m", "evstereo", "demo", "--preset", "tiny", "--minutes", "0.3", "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": source, "PYTHONWARNINGS": "default"},
        timeout=900,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    for bad in ("Warning", "warning", "Traceback", "Error"):
        assert bad not in done.stderr, done.stderr[-3000:]
    assert "report:" in done.stdout and (out / "report.html").is_file()


@pytest.mark.slow
def test_a_hint_trained_demo_reports_its_self_guided_rows(tiny_tree, tmp_path):
    out = tmp_path / "demo"
    guided = ["--set", "model.preset=small_guided", "--set", "data.hints.probability=0.5"]
    args = ["demo", "--preset", "tiny", "--minutes", "0.5", "--data", str(tiny_tree), "--out", str(out)]
    assert main([*args, *guided]) == 0
    content = json.loads((out / "metrics.json").read_text())
    model = "ev_mgdispnet_small_guided"
    for methods in (content["methods"], content["held_out"]["methods"]):
        assert {f"{model}_self_guided", "proxies"} <= set(methods)
        assert methods[f"{model}_self_guided"]["pooled"]["density"] == 1.0
        assert 0 < methods["proxies"]["pooled"]["density"] < 1
    adapted = content["held_out_adapted"]["methods"]
    assert adapted["before_self_guided"] == content["held_out"]["methods"][f"{model}_self_guided"]
    assert "after_self_guided" in adapted
    report = (out / "report.md").read_text()
    assert "self-guided (proxy hints; no ground truth)" in report and "self-guided after adaptation" in report

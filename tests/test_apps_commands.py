"""``evstereo evaluate``, ``predict`` and ``submit`` through their entry point, on the tiny preset."""

import json
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import REPO_ROOT
from evstereo.apps.submit import SubmissionError, validate_submission
from evstereo.cli import main
from evstereo.disparity_io import read_disparity_png
from evstereo.events import read_events, write_npz

TINY = str(REPO_ROOT / "configs" / "tiny.yaml")


@pytest.fixture(scope="module")
def checkpoint(tiny_tree, tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("run") / "tiny"
    assert main(["train", TINY, "--set", f"data.root={tiny_tree}", "--out", str(run)]) == 0
    return run / "checkpoints" / "last.pt"


def test_evaluate_writes_tables_json_and_figures(checkpoint, tiny_tree, tmp_path, capsys):
    out = tmp_path / "eval"
    assert (
        main(
            [
                "evaluate",
                str(checkpoint),
                "--data",
                str(tiny_tree),
                "--split",
                "test",
                "--out",
                str(out),
                "--figures",
                "2",
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert "Table 1 layout" in printed and "Table 4 layout" in printed and "synth_planes_test_00" in printed
    content = json.loads((out / "metrics.json").read_text())
    pooled = content["disparity"]["All"]["pooled"]
    assert pooled["num_images"] == content["frames"] > 0 and pooled["mae"] > 0
    assert set(content["disparity"]["All"]) == {"pooled", "per_image_mean"}
    assert "Synthetic" in content["disparity"]["cities"]
    assert 0 < content["eaa_consistency"]["All"]["ssim"] <= 1
    figures = sorted((out / "figures").glob("*.png"))
    assert len(figures) == 2 and cv2.imread(str(figures[0])) is not None
    assert "Table 3 layout" in (out / "report.md").read_text()


def test_evaluate_refuses_a_split_without_ground_truth(checkpoint, tiny_tree, tmp_path, capsys):
    test_root = tmp_path / "no_gt"
    (test_root / "test").mkdir(parents=True)
    sequence = tiny_tree / "test" / "synth_planes_test_00"
    target = test_root / "test" / "synth_planes_test_00"
    target.mkdir()
    for part in ("events", "calibration"):
        (target / part).symlink_to(sequence / part)
    (target / "synth_planes_test_00.csv").symlink_to(sequence / "synth_planes_test_00.csv")
    assert main(["evaluate", str(checkpoint), "--data", str(test_root), "--split", "test"]) == 2
    assert "no ground truth" in capsys.readouterr().err


def test_predict_on_dsec_h5_pairs_writes_pngs_colour_and_depth(checkpoint, tiny_tree, tmp_path, capsys):
    sequence = tiny_tree / "test" / "synth_planes_test_00"
    out = tmp_path / "pred"
    args = [
        "predict", str(checkpoint),
        str(sequence / "events" / "left" / "events.h5"), str(sequence / "events" / "right" / "events.h5"),
        "--out", str(out), "--calibration", str(sequence / "calibration" / "cam_to_cam.yaml"), "--rate", "20",
    ]  # fmt: skip
    assert main(args) == 0
    assert "rectify_map.h5 beside each events.h5" in capsys.readouterr().out
    pngs = sorted((out / "disparity").glob("*.png"))
    assert len(pngs) >= 3
    raw = cv2.imread(str(pngs[0]), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw.shape == (48, 64)
    disparity = read_disparity_png(pngs[0])
    depth = np.load(out / "depth" / pngs[0].with_suffix(".npy").name)
    positive = disparity > 0
    focal_baseline = 58.33 * 0.6
    np.testing.assert_allclose(depth[positive], focal_baseline / disparity[positive], rtol=2e-3)
    assert len(list((out / "color").glob("*.png"))) == len(pngs)
    rows = (out / "timestamps.csv").read_text().splitlines()
    assert rows[0].startswith("#") and len(rows) == len(pngs) + 1


def test_predict_on_npz_pairs_at_given_timestamps(checkpoint, tiny_tree, tmp_path):
    sequence = tiny_tree / "test" / "synth_planes_test_00"
    paths = []
    for side in ("left", "right"):
        events = read_events(sequence / "events" / side / "events.h5", 48, 64)
        paths.append(write_npz(tmp_path / f"{side}.npz", events))
    t_mid = int(read_events(paths[0]).t[len(read_events(paths[0])) // 2])
    out = tmp_path / "pred"
    assert (
        main(
            [
                "predict",
                str(checkpoint),
                str(paths[0]),
                str(paths[1]),
                "--out",
                str(out),
                "--timestamps",
                str(t_mid),
            ]
        )
        == 0
    )
    assert [p.name for p in (out / "disparity").glob("*.png")] == ["000000.png"]
    assert not (out / "depth").exists()


def test_predict_rejects_mismatched_sensor_sizes(checkpoint, tmp_path, capsys):
    from conftest import random_events

    left = write_npz(tmp_path / "l.npz", random_events(100, 48, 64))
    right = write_npz(tmp_path / "r.npz", random_events(100, 40, 64))
    assert main(["predict", str(checkpoint), str(left), str(right), "--out", str(tmp_path / "o")]) == 2
    assert "left sensor is 48x64, right is 40x64" in capsys.readouterr().err


def test_submit_writes_a_validated_zip(checkpoint, tiny_tree, tmp_path, capsys):
    out = tmp_path / "submission.zip"
    assert main(["submit", str(checkpoint), "--dsec-root", str(tiny_tree), "--out", str(out)]) == 0
    assert "not DSEC's test set" in capsys.readouterr().out
    expected = []
    for sequence in sorted((tiny_tree / "test").iterdir()):
        csv = (sequence / f"{sequence.name}.csv").read_text().splitlines()[1:]
        expected += [f"{sequence.name}/{int(row.split(',')[1]):06d}.png" for row in csv if row.strip()]
    with zipfile.ZipFile(out) as archive:
        names = sorted(archive.namelist())
        assert names == sorted(expected)
        image = cv2.imdecode(np.frombuffer(archive.read(names[0]), np.uint8), cv2.IMREAD_UNCHANGED)
    assert image.dtype == np.uint16 and image.shape == (48, 64)


def test_submission_validation_names_what_is_wrong(tmp_path):
    folder = tmp_path / "sub"
    (folder / "seq").mkdir(parents=True)
    cv2.imwrite(str(folder / "seq" / "000002.png"), np.zeros((4, 6), np.uint16))
    with pytest.raises(SubmissionError, match=r"seq: 1 PNGs for 2 csv rows \(missing \['000004.png'\]"):
        validate_submission(folder, {"seq": [2, 4]}, (4, 6))
    cv2.imwrite(str(folder / "seq" / "000004.png"), np.zeros((4, 6), np.uint8))
    with pytest.raises(SubmissionError, match=r"seq/000004.png: expected uint16 \(4, 6\), got uint8"):
        validate_submission(folder, {"seq": [2, 4]}, (4, 6))
    cv2.imwrite(str(folder / "seq" / "000004.png"), np.zeros((4, 6), np.uint16))
    validate_submission(folder, {"seq": [2, 4]}, (4, 6))
    with pytest.raises(SubmissionError, match="expected uint16 \\(480, 640\\)"):
        validate_submission(folder, {"seq": [2, 4]}, (480, 640))


def test_submit_refuses_a_name_that_is_not_a_zip(checkpoint, tiny_tree, tmp_path, capsys):
    assert (
        main(["submit", str(checkpoint), "--dsec-root", str(tiny_tree), "--out", str(tmp_path / "s.tar")])
        == 2
    )
    assert "must be a .zip" in capsys.readouterr().err
    assert not (tmp_path / "s.tar").exists()

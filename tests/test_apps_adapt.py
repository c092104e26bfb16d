"""``evstereo adapt``: adaptation without ground truth, on a root without ``disparity/`` and on a pair
of recordings; its refusals of bad input, each before anything is written."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import folder_state
from evstereo.apps.adapt import AdaptError, AdaptJob, AdaptTarget, adapt
from evstereo.cli import main
from evstereo.data.errors import DatasetError
from evstereo.events import Events, identity_rectify_map, write_dsec_events, write_rectify_map
from evstereo.experiment.checkpoint import CheckpointError
from evstereo.experiment.loading import load_trained_model
from evstereo.training.run_dir import read_metrics

QUICK = ("adapt.min_proxy_density=0.001", "adapt.checkpoint_every_steps=1", "adapt.agreement_frames=1")


@pytest.fixture(scope="module")
def unlabelled_root(tiny_tree, tmp_path_factory) -> Path:
    """The tiny tree without any ground truth: every ``disparity/`` folder removed."""
    root = tmp_path_factory.mktemp("unlabelled") / "tiny"
    shutil.copytree(tiny_tree, root)
    for folder in list(root.glob("*/*/disparity")):
        shutil.rmtree(folder)
    assert not list(root.rglob("*.png"))
    return root


class _GroundTruthWatch:
    """Records every path under a ``disparity`` folder that Python opens or lists (audit hook)."""

    def __init__(self):
        self.active = False
        self.seen: list[str] = []
        sys.addaudithook(self._hook)

    def _hook(self, event: str, args: tuple) -> None:
        if not self.active or event not in ("open", "os.listdir", "os.scandir", "glob.glob"):
            return
        if args and isinstance(args[0], (str, bytes, Path)):
            path = str(args[0])
            if "disparity" in Path(path).parts or path.endswith("timestamps.txt"):
                self.seen.append(path)


WATCH = _GroundTruthWatch()


@pytest.mark.slow
def test_adapt_never_opens_ground_truth(tiny_tree, untrained_checkpoint, tmp_path):
    """On a tree that has ground truth, none of it is opened: its PNGs and timestamps are replaced
    by garbage too, so a read by any library would fail."""
    root = tmp_path / "tiny"
    shutil.copytree(tiny_tree, root)
    replaced = [p for p in root.rglob("*") if "disparity" in p.parts and p.is_file()]
    for path in replaced:
        path.write_bytes(b"not ground truth")
    assert replaced
    out = tmp_path / "run"
    WATCH.active = True
    try:
        result = adapt(
            AdaptJob(str(untrained_checkpoint), AdaptTarget(str(root), "train"), str(out), 0.05, QUICK)
        )
    finally:
        WATCH.active = False
    assert WATCH.seen == []
    assert result.frames > 0 and (tmp_path / "run" / "checkpoints" / "last.pt").is_file()


@pytest.mark.slow
def test_adapt_on_a_root_without_ground_truth_writes_a_run_folder(
    unlabelled_root, untrained_checkpoint, tmp_path
):
    out = tmp_path / "run"
    result = adapt(
        AdaptJob(str(untrained_checkpoint), AdaptTarget(str(unlabelled_root), "train"), str(out), 0.5, QUICK)
    )
    assert (out / "checkpoints" / "last.pt").is_file() and (out / "config.yaml").is_file()
    kinds = [record["kind"] for record in read_metrics(out / "metrics.jsonl")]
    assert kinds[:2] == ["proxies", "before"] and kinds[-1] == "after" and "train" in kinds
    assert 0 < result.proxy_density < 1
    assert np.isfinite(result.before["mae_px"]) and np.isfinite(result.after["mae_px"])
    model, config, metrics = load_trained_model(out / "checkpoints" / "last.pt")
    assert config.data.root == str(unlabelled_root)
    assert metrics["agreement_after"] == result.after
    # --resume continues from the saved step, dropping the records of steps past it (what a killed
    # run logged after its last save) and a line cut short; a new adaptation into the folder is refused.
    with open(out / "metrics.jsonl", "a") as metrics_file:
        metrics_file.write(json.dumps({"kind": "train", "step": result.steps + 1, "loss": -1.0}) + "\n")
        metrics_file.write('{"kind": "train", "st')
    again = adapt(AdaptJob("", AdaptTarget(), str(out), 0.05, resume=True, progress=False))
    assert again.steps >= result.steps
    records = read_metrics(out / "metrics.jsonl")
    assert records[-1]["kind"] == "after"
    steps = [record["step"] for record in records if record["kind"] == "train"]
    assert steps == sorted(set(steps)) and -1.0 not in [r.get("loss") for r in records]
    with pytest.raises(AdaptError, match="already holds an adaptation"):
        adapt(AdaptJob(str(untrained_checkpoint), AdaptTarget(str(unlabelled_root)), str(out), 0.05, QUICK))


@pytest.mark.slow
def test_adapt_a_pair_of_recordings_from_the_command_line(
    unlabelled_root, untrained_checkpoint, tmp_path, capsys
):
    sequence = next((unlabelled_root / "train").iterdir()) / "events"
    out = tmp_path / "pair"
    code = main(
        [
            "adapt",
            str(untrained_checkpoint),
            str(sequence / "left" / "events.h5"),
            str(sequence / "right" / "events.h5"),
            "--out",
            str(out),
            "--minutes",
            "0.05",
            "--no-progress",
            *[item for pair in (("--set", s) for s in QUICK) for item in pair],
        ]
    )
    assert code == 0
    assert "agreement with them" in capsys.readouterr().out
    assert (out / "checkpoints" / "last.pt").is_file()


@pytest.mark.parametrize("minutes", [0, -1, float("nan"), 1e9])
def test_bad_minutes_are_refused_before_anything_is_written(
    untrained_checkpoint, unlabelled_root, tmp_path, minutes
):
    out = tmp_path / "run"
    with pytest.raises(AdaptError, match="--minutes"):
        adapt(AdaptJob(str(untrained_checkpoint), AdaptTarget(str(unlabelled_root)), str(out), minutes))
    assert not out.exists()


def test_a_checkpoint_that_is_not_a_model_is_refused(unlabelled_root, tmp_path):
    bogus = tmp_path / "notes.pt"
    bogus.write_text("these are not weights")
    out = tmp_path / "run"
    with pytest.raises(CheckpointError, match="notes.pt"):
        adapt(AdaptJob(str(bogus), AdaptTarget(str(unlabelled_root)), str(out), 1.0))
    assert not out.exists()


def test_an_output_folder_holding_another_run_is_refused(untrained_checkpoint, unlabelled_root, tmp_path):
    out = tmp_path / "run"
    (out / "checkpoints").mkdir(parents=True)
    (out / "config.yaml").write_text("name: a training run\n")
    before = folder_state(out)
    with pytest.raises(AdaptError, match="already holds a training run"):
        adapt(AdaptJob(str(untrained_checkpoint), AdaptTarget(str(unlabelled_root)), str(out), 1.0))
    assert folder_state(out) == before


def test_too_sparse_proxy_labels_are_refused_with_the_density(
    untrained_checkpoint, unlabelled_root, tmp_path
):
    out = tmp_path / "run"
    job = AdaptJob(
        str(untrained_checkpoint),
        AdaptTarget(str(unlabelled_root)),
        str(out),
        1.0,
        ("adapt.min_proxy_density=0.9",),
        progress=False,
    )
    with pytest.raises(AdaptError, match=r"cover \d+\.\d+ % of the pixels.*too sparse.*events_per_pixel"):
        adapt(job)
    assert not out.exists()


def test_a_root_whose_cameras_share_no_time_is_refused(untrained_checkpoint, tmp_path):
    root = tmp_path / "root"
    rng = np.random.default_rng(0)
    for camera, start in (("left", 1_000_000), ("right", 2_000_000)):
        t = np.sort(rng.integers(start, start + 300_000, 5_000))
        events = Events.from_arrays(
            rng.integers(0, 64, 5_000), rng.integers(0, 48, 5_000), t, rng.integers(0, 2, 5_000), 48, 64
        )
        folder = root / "train" / "apart" / "events" / camera
        write_dsec_events(folder / "events.h5", events)
        write_rectify_map(folder / "rectify_map.h5", identity_rectify_map(48, 64))
    out = tmp_path / "run"
    with pytest.raises(DatasetError, match="apart"):
        adapt(AdaptJob(str(untrained_checkpoint), AdaptTarget(str(root)), str(out), 1.0))
    assert not out.exists()


def test_settings_outside_adapt_and_data_are_refused(untrained_checkpoint, unlabelled_root, tmp_path):
    with pytest.raises(AdaptError, match="model cannot change"):
        adapt(
            AdaptJob(
                str(untrained_checkpoint),
                AdaptTarget(str(unlabelled_root)),
                str(tmp_path / "r"),
                1.0,
                ("model.preset=base",),
            )
        )

"""The DSEC layout module: what the synthetic writer writes is what the reader finds."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from evstereo.data import layout
from evstereo.data.splits import family_of


def test_sequence_paths_are_dsec_s():
    seq = Path("root/train/zurich_city_00_a")
    assert layout.sequence_path("root", "train", "zurich_city_00_a") == seq
    assert layout.events_path(seq, "left") == seq / "events/left/events.h5"
    assert layout.rectify_map_path(seq, "right") == seq / "events/right/rectify_map.h5"
    assert layout.rectify_map_beside(seq / "events/left/events.h5") == seq / "events/left/rectify_map.h5"
    assert layout.disparity_path(seq, layout.file_index(3)) == seq / "disparity/event/000006.png"
    assert layout.timestamps_path(seq) == seq / "disparity/timestamps.txt"
    assert layout.calibration_path(seq) == seq / "calibration/cam_to_cam.yaml"
    assert layout.test_csv_candidates("root", "thun_01_a") == (
        Path("root/test/thun_01_a/thun_01_a.csv"),
        Path("root/test_disparity_timestamps/thun_01_a.csv"),
    )
    assert layout.SENSOR_SIZE == (480, 640) and layout.CAMERAS == ("left", "right")


def test_test_csv_text_starts_with_the_header():
    assert layout.test_csv_text([(100, 2), (300, 6)]) == "# timestamp_us, file_index\n100, 2\n300, 6\n"


@pytest.mark.parametrize(
    "name, parts",
    [
        ("synth_indoor_test_03", ("indoor", "test", 3)),
        ("synth_planes_train_117", ("planes", "train", 117)),
        ("synth_train_00", None),
        ("synth_indoor_val_00", None),
        ("synth_indoor_test_x1", None),
        ("synth_in2door_test_01", None),
        ("zurich_city_14_c", None),
    ],
)
def test_synthetic_names_round_trip(name, parts):
    parsed = layout.parse_synthetic_name(name)
    assert (None if parsed is None else (parsed.family, parsed.split, parsed.index)) == parts
    assert family_of(name) == (None if parts is None else parts[0])
    if parts is not None:
        digits = len(name.rsplit("_", 1)[1])
        assert layout.synthetic_sequence_name(*parts, digits=digits) == name


def test_the_layout_imports_neither_torch_nor_the_data_pipeline():
    code = "import sys, evstereo.data.layout; print(sorted(m for m in ('torch', 'evstereo.data.dataset') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_the_synthetic_writer_writes_what_the_layout_names(tiny_tree):
    root = tiny_tree
    names = sorted(p.name for p in (root / "test").iterdir())
    assert all(layout.parse_synthetic_name(n).split == "test" for n in names)
    seq = root / "test" / names[0]
    for camera in layout.CAMERAS:
        assert layout.events_path(seq, camera).is_file() and layout.rectify_map_path(seq, camera).is_file()
    assert layout.timestamps_path(seq).is_file() and layout.calibration_path(seq).is_file()
    assert layout.test_csv_path(seq).read_text().startswith(layout.TEST_CSV_HEADER + "\n")
    assert layout.disparity_path(seq, layout.file_index(1)).is_file()
    assert {p.name for p in seq.iterdir()} == {*layout.SEQUENCE_ENTRIES, layout.test_csv_path(seq).name}

"""The second hostile-input round (issue 24) beyond the table: output folders that must be left as
they were, shipped weights with a flipped bit, a real full file system, a stalled stream camera,
a damaged ms_to_idx bucket, and a resume from a weights-only file."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest

from conftest import REPO_ROOT, folder_state, random_events
from evstereo.cli import main
from evstereo.events import DsecEventReader, EventFileError, EventsError, write_dsec_events
from evstereo.inference.stream.buffer import CameraBuffer
from evstereo.io_utils import atomic_write_bytes
from evstereo.limits import LimitError, check_memory
from evstereo.models.pretrained import DamagedWeightsError, shipped_path, verify_shipped
from evstereo.output_folder import OutputFolder, OutputFolderError

OWNED = ("disparity/[0-9]*.png", "timestamps.csv")
TINY = str(REPO_ROOT / "configs" / "tiny.yaml")


def _earlier_results(out: Path) -> None:
    (out / "disparity").mkdir(parents=True)
    for number in range(3):
        (out / "disparity" / f"{number:06d}.png").write_bytes(b"old %d" % number)
    (out / "timestamps.csv").write_text("# index, timestamp_us\n")
    (out / "notes.txt").write_text("the user's")


def test_a_failed_swap_puts_every_earlier_result_back(tmp_path):
    out = tmp_path / "out"
    _earlier_results(out)
    before = folder_state(out)
    output = OutputFolder(out, OWNED, True, "evstereo predict")
    with pytest.raises(OutputFolderError, match="appeared while the results were written"):
        with output as staging:
            (staging / "disparity").mkdir()
            for number in range(5):
                (staging / "disparity" / f"{number:06d}.png").write_bytes(b"new")
            (staging / "disparity" / "README").write_text("new")  # not under a name of the command's
            (staging / "timestamps.csv").write_text("new")
            os.mkfifo(out / "disparity" / "README")  # planted while the results were computed
    state = folder_state(out)
    fifo = out / "disparity" / "README"
    assert {p: v for p, v in state.items() if p != fifo} == before
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == []
    assert (out / "disparity" / "000001.png").read_bytes() == b"old 1"


def test_a_link_planted_under_a_frames_name_during_the_work_is_refused_and_nothing_replaced(tmp_path):
    out = tmp_path / "out"
    _earlier_results(out)
    before = folder_state(out)
    with pytest.raises(OutputFolderError, match="writes a regular file here, but it is a symbolic link"):
        with OutputFolder(out, OWNED, True, "evstereo predict") as staging:
            (staging / "disparity").mkdir()
            (staging / "disparity" / "000004.png").write_bytes(b"new")
            (out / "disparity" / "000004.png").symlink_to(tmp_path / "elsewhere.png")
    link = out / "disparity" / "000004.png"
    assert {p: v for p, v in folder_state(out).items() if p != link} == before


def test_force_never_deletes_through_a_link_and_an_interrupted_run_changes_nothing(tmp_path):
    users = tmp_path / "users_pngs"
    users.mkdir()
    for number in range(8):
        (users / f"{number:06d}.png").write_bytes(b"mine")
    out = tmp_path / "out"
    out.mkdir()
    (out / "disparity").symlink_to(users, target_is_directory=True)
    with pytest.raises(OutputFolderError, match="symbolic link"):
        OutputFolder(out, OWNED, True, "evstereo predict")
    assert len(list(users.iterdir())) == 8
    fresh = tmp_path / "fresh"
    with pytest.raises(KeyboardInterrupt), OutputFolder(fresh, OWNED, False, "evstereo predict") as staging:
        (staging / "timestamps.csv").write_text("half")
        raise KeyboardInterrupt
    assert not fresh.exists()  # a failed first run leaves no folder behind


def test_two_writers_of_one_output_folder_are_kept_apart_by_a_real_lock(tmp_path):
    out = tmp_path / "out"
    code = (
        "import sys, time\n"
        "from evstereo.output_folder import OutputFolder\n"
        "OutputFolder(sys.argv[1], ('timestamps.csv',), False, 'evstereo predict').__enter__()\n"
        "print('writing', flush=True)\n"
        "time.sleep(600)\n"
    )
    writer = subprocess.Popen([sys.executable, "-c", code, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert writer.stdout.readline().strip() == "writing"
        with pytest.raises(OSError, match="in use by another evstereo predict"):
            with OutputFolder(out, ("timestamps.csv",), False, "evstereo predict"):
                pass
    finally:
        writer.kill()
        writer.wait()
    with OutputFolder(out, ("timestamps.csv",), False, "evstereo predict") as staging:
        (staging / "timestamps.csv").write_text("done")  # the killed writer's lock went with it
    assert sorted(p.name for p in out.iterdir()) == ["timestamps.csv"]


def test_a_flipped_bit_in_the_shipped_weights_is_refused(tmp_path):
    shipped = shipped_path("small-synthetic")
    assert verify_shipped("small-synthetic", shipped) == shipped
    damaged = tmp_path / "small-synthetic.pt"
    data = bytearray(shipped.read_bytes())
    data[len(data) // 2] ^= 0x10
    damaged.write_bytes(bytes(data))
    with pytest.raises(DamagedWeightsError, match="damaged or were replaced"):
        verify_shipped("small-synthetic", damaged)


@pytest.mark.slow
def test_an_installed_package_with_damaged_weights_fails_in_one_line(tmp_path):
    site = tmp_path / "site"
    package = Path(shutil.copytree(REPO_ROOT / "src" / "evstereo", site / "evstereo"))
    weights = package / "models" / "weights" / "small-synthetic.pt"
    data = bytearray(weights.read_bytes())
    data[len(data) // 3] ^= 0x01
    weights.write_bytes(bytes(data))
    code = "import sys\nfrom evstereo.cli import main\nsys.exit(main(sys.argv[1:]))\n"
    env = {**os.environ, "PYTHONPATH": str(site)}
    result = subprocess.run(
        [sys.executable, "-c", code, "export", "small-synthetic", "--weights", str(tmp_path / "w.pt")],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "the shipped weights 'small-synthetic' are damaged or were replaced" in result.stderr
    assert not (tmp_path / "w.pt").exists()


def test_one_damaged_ms_to_idx_bucket_is_refused_when_used(tmp_path):
    events = random_events(20_000, 48, 64, seed=4, duration_us=200_000).shifted(10_000)
    path = write_dsec_events(tmp_path / "events.h5", events)
    with DsecEventReader(path, 48, 64) as reader:
        first = reader.t_offset
        clean = reader.read_window(first + 100_000, first + 100_700)
    assert clean.equals(events.time_window(first + 100_000, first + 100_700))
    with h5py.File(path, "r+") as f:
        f["ms_to_idx"][100] += 1  # one event of millisecond 99 now counted in bucket 100... wrongly
    with DsecEventReader(path, 48, 64) as reader:
        with pytest.raises(EventFileError, match=r"ms_to_idx\[100\] = \d+ does not point at the first event"):
            reader.read_window(first + 100_000, first + 100_700)
        assert len(reader.read_window(first + 50_000, first + 50_500))  # other buckets still read


def test_a_stalled_camera_makes_the_buffer_refuse_or_drop_at_its_bound():
    packet = random_events(400, 48, 64, seed=6)
    buffer = CameraBuffer("left camera", 48, 64, max_events=1000)
    for number in range(2):
        buffer.check_room(packet.shifted(number * 50_000), "left camera, packet")
        buffer.append(packet.shifted(number * 50_000))
    with pytest.raises(EventsError, match="would buffer 1,200 events, over its bound of 1,000"):
        buffer.check_room(packet.shifted(100_000), "left camera, packet 2")
    assert len(buffer) == 800 and buffer.packets == 2  # left as it was
    dropping = CameraBuffer("left camera", 48, 64, max_events=1000, on_overflow="drop")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for number in range(5):
            dropping.append(packet.shifted(number * 50_000))
    assert len(dropping) == 1000 and dropping.dropped_for_bound == 1000
    assert int(dropping.events().t[-1]) == int(packet.t[-1]) + 200_000
    assert len([w for w in caught if "dropping the oldest" in str(w.message)]) == 1
    with pytest.raises(LimitError, match="sensor_size must be two whole numbers of pixels"):
        CameraBuffer("left camera", 0, 0)


def test_memory_beyond_the_machine_is_refused_before_allocating():
    with pytest.raises(LimitError, match="needs at least .* GiB of memory"):
        check_memory(2**60, "a test")
    check_memory(1, "a test")


# -- a real full file system ---------------------------------------------------------------------
@pytest.fixture
def small_file_system(tmp_path):
    """A 256 KiB tmpfs mounted at ``tmp_path / "small"`` (needs root: skipped otherwise)."""
    mount_point = tmp_path / "small"
    mount_point.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a small tmpfs needs root and mount(8)")
    made = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mount_point)], capture_output=True
    )
    if made.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {made.stderr.decode().strip()}")
    try:
        yield mount_point
    finally:
        subprocess.run(["umount", str(mount_point)], check=True)


def test_a_full_file_system_is_one_line_for_every_writer(small_file_system, untrained_checkpoint, capsys):
    previous = small_file_system / "kept.bin"
    atomic_write_bytes(previous, b"before")
    big = np.random.default_rng(0).bytes(400_000)
    with pytest.raises(OSError, match="no space left on device; the previous file, if any, is unchanged"):
        atomic_write_bytes(previous, big)
    assert previous.read_bytes() == b"before"
    out = small_file_system / "w.pt"
    assert main(["export", str(untrained_checkpoint), "--weights", str(out)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and f"{out}: no space left on device" in err, err
    assert not out.exists() and sorted(p.name for p in small_file_system.iterdir()) == ["kept.bin"]


def test_predict_into_a_full_file_system_fails_in_one_line(
    small_file_system, untrained_checkpoint, tiny_tree, capsys
):
    filler = small_file_system / "filler.bin"
    filler.write_bytes(b"\0" * (240 * 1024))
    folder = tiny_tree / "test" / "synth_planes_test_00" / "events"
    out = small_file_system / "pred"
    argv = [
        "predict",
        str(untrained_checkpoint),
        str(folder / "left" / "events.h5"),
        str(folder / "right" / "events.h5"),
    ]
    assert main([*argv, "--out", str(out), "--rate", "40"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and "no space left on device" in err, err
    assert not out.exists()


def test_a_weights_only_file_as_last_pt_is_refused_on_resume(
    untrained_checkpoint, tiny_tree, tmp_path, capsys
):
    run = tmp_path / "run"
    assert (
        main(
            [
                "train",
                TINY,
                "--set",
                f"data.root={tiny_tree}",
                "--set",
                "train.max_steps=1",
                "--out",
                str(run),
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert main(["export", str(run / "checkpoints" / "last.pt"), "--weights", str(tmp_path / "w.pt")]) == 0
    shutil.copyfile(tmp_path / "w.pt", run / "checkpoints" / "last.pt")
    assert main(["train", "--resume", str(run)]) == 2
    err = capsys.readouterr().err
    assert "holds no training state to resume from" in err and "Traceback" not in err, err

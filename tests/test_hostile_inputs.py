"""A table of bad inputs, walked through every ``evstereo`` command in this process.

For every case: a non-zero exit, exactly one error line that names the file, field or value, no
Python traceback, and no new or changed file anywhere (the case's output folder, the shared bad
inputs, the data set). The cases run the real entry point, ``evstereo.cli.main(argv)``, on real
files: empty, random, truncated and unsorted event files, a checkpoint that would run code, a run
folder locked by another process.
"""

from __future__ import annotations

import os
import pickle
import re
import shutil
import stat
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
import yaml

from conftest import REPO_ROOT, folder_state, random_events, swap_neighbours_in_one_millisecond
from evstereo.calibration import StereoCalibration
from evstereo.cli import main
from evstereo.config import save_yaml
from evstereo.data.cache import cache_key
from evstereo.data.config import load_data_config
from evstereo.data.source import SameFileWarning
from evstereo.disparity_io import write_disparity_png
from evstereo.events import identity_rectify_map, rectify_map_from_calibration, write_npz, write_rectify_map
from evstereo.events.dsec_h5 import INDEX_SAMPLES
from evstereo.experiment.config import load_experiment
from evstereo.training.trainer import resolve
from evstereo.viz import write_rgb_png
from test_prophesee import encode_evt2

TINY = str(REPO_ROOT / "configs" / "tiny.yaml")
NO_CUDA = pytest.mark.skipif(torch.cuda.is_available(), reason="asks for CUDA where there is none")
AS_ROOT = pytest.mark.skipif(os.geteuid() != 0, reason="making a device node (mknod) needs root")
#: What a progress bar (tqdm) or a command's progress note leaves on stderr.
PROGRESS_LINE = re.compile(r"^(\w[\w ]*: *\d+%\||predicting \d+ frames? over )")
#: The millisecond bucket of ms_to_idx that the damaged-bucket file gets wrong.
BAD_BUCKET_MS = 37


class _CreatesAFileWhenUnpickled:
    def __init__(self, path: Path):
        self.path = path

    def __reduce__(self):
        return open, (str(self.path), "w")


class _RunsAShellCommandWhenUnpickled:
    def __init__(self, path: Path):
        self.path = path

    def __reduce__(self):
        return os.system, (f"touch {self.path}",)


@dataclass(frozen=True)
class Inputs:
    """The bad inputs of the table (shared, never changed) and the good ones they are mixed with."""

    bad: Path
    tree: Path
    checkpoint: Path
    locked_run: Path
    holder_pid: int
    busy_out: Path

    def __getattr__(self, name: str) -> str:
        return str(self.bad / name.replace("__", "."))

    @property
    def left(self) -> str:
        return str(self.tree / "test" / "synth_planes_test_00" / "events" / "left" / "events.h5")

    @property
    def right(self) -> str:
        return str(self.tree / "test" / "synth_planes_test_00" / "events" / "right" / "events.h5")


def _write_bad_files(bad: Path, tree: Path, checkpoint: Path) -> None:
    source = tree / "test" / "synth_planes_test_00" / "events" / "left" / "events.h5"
    # The bad DSEC files lie together, given with a good camera of the tree: one map beside them all.
    write_rectify_map(bad / "rectify_map.h5", identity_rectify_map(48, 64))
    (bad / "empty.npz").write_bytes(b"")
    (bad / "empty.raw").write_bytes(b"")
    (bad / "random.npz").write_bytes(np.random.default_rng(0).bytes(4096))
    (bad / "random.h5").write_bytes(np.random.default_rng(1).bytes(4096))
    (bad / "random.pt").write_bytes(np.random.default_rng(2).bytes(4096))
    (bad / "notes.txt").write_text("not events")
    (bad / "a_file").write_text("a file where a folder is needed")
    (bad / "truncated.raw").write_bytes(b"% evt 2.0\n% end\n" + bytes(6))
    (bad / "unknown_word.raw").write_bytes(b"% evt 2.0\n% end\n" + np.array([0x5 << 28], "<u4").tobytes())
    events = random_events(200, 48, 64)
    np.savez(bad / "missing_p.npz", x=events.x, y=events.y, t=events.t, height=48, width=64)
    np.savez(bad / "unsorted.npz", x=events.x, y=events.y, t=events.t[::-1], p=events.p, height=48, width=64)
    write_npz(bad / "small.npz", random_events(200, 40, 64))
    write_npz(bad / "good.npz", events)
    for name in ("reversed_ms.h5", "unsorted.h5"):
        (bad / name).write_bytes(source.read_bytes())
    with h5py.File(bad / "reversed_ms.h5", "r+") as f:
        f["ms_to_idx"][...] = f["ms_to_idx"][:][::-1]
    swap_neighbours_in_one_millisecond(bad / "unsorted.h5")
    (bad / "garbage_timestamps.txt").write_text("12 thirteen 14\n")
    (bad / "no_timestamps.txt").write_text("\n")
    (bad / "bad.yaml").write_text("data: [unclosed\n")
    (bad / "no_cache.yaml").write_text(f"root: {tree}\n")
    state = torch.load(checkpoint, weights_only=True)
    state["metrics"]["payload"] = _CreatesAFileWhenUnpickled(bad / "created_by_evil_pt")
    torch.save(state, bad / "evil.pt")
    for value in state["model"].values():
        if value.is_floating_point():
            value.fill_(float("nan"))
    del state["metrics"]["payload"]
    torch.save(state, bad / "nan.pt")
    used = bad / "used"
    used.mkdir()
    (used / "notes.txt").write_text("the user's")
    old_run = bad / "old_run"
    (old_run / "checkpoints").mkdir(parents=True)
    (old_run / "checkpoints" / "last.pt").write_bytes(checkpoint.read_bytes())
    _write_second_round_files(bad, tree, checkpoint, source)
    _write_third_round_files(bad, tree, checkpoint, source)


def _write_second_round_files(bad: Path, tree: Path, checkpoint: Path, source: Path) -> None:
    """The bad inputs of the second hostile-input round (issue 24): links, FIFOs, devices, damaged
    indexes and time, impossible calibrations and rectify maps, huge sizes, planted pickles."""
    # Output folders whose layout is unsafe to write into, beside files of the user's.
    users_pngs = bad / "users_pngs"
    users_pngs.mkdir()
    for number in range(8):
        (users_pngs / f"{number:06d}.png").write_bytes(b"the user's picture")
    linked_out = bad / "linked_out"
    linked_out.mkdir()
    (linked_out / "disparity").symlink_to(users_pngs, target_is_directory=True)
    old_pred = bad / "old_pred"
    (old_pred / "disparity").mkdir(parents=True)
    (old_pred / "disparity" / "000000.png").write_bytes(b"an earlier result")
    (old_pred / "timestamps.csv").write_text("# index, timestamp_us\n0, 1\n")
    (old_pred / "color").write_text("a file where predict writes a folder")
    fifo_out = bad / "fifo_out"
    fifo_out.mkdir()
    os.mkfifo(fifo_out / "timestamps.csv")
    eval_linked = bad / "eval_linked"
    eval_linked.mkdir()
    (eval_linked / "figures").symlink_to(users_pngs, target_is_directory=True)
    # Paths that are not regular files.
    os.mkfifo(bad / "fifo.h5")
    os.mkfifo(bad / "fifo.pt")
    os.mkfifo(bad / "fifo.zip")
    (bad / "folder.h5").mkdir()
    (bad / "null.h5").symlink_to("/dev/null")
    (bad / "victim.txt").write_text("must survive")
    (bad / "link.pt").symlink_to(bad / "victim.txt")
    if os.geteuid() == 0:
        os.mknod(bad / "device.pt", stat.S_IFCHR | 0o666, os.makedev(1, 3))
    linked_lock = bad / "linked_lock_run"
    linked_lock.mkdir()
    (linked_lock / ".lock").symlink_to("../victim.txt")
    # A DSEC file with one wrong ms_to_idx bucket (not among those checked at open).
    damaged = bad / "bad_bucket.h5"
    damaged.write_bytes(source.read_bytes())
    with h5py.File(damaged, "r+") as f:
        buckets = len(f["ms_to_idx"])
        sampled = set(np.linspace(0, buckets - 1, INDEX_SAMPLES).astype(np.int64).tolist())
        assert BAD_BUCKET_MS not in sampled and BAD_BUCKET_MS < buckets - 1
        f["ms_to_idx"][BAD_BUCKET_MS] += 1
        t_offset = int(f["t_offset"][()])
    (bad / "bad_bucket_time.txt").write_text(f"{t_offset + 1000 * BAD_BUCKET_MS + 500}\n")
    # Prophesee pairs: one whose time jumps ahead at one EV_TIME_HIGH word, one clean.
    events = random_events(4000, 48, 64, seed=5, duration_us=100_000)
    clean = encode_evt2(events, b"% evt 2.0\n% geometry 64x48\n% end\n")
    (bad / "clean.raw").write_bytes(clean)
    header = len(b"% evt 2.0\n% geometry 64x48\n% end\n")
    words = np.frombuffer(clean[header:], "<u4").copy()
    time_high = np.flatnonzero(words >> 28 == 0x8)
    words[time_high[len(time_high) // 2]] = (0x8 << 28) | 0x0FFFFFFF
    (bad / "time_jump.raw").write_bytes(clean[:header] + words.tobytes())
    # An .npz whose header claims 2**40 elements, and one whose sensor is 10**6 pixels high.
    _write_npz_claiming(bad / "huge_header.npz", bad / "good.npz", "x", (2**40,))
    np.savez(bad / "huge_height.npz", x=events.x, y=events.y, t=events.t, p=events.p, height=10**6, width=64)
    # Calibrations: a real one of the tree, then with impossible numbers.
    calibration = tree / "test" / "synth_planes_test_00" / "calibration" / "cam_to_cam.yaml"
    data = yaml.safe_load(calibration.read_text())
    for name, change in {
        "zero_focal": lambda d: d["intrinsics"]["camRect0"].update(camera_matrix=[0.0, 0.0, 32.0, 24.0]),
        "nan_focal": lambda d: d["intrinsics"]["cam0"].update(camera_matrix=[float("nan"), 50.0, 32.0, 24.0]),
        "text_matrix": lambda d: d["intrinsics"]["cam3"].update(camera_matrix=["fifty", 50.0, 32.0, 24.0]),
        "negative_baseline": lambda d: d["disparity_to_depth"]["cams_03"][3].__setitem__(2, -1.0),
    }.items():
        changed = yaml.safe_load(calibration.read_text())
        change(changed)
        (bad / f"{name}.yaml").write_text(yaml.safe_dump(changed))
    assert data  # the tree's own file parses
    (bad / "binary.yaml").write_bytes(np.random.default_rng(3).bytes(512))
    (bad / "deep.yaml").write_text("a: " + "[" * 100_000 + "]" * 100_000 + "\n")
    # Rectify maps: NaN, scaled by 1e6, and one of a quarter of the sensor's pixels.
    identity = identity_rectify_map(48, 64)
    write_rectify_map(bad / "nan_map.h5", np.full_like(identity, np.nan))
    write_rectify_map(bad / "scaled_map.h5", identity * np.float32(1e6))
    write_rectify_map(bad / "small_map.h5", identity_rectify_map(24, 32))
    # Checkpoints that are not torch checkpoints, or would run a shell command.
    (bad / "plain_pickle.pt").write_bytes(pickle.dumps({"model": {}, "config": {}}))
    state = torch.load(checkpoint, weights_only=True)
    state["metrics"]["payload"] = _RunsAShellCommandWhenUnpickled(bad / "created_by_system_pt")
    torch.save(state, bad / "system.pt")
    # Synthetic trees with the user's files deep inside, and a link.
    for name, plant in {
        "synth_labels": lambda seq: (seq / "disparity" / "my_labels.txt").write_text("mine"),
        "synth_mywork": lambda seq: (seq / "events" / "left" / "mywork").mkdir(),
        "synth_link": lambda seq: (
            (seq / "calibration" / "cam_to_cam.yaml").unlink()
            or (seq / "calibration" / "cam_to_cam.yaml").symlink_to(bad / "victim.txt")
        ),
    }.items():
        copy = Path(shutil.copytree(tree, bad / name))
        plant(next((copy / "train").iterdir()))
    busy = bad / "busy_out"
    busy.mkdir()
    (bad / "existing.zip").write_bytes(b"an earlier submission")
    (bad / "half_header.raw").write_bytes(b"% evt 2.0\n% geometry 64x")
    (bad / "header_only.raw").write_bytes(b"% evt 2.0\n% geometry 64x48\n% end\n")
    late = np.full(len(events), 2**64 - 1, np.uint64)
    np.savez(bad / "t_max.npz", x=events.x, y=events.y, t=late, p=events.p, height=48, width=64)
    _write_linked_folders(bad, tree, users_pngs)


def _alias_bomb(levels: int, fan_out: int = 9) -> str:
    """A YAML flow list whose ``levels`` nested aliases repeat ``fan_out`` items ``fan_out ** levels`` times."""
    nodes = [f"&a0 [{', '.join(['lol'] * fan_out)}]"]
    nodes += [f"&a{level} [{', '.join([f'*a{level - 1}'] * fan_out)}]" for level in range(1, levels + 1)]
    return "[" + ", ".join(nodes) + "]"


def _write_third_round_files(bad: Path, tree: Path, checkpoint: Path, source: Path) -> None:
    """The bad inputs of the third hostile-input round (issue 33): YAML aliases, declared sizes
    beyond the bounds, non-regular files as every path argument, calibrations of another size."""
    (bad / "alias_bomb.yaml").write_text(f"name: {_alias_bomb(5)}\n")
    state = torch.load(checkpoint, weights_only=True)
    state["config"]["model"]["fpn_channels"] = 1_000_000
    torch.save(state, bad / "huge_width.pt")
    # Declared sizes beyond the bounds: a .raw header, a rectify map of a few KB.
    events = random_events(4000, 48, 64, seed=5, duration_us=100_000)
    for name, header in {
        "huge_geometry": b"% evt 2.0\n% geometry 100000x100000\n% end\n",
        "text_geometry": b"% evt 2.0\n% format EVT2;height=abc;width=64\n% end\n",
        "negative_geometry": b"% evt 2.0\n% geometry -64x48\n% end\n",
    }.items():
        (bad / f"{name}.raw").write_bytes(encode_evt2(events, header))
    with h5py.File(bad / "huge_map.h5", "w") as f:
        f.create_dataset("rectify_map", shape=(32768, 32768, 2), dtype="f4", chunks=(64, 64, 2))
    with h5py.File(bad / "group_map.h5", "w") as f:
        f.create_group("rectify_map")
    with h5py.File(bad / "no_map_inside.h5", "w") as f:
        f.create_dataset("map", data=identity_rectify_map(48, 64))
    # A DSEC recording with a map beside one camera only, and one whose map is a FIFO.
    events = tree / "test" / "synth_planes_test_00" / "events"
    for folder, beside in (("one_map", None), ("fifo_map", "fifo")):
        for camera in ("left", "right"):
            (bad / folder / camera).mkdir(parents=True)
            shutil.copy(events / camera / "events.h5", bad / folder / camera / "events.h5")
        shutil.copy(events / "left" / "rectify_map.h5", bad / folder / "left" / "rectify_map.h5")
        if beside == "fifo":
            os.mkfifo(bad / folder / "right" / "rectify_map.h5")
    # A data tree whose ground truth holds a FIFO where a PNG should be: it would block the reader.
    shutil.copytree(tree, bad / "fifo_tree")
    fifo_png = bad / "fifo_tree" / "test" / "synth_planes_test_00" / "disparity" / "event" / "000002.png"
    fifo_png.unlink()
    os.mkfifo(fifo_png)
    (bad / "negative_x.h5").write_bytes((events / "left" / "events.h5").read_bytes())
    with h5py.File(bad / "negative_x.h5", "r+") as f:
        x = f["events/x"][:].astype(np.int16)
        x[3] = -3
        del f["events/x"]
        f["events/x"] = x
    # Paths to read that are FIFOs, devices or folders: every path argument is checked first.
    os.mkfifo(bad / "fifo.txt")
    os.mkfifo(bad / "fifo.onnx")
    os.mkfifo(bad / "fifo.npy")
    os.mkfifo(bad / "fifo.yaml")
    (bad / "zero.txt").symlink_to("/dev/zero")
    (bad / "folder.yaml").mkdir()
    # Calibrations of other image sizes than the recording's (whose maps are its own).
    calibration = tree / "test" / "synth_planes_test_00" / "calibration" / "cam_to_cam.yaml"
    for name, resolution in (("vga_calibration", [640, 480]), ("huge_calibration", [8192, 8192])):
        changed = yaml.safe_load(calibration.read_text())
        for camera in ("cam0", "cam3", "camRect0", "camRect3"):
            changed["intrinsics"][camera]["resolution"] = resolution
        (bad / f"{name}.yaml").write_text(yaml.safe_dump(changed))
    # DSEC files whose layout holds the wrong kind of thing.
    for name in ("nan_t_offset.h5", "p_is_a_group.h5", "float_x.h5", "polarity_7.h5"):
        (bad / name).write_bytes(source.read_bytes())
    with h5py.File(bad / "nan_t_offset.h5", "r+") as f:
        del f["t_offset"]
        f["t_offset"] = np.float64("nan")
    with h5py.File(bad / "p_is_a_group.h5", "r+") as f:
        del f["events/p"]
        f.create_group("events/p")
    with h5py.File(bad / "polarity_7.h5", "r+") as f:
        f["events/p"][5] = 7
    with h5py.File(bad / "float_x.h5", "r+") as f:
        x = f["events/x"][:]
        del f["events/x"]
        f["events/x"] = x.astype(np.float32)
    with open(bad / "huge_timestamps.txt", "wb") as f:  # sparse: 65 MiB that take no disk
        f.truncate(65 * 2**20)
    flat = random_events(200, 48, 64)
    np.savez(
        bad / "x_2d.npz", x=np.stack([flat.x, flat.x], 1), y=flat.y, t=flat.t, p=flat.p, height=48, width=64
    )
    (bad / "shared_inductor_cache").mkdir()
    (bad / "shared_inductor_cache").chmod(0o777)
    _write_doubtful_files(bad, tree)


def _write_doubtful_files(bad: Path, tree: Path) -> None:
    """Inputs a careless user gives: a key given twice, an empty config, calibrations of a lens
    model the rectification does not implement or with coefficients no lens has."""
    # Output folders for predict --force: a link planted under a frame's name, a user's files
    # under frames' names (a note, a picture of another kind, a frame of another size).
    planted = bad / "planted_link_out" / "disparity"
    planted.mkdir(parents=True)
    (planted / "000000.png").symlink_to(bad / "victim.txt")
    for folder in ("users_note_out", "users_picture_out", "odd_size_out"):
        (bad / folder / "disparity").mkdir(parents=True)
        (bad / folder / "timestamps.csv").write_text("# index, timestamp_us\n0, 1\n")
        for number in range(2):
            write_disparity_png(bad / folder / "disparity" / f"{number:06d}.png", np.zeros((48, 64)))
    (bad / "users_note_out" / "disparity" / "000005.png").write_text("notes")
    (bad / "users_picture_out" / "color").mkdir()
    write_rgb_png(bad / "users_picture_out" / "color" / "000000.png", np.zeros((48, 64, 3), np.uint8))
    write_disparity_png(bad / "users_picture_out" / "color" / "000001.png", np.zeros((48, 64)))
    write_disparity_png(bad / "odd_size_out" / "disparity" / "000002.png", np.zeros((10, 12)))
    write_npz(bad / "good_right.npz", random_events(4000, 48, 64, seed=9))
    for name, seed in (("short_left", 7), ("short_right", 8)):  # 96 ms, shorter than a 10 Hz period
        events = random_events(4000, 48, 64, seed=seed, duration_us=96_000)
        (bad / f"{name}.raw").write_bytes(encode_evt2(events, b"% evt 2.0\n% geometry 64x48\n% end\n"))
    (bad / "twice.yaml").write_text("optim:\n  lr: 1.0e-3\ntrain:\n  epochs: 2\noptim:\n  lr: 1.0e-4\n")
    (bad / "empty.yaml").write_text("# my settings, to fill in\n\n")
    calibration = tree / "test" / "synth_planes_test_00" / "calibration" / "cam_to_cam.yaml"
    for name, key, value in (
        ("fisheye_calibration", "distortion_model", "equidistant"),
        ("absurd_k1_calibration", "distortion_coeffs", [1e30, 0.0, 0.0, 0.0]),
        ("three_coefficient_calibration", "distortion_coeffs", [0.1, 0.0, 0.0]),
    ):
        changed = yaml.safe_load(calibration.read_text())
        changed["intrinsics"]["cam3"][key] = value
        (bad / f"{name}.yaml").write_text(yaml.safe_dump(changed))
    # A rig whose left camera sits 3 rows off, with the two maps its calibration gives.
    shifted = yaml.safe_load(calibration.read_text())
    shifted["intrinsics"]["cam0"]["camera_matrix"][3] += 3.0
    (bad / "shifted_calibration.yaml").write_text(yaml.safe_dump(shifted))
    rig = StereoCalibration.from_dsec_yaml(bad / "shifted_calibration.yaml")
    write_rectify_map(bad / "shifted_left_map.h5", rectify_map_from_calibration(rig.left))
    write_rectify_map(bad / "shifted_right_map.h5", rectify_map_from_calibration(rig.right))
    events = tree / "test" / "synth_planes_test_00" / "events"
    for camera, other in (("left", "right"), ("right", "left")):
        (bad / "swapped_maps" / camera).mkdir(parents=True)
        shutil.copy(events / camera / "events.h5", bad / "swapped_maps" / camera / "events.h5")
        shutil.copy(bad / f"shifted_{other}_map.h5", bad / "swapped_maps" / camera / "rectify_map.h5")


def _write_linked_folders(bad: Path, tree: Path, users_pngs: Path) -> None:
    """Run folders and caches with a link where the command writes a folder or a file."""
    for run, folder in (("ckpt_linked_run", "checkpoints"), ("tb_linked_run", "tensorboard")):
        (bad / run).mkdir()
        (bad / run / folder).symlink_to(users_pngs, target_is_directory=True)
    key = cache_key(load_data_config(bad / "no_cache.yaml").representation)
    sequence = sorted((tree / "train").iterdir())[0].name
    for cache, linked in (("key_linked_cache", key), ("seq_linked_cache", f"{key}/train/{sequence}")):
        (bad / cache / linked).parent.mkdir(parents=True, exist_ok=True)
        (bad / cache / linked).symlink_to(users_pngs, target_is_directory=True)
    frames = bad / "frame_linked_cache" / key / "train" / sequence
    frames.mkdir(parents=True)
    (frames / "000002.npz").symlink_to(bad / "victim.txt")
    (bad / "demo_linked").mkdir()
    (bad / "demo_linked" / "figures").symlink_to(users_pngs, target_is_directory=True)


def _write_npz_claiming(path: Path, source: Path, array: str, shape: tuple) -> None:
    """A copy of the ``.npz`` ``source`` whose ``array`` header claims ``shape`` (its data unchanged)."""
    import io
    import zipfile

    with zipfile.ZipFile(source) as original, zipfile.ZipFile(path, "w") as forged:
        for info in original.infolist():
            data = original.read(info)
            if info.filename == f"{array}.npy":
                member = io.BytesIO(data)
                np.lib.format.read_magic(member)
                _, _, dtype = np.lib.format.read_array_header_1_0(member)
                header = io.BytesIO()
                np.lib.format.write_array_header_1_0(
                    header,
                    {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False, "shape": shape},
                )
                data = header.getvalue() + data[member.tell() :]
            forged.writestr(info.filename, data)


@pytest.fixture(scope="module")
def inputs(tiny_tree, untrained_checkpoint, tmp_path_factory):
    bad = tmp_path_factory.mktemp("hostile")
    _write_bad_files(bad, tiny_tree, untrained_checkpoint)
    locked_run = bad / "locked_run"
    save_yaml(resolve(load_experiment(TINY, [f"data.root={tiny_tree}"])), locked_run / "config.yaml")
    holder_code = (
        "import sys, time\n"
        "from evstereo.locking import FolderLock\n"
        "FolderLock(sys.argv[1], 'another evstereo train').acquire()\n"
        "print('locked', flush=True)\n"
        "time.sleep(600)\n"
    )
    holder = subprocess.Popen(
        [sys.executable, "-c", holder_code, str(locked_run)], stdout=subprocess.PIPE, text=True
    )
    # Another evstereo predict, writing into busy_out now (it holds the output folder's lock).
    writer_code = (
        "import sys, time\n"
        "from evstereo.output_folder import OutputFolder\n"
        "OutputFolder(sys.argv[1], ('disparity/[0-9]*.png',), False, 'evstereo predict').__enter__()\n"
        "print('writing', flush=True)\n"
        "time.sleep(600)\n"
    )
    writer = subprocess.Popen(
        [sys.executable, "-c", writer_code, str(bad / "busy_out")], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        assert writer.stdout.readline().strip() == "writing"
        yield Inputs(bad, tiny_tree, untrained_checkpoint, locked_run, holder.pid, bad / "busy_out")
    finally:
        for process in (holder, writer):
            process.kill()
            process.wait()


@dataclass(frozen=True)
class Case:
    """``argv(inputs, out)`` must fail with one error line holding ``expect(inputs, out)``, with
    the environment variables ``env`` set."""

    argv: Callable[[Inputs, Path], list[str]]
    expect: Callable[[Inputs, Path], str]
    env: dict = field(default_factory=dict)


def case(id: str, argv, expect, marks=(), env=None):
    expect_fn = expect if callable(expect) else (lambda i, o, text=expect: text)
    return pytest.param(Case(argv, expect_fn, env or {}), id=id, marks=marks)


def predict(
    i: Inputs, out: Path, *extra: str, left: str | None = None, right: str | None = None
) -> list[str]:
    return [
        "predict",
        str(i.checkpoint),
        left or i.left,
        right or i.right,
        "--out",
        str(out / "pred"),
        *extra,
    ]


def train(i: Inputs, out: Path, *extra: str) -> list[str]:
    return ["train", TINY, "--set", f"data.root={i.tree}", "--out", str(out / "run"), *extra]


def evaluate(i: Inputs, out: Path, *extra: str, checkpoint: str | None = None) -> list[str]:
    return ["evaluate", checkpoint or str(i.checkpoint), "--data", str(i.tree), "--split", "test", *extra]


def submit(i: Inputs, out: Path, *extra: str, checkpoint: str | None = None) -> list[str]:
    return ["submit", checkpoint or str(i.checkpoint), "--dsec-root", str(i.tree), *extra]


def default_cache_key(i: Inputs) -> str:
    """The cache key of ``no_cache.yaml``'s representation (the defaults)."""
    return cache_key(load_data_config(i.no_cache__yaml).representation)


def preprocess(i: Inputs, cache: str) -> list[str]:
    return ["preprocess", i.no_cache__yaml, "--set", f"cache_dir={i.bad / cache}", "--splits", "train", "--workers", "0", "--no-progress"]  # fmt: skip


def synth(i: Inputs, out: Path, *extra: str) -> list[str]:
    return ["synth", "--preset", "tiny", "--quiet", "--workers", "1", *extra]


CASES = [
    # info: damaged, empty, unsorted and unknown event files
    case("info-missing", lambda i, o: ["info", str(o / "absent.h5")], lambda i, o: f"{o / 'absent.h5'}: event file not found"),
    case("info-unknown-suffix", lambda i, o: ["info", i.notes__txt], "unknown event file type '.txt'"),
    case("info-empty-npz", lambda i, o: ["info", i.empty__npz], lambda i, o: f"{i.empty__npz}: empty file (0 bytes)"),
    case("info-random-npz", lambda i, o: ["info", i.random__npz], lambda i, o: f"{i.random__npz}: not an .npz file"),
    case("info-npz-without-p", lambda i, o: ["info", i.missing_p__npz], "missing array 'p'"),
    case("info-unsorted-npz", lambda i, o: ["info", i.unsorted__npz], "timestamps are not sorted"),
    case("info-empty-raw", lambda i, o: ["info", i.empty__raw], lambda i, o: f"{i.empty__raw}: empty file (0 bytes)"),
    case("info-truncated-raw", lambda i, o: ["info", i.truncated__raw], "truncated: 2 stray bytes"),
    case("info-raw-unknown-word", lambda i, o: ["info", i.unknown_word__raw], "word of unknown type 0x5"),
    case("info-random-h5", lambda i, o: ["info", i.random__h5], lambda i, o: f"{i.random__h5}: not a readable HDF5 file"),
    case("info-reversed-ms-to-idx", lambda i, o: ["info", i.reversed_ms__h5], lambda i, o: f"{i.reversed_ms__h5}: ms_to_idx decreases"),
    case("info-unsorted-h5", lambda i, o: ["info", i.unsorted__h5], lambda i, o: f"{i.unsorted__h5}: timestamps are not sorted"),
    # synth: presets, parameters, output folders
    case("synth-unknown-preset", lambda i, o: ["synth", "--preset", "huge", "--out", str(o / "d")], "'huge'"),
    case("synth-negative-count", lambda i, o: synth(i, o, "--set", "dataset.num_train_sequences=-1", "--out", str(o / "d")), "dataset.num_train_sequences"),
    case("synth-unknown-key", lambda i, o: synth(i, o, "--set", "bogus.key=1", "--out", str(o / "d")), "unknown config key 'bogus"),
    case("synth-nan-parameter", lambda i, o: synth(i, o, "--set", "appearance.optical_blur_sigma_px=.nan", "--out", str(o / "d")), "appearance.optical_blur_sigma_px: must be a finite number"),
    case("synth-out-is-a-file", lambda i, o: synth(i, o, "--out", i.a_file), "exists and is not a folder"),
    case("synth-out-not-empty", lambda i, o: synth(i, o, "--out", str(i.bad / "used")), "is not empty; use --force"),
    case("synth-force-on-user-files", lambda i, o: synth(i, o, "--force", "--out", str(i.bad / "used")), "not a synthetic data set"),
    case("synth-zero-workers", lambda i, o: ["synth", "--preset", "tiny", "--workers", "0", "--out", str(o / "d")], "workers must be a positive integer, got 0"),
    case("synth-negative-seed", lambda i, o: synth(i, o, "--seed", "-1", "--out", str(o / "d")), "seed must be a non-negative integer, got -1"),
    # plan: GPU counts and memory
    case("plan-zero-gpus", lambda i, o: ["plan", TINY, "--gpus", "0"], "--gpus must be a positive integer, got 0"),
    case("plan-missing-config", lambda i, o: ["plan", str(o / "absent.yaml")], "config file not found"),
    # adapt: time budgets and output folders
    case("adapt-zero-minutes", lambda i, o: ["adapt", str(i.checkpoint), "--data", str(i.tree), "--out", str(o / "a"), "--minutes", "0"], "--minutes must be a number of minutes in (0,"),
    case("adapt-missing-checkpoint", lambda i, o: ["adapt", str(o / "absent.pt"), "--data", str(i.tree), "--out", str(o / "a")], "checkpoint not found"),
    # preprocess: configs and workers
    case("preprocess-missing-config", lambda i, o: ["preprocess", str(o / "absent.yaml")], "config file not found"),
    case("preprocess-invalid-yaml", lambda i, o: ["preprocess", i.bad__yaml], lambda i, o: f"{i.bad__yaml}: not valid YAML"),
    case("preprocess-no-cache-dir", lambda i, o: ["preprocess", i.no_cache__yaml], "data.cache_dir is not set"),
    case("preprocess-negative-workers", lambda i, o: ["preprocess", i.no_cache__yaml, "--set", f"cache_dir={o / 'c'}", "--workers", "-1"], "workers must be >= 0"),
    case("preprocess-infinite-tau", lambda i, o: ["preprocess", i.no_cache__yaml, "--set", "representation.tau_us=.inf"], "representation.tau_us: must be a finite number"),
    # train: configs, devices, run folders
    case("train-missing-config", lambda i, o: ["train", str(o / "absent.yaml")], "config file not found"),
    case("train-infinite-lr", lambda i, o: train(i, o, "--set", "optim.lr=.inf"), "optim.lr: must be a finite number, got inf"),
    case("train-nan-lr", lambda i, o: train(i, o, "--set", "optim.lr=.nan"), "optim.lr: must be a finite number, got nan"),
    case("train-cuda-on-cpu", lambda i, o: train(i, o, "--set", "train.device=cuda"), "device 'cuda' asked for, but CUDA is not available", marks=NO_CUDA),
    case("train-unknown-device", lambda i, o: train(i, o, "--set", "train.device=tpu"), "unknown device 'tpu'"),
    case("train-missing-data", lambda i, o: ["train", TINY, "--set", f"data.root={o / 'absent'}", "--out", str(o / "run")], lambda i, o: f"{o / 'absent' / 'train'}: folder not found"),
    case("train-resume-nothing", lambda i, o: ["train", "--resume", str(o / "absent")], "no run to resume"),
    case("train-into-a-run", lambda i, o: ["train", TINY, "--set", f"data.root={i.tree}", "--out", str(i.bad / "old_run")], "already holds a run: resume it with"),
    case("train-resume-a-locked-run", lambda i, o: ["train", "--resume", str(i.locked_run)], lambda i, o: f"{i.locked_run} is in use by another evstereo train (PID {i.holder_pid})"),
    case("train-set-without-config", lambda i, o: ["train", "--resume", str(i.locked_run), "--set", "optim.lr=1"], "--set needs the CONFIG"),
    case("train-nothing-to-do", lambda i, o: ["train"], "give a CONFIG for a new run or --resume RUN_DIR"),
    case("train-extend-a-new-run", lambda i, o: ["train", TINY, "--set", f"data.root={i.tree}", "--out", str(o / "run"), "--extend-to", "9"], "extending a run's schedule needs --resume RUN_DIR"),
    # evaluate: checkpoints, output folders, devices, counts
    case("evaluate-missing-checkpoint", lambda i, o: evaluate(i, o, checkpoint=str(o / "absent.pt")), "checkpoint not found"),
    case("evaluate-code-in-checkpoint", lambda i, o: evaluate(i, o, "--out", str(o / "e"), checkpoint=i.evil__pt), lambda i, o: f"{i.evil__pt}: refused: it holds the Python object 'io.open'"),
    case("evaluate-random-checkpoint", lambda i, o: evaluate(i, o, checkpoint=i.random__pt), lambda i, o: f"{i.random__pt}: not a torch checkpoint"),
    case("evaluate-out-under-a-file", lambda i, o: evaluate(i, o, "--out", str(Path(i.a_file) / "e")), lambda i, o: f"{i.a_file}: cannot write"),
    case("evaluate-missing-cache-dir", lambda i, o: evaluate(i, o, "--cache-dir", str(o / "nonexistent")), lambda i, o: f"--cache-dir {o / 'nonexistent'}: no such folder"),
    case("evaluate-out-not-empty", lambda i, o: evaluate(i, o, "--out", str(i.bad / "used")), "is not empty: choose another, or use --force"),
    case("evaluate-cuda-on-cpu", lambda i, o: evaluate(i, o, "--device", "cuda"), "CUDA is not available", marks=NO_CUDA),
    case("evaluate-unknown-device", lambda i, o: evaluate(i, o, "--device", "banana"), "unknown device 'banana'"),
    case("evaluate-unknown-split", lambda i, o: ["evaluate", str(i.checkpoint), "--data", str(i.tree), "--split", "validation"], "unknown split 'validation'"),
    case("evaluate-negative-figures", lambda i, o: evaluate(i, o, "--figures", "-1", "--out", str(o / "e")), "figures must be >= 0, got -1"),
    case("evaluate-zero-batch", lambda i, o: evaluate(i, o, "--batch-size", "0"), "batch-size must be >= 1, got 0"),
    case("evaluate-missing-data", lambda i, o: ["evaluate", str(i.checkpoint), "--data", str(o / "absent"), "--split", "test"], "folder not found"),
    # predict: rates, sizes, windows, timestamps, files, output folders, a NaN model
    case("predict-infinite-rate", lambda i, o: predict(i, o, "--rate", "inf"), "--rate must be a positive, finite number of frames per second, got inf"),
    case("predict-zero-rate", lambda i, o: predict(i, o, "--rate", "0"), "got 0.0"),
    case("predict-nan-rate", lambda i, o: predict(i, o, "--rate", "nan"), "got nan"),
    case("predict-text-rate", lambda i, o: predict(i, o, "--rate", "fast"), "invalid float value: 'fast'"),
    case("predict-zero-sensor", lambda i, o: predict(i, o, "--sensor-size", "0", "0"), "sensor_size (--sensor-size) must be two positive numbers (height width), got 0 0"),
    case("predict-zero-events", lambda i, o: predict(i, o, "--num-events", "0"), "representation.num_events must be >= 1, got 0"),
    case("predict-negative-window", lambda i, o: predict(i, o, "--window", "time", "--window-us", "-5"), "representation.window_us must be >= 1, got -5"),
    case("predict-zero-frames", lambda i, o: predict(i, o, "--max-frames", "0"), "--max-frames must be >= 1, got 0"),
    case("predict-before-the-recording", lambda i, o: predict(i, o, "--timestamps", "5"), "lie outside the recording (first: 5 us)"),
    case("predict-garbage-timestamps", lambda i, o: predict(i, o, "--timestamps-file", i.garbage_timestamps__txt), lambda i, o: f"{i.garbage_timestamps__txt}: expected one integer timestamp"),
    case("predict-no-timestamps", lambda i, o: predict(i, o, "--timestamps-file", i.no_timestamps__txt), "lists no timestamps"),
    case("predict-out-not-empty", lambda i, o: ["predict", str(i.checkpoint), i.left, i.right, "--out", str(i.bad / "used")], "is not empty: choose another, or use --force"),
    case("predict-out-is-a-file", lambda i, o: ["predict", str(i.checkpoint), i.left, i.right, "--out", i.a_file], lambda i, o: f"{i.a_file}: exists and is not a folder"),
    case("predict-mixed-kinds", lambda i, o: predict(i, o, right=i.good__npz), "left and right files are of different kinds"),
    case("predict-empty-npz", lambda i, o: predict(i, o, left=i.empty__npz, right=i.good__npz), lambda i, o: f"{i.empty__npz}: empty file"),
    case("predict-sensor-sizes-differ", lambda i, o: predict(i, o, left=i.good__npz, right=i.small__npz), "left sensor is 48x64, right is 40x64"),
    case("predict-cuda-on-cpu", lambda i, o: predict(i, o, "--device", "cuda"), "CUDA is not available", marks=NO_CUDA),
    case("predict-nan-model", lambda i, o: ["predict", i.nan__pt, i.left, i.right, "--out", str(o / "pred"), "--max-frames", "1"], "the model's disparity is NaN or infinite"),
    case("predict-follow-not-raw", lambda i, o: predict(i, o, "--follow"), "--follow reads Prophesee EVT 2.0 .raw files as they grow"),
    case("predict-follow-force", lambda i, o: predict(i, o, "--follow", "--force"), "--follow predicts at --rate into an empty --out: no --timestamps or --force"),
    case("predict-follow-zero-idle", lambda i, o: predict(i, o, "--follow", "--follow-idle", "0"), "--follow-idle must be a positive number of seconds, got 0.0"),
    case("predict-unknown-model-name", lambda i, o: ["predict", "small-real", i.left, i.right, "--out", str(o / "pred")], "checkpoint not found: small-real (not a file, nor a shipped model: small-synthetic)"),
    case("predict-unknown-precision", lambda i, o: predict(i, o, "--precision", "fp8"), "invalid choice: 'fp8'"),
    case("predict-zero-threads", lambda i, o: predict(i, o, "--threads", "0"), "--threads must be from 1 to"),
    # submit
    case("submit-not-a-zip", lambda i, o: submit(i, o, "--out", str(o / "s.tar")), "must be a .zip file"),
    case("submit-out-under-a-file", lambda i, o: submit(i, o, "--out", str(Path(i.a_file) / "s.zip")), lambda i, o: f"{i.a_file}: cannot write"),
    case("submit-missing-root", lambda i, o: ["submit", str(i.checkpoint), "--dsec-root", str(o / "absent"), "--out", str(o / "s.zip")], "folder not found"),
    case("submit-code-in-checkpoint", lambda i, o: submit(i, o, "--out", str(o / "s.zip"), checkpoint=i.evil__pt), "refused: it holds the Python object"),
    case("submit-negative-workers", lambda i, o: submit(i, o, "--out", str(o / "s.zip"), "--workers", "-1"), "workers must be >= 0, got -1"),
    # export
    case("export-code-in-checkpoint", lambda i, o: ["export", i.evil__pt, "--onnx", str(o / "m.onnx"), "--height", "48", "--width", "64"], "refused: it holds the Python object"),
    case("export-zero-height", lambda i, o: ["export", str(i.checkpoint), "--onnx", str(o / "m.onnx"), "--height", "0"], "cannot export for 0x640: height and width must be at least 1"),
    case("export-dynamic", lambda i, o: ["export", str(i.checkpoint), "--onnx", str(o / "m.onnx"), "--dynamic"], "--dynamic is not supported"),
    case("export-unknown-model-name", lambda i, o: ["export", "paper-dsec", "--weights", str(o / "w.pt")], "not a file, nor a shipped model: small-synthetic"),
    case("export-no-target", lambda i, o: ["export", str(i.checkpoint)], "one of the arguments --onnx --weights is required"),
    case("export-weights-with-a-size", lambda i, o: ["export", str(i.checkpoint), "--weights", str(o / "w.pt"), "--height", "48"], "--height, --width, --fast and --dynamic are ONNX options"),
    case("export-weights-code-in-checkpoint", lambda i, o: ["export", i.evil__pt, "--weights", str(o / "w.pt")], "refused: it holds the Python object"),
    case("evaluate-unknown-model-name", lambda i, o: evaluate(i, o, checkpoint="small"), "checkpoint not found: small (not a file, nor a shipped model"),
    # -- second round (issue 24): links, FIFOs and devices around the output; the lock file
    case("predict-force-through-a-link", lambda i, o: ["predict", str(i.checkpoint), i.left, i.right, "--out", str(i.bad / "linked_out"), "--force"], lambda i, o: f"{i.bad / 'linked_out' / 'disparity'}: evstereo predict writes a folder here, but it is a symbolic link"),
    case("predict-force-folder-is-a-file", lambda i, o: ["predict", str(i.checkpoint), i.left, i.right, "--out", str(i.bad / "old_pred"), "--force"], lambda i, o: f"{i.bad / 'old_pred' / 'color'}: evstereo predict writes a folder here, but it is something else"),
    case("predict-force-onto-a-fifo", lambda i, o: ["predict", str(i.checkpoint), i.left, i.right, "--out", str(i.bad / "fifo_out"), "--force"], lambda i, o: f"{i.bad / 'fifo_out' / 'timestamps.csv'}: evstereo predict writes a regular file here"),
    case("predict-out-in-use", lambda i, o: ["predict", str(i.checkpoint), i.left, i.right, "--out", str(i.busy_out), "--max-frames", "1"], lambda i, o: f"{i.busy_out}: output folder is in use by another evstereo predict"),
    case("evaluate-force-through-a-link", lambda i, o: evaluate(i, o, "--out", str(i.bad / "eval_linked"), "--force"), lambda i, o: f"{i.bad / 'eval_linked' / 'figures'}: evstereo evaluate writes a folder here, but it is a symbolic link"),
    case("export-weights-onto-a-fifo", lambda i, o: ["export", str(i.checkpoint), "--weights", i.fifo__pt], lambda i, o: f"{i.fifo__pt}: exists and is a FIFO, not a regular file"),
    case("export-weights-onto-a-link", lambda i, o: ["export", str(i.checkpoint), "--weights", i.link__pt], lambda i, o: f"{i.link__pt}: exists and is a symbolic link, not a regular file"),
    case("export-weights-onto-a-device", lambda i, o: ["export", str(i.checkpoint), "--weights", i.device__pt], lambda i, o: f"{i.device__pt}: exists and is a device, not a regular file", marks=AS_ROOT),
    case("export-onnx-onto-a-fifo", lambda i, o: ["export", str(i.checkpoint), "--onnx", i.fifo__pt, "--height", "48", "--width", "64"], "exists and is a FIFO, not a regular file"),
    case("export-onnx-into-a-folder", lambda i, o: ["export", str(i.checkpoint), "--onnx", str(i.bad / "used"), "--height", "48", "--width", "64"], lambda i, o: f"{i.bad / 'used'}: is a folder, not a file"),
    case("export-weights-under-a-file", lambda i, o: ["export", str(i.checkpoint), "--weights", str(Path(i.a_file) / "w.pt")], lambda i, o: f"{i.a_file}: cannot write"),
    case("submit-onto-a-fifo", lambda i, o: submit(i, o, "--out", i.fifo__zip), lambda i, o: f"{i.fifo__zip}: exists and is a FIFO, not a regular file"),
    case("train-lock-is-a-link", lambda i, o: train(i, o)[:-2] + ["--out", str(i.bad / "linked_lock_run")], lambda i, o: f"{i.bad / 'linked_lock_run' / '.lock'}: lock file is a link or not a regular file"),
    case("train-out-under-a-file", lambda i, o: train(i, o)[:-2] + ["--out", str(Path(i.a_file) / "run")], "it is a file, not a folder"),
    case("train-checkpoints-is-a-link", lambda i, o: train(i, o)[:-2] + ["--out", str(i.bad / "ckpt_linked_run")], lambda i, o: f"{i.bad / 'ckpt_linked_run' / 'checkpoints'}: exists and is a symbolic link, not a folder"),
    case("train-tensorboard-is-a-link", lambda i, o: train(i, o)[:-2] + ["--out", str(i.bad / "tb_linked_run")], lambda i, o: f"{i.bad / 'tb_linked_run' / 'tensorboard'}: exists and is a symbolic link, not a folder"),
    case("preprocess-cache-key-folder-is-a-link", lambda i, o: preprocess(i, "key_linked_cache"), lambda i, o: f"{i.bad / 'key_linked_cache' / default_cache_key(i)}: exists and is a symbolic link, not a folder"),
    case("preprocess-cache-sequence-folder-is-a-link", lambda i, o: preprocess(i, "seq_linked_cache"), lambda i, o: f"{i.bad / 'seq_linked_cache' / default_cache_key(i) / 'train' / 'synth_indoor_train_00'}: exists and is a symbolic link, not a folder"),
    case("preprocess-cache-frame-is-a-link", lambda i, o: preprocess(i, "frame_linked_cache"), "000002.npz: exists and is a symbolic link, not a regular file"),
    case("demo-figures-is-a-link", lambda i, o: ["demo", "--preset", "tiny", "--data", str(i.tree), "--out", str(i.bad / "demo_linked")], lambda i, o: f"{i.bad / 'demo_linked' / 'figures'}: exists and is a symbolic link, not a folder"),
    # synth --force: the user's files anywhere in the tree, and links
    case("synth-force-deep-user-file", lambda i, o: synth(i, o, "--force", "--out", str(i.bad / "synth_labels")), "disparity/my_labels.txt, which no generation wrote"),
    case("synth-force-user-folder-in-events", lambda i, o: synth(i, o, "--force", "--out", str(i.bad / "synth_mywork")), "events/left/mywork, which no generation wrote"),
    case("synth-force-link-in-tree", lambda i, o: synth(i, o, "--force", "--out", str(i.bad / "synth_link")), "calibration/cam_to_cam.yaml, which no generation wrote"),
    # event files: FIFOs, devices and folders as input, a damaged bucket, time that jumps
    case("info-fifo", lambda i, o: ["info", i.fifo__h5], lambda i, o: f"{i.fifo__h5}: is a FIFO (named pipe), not a regular file"),
    case("info-device", lambda i, o: ["info", i.null__h5], lambda i, o: f"{i.null__h5}: is a device, not a regular file"),
    case("info-folder", lambda i, o: ["info", i.folder__h5], lambda i, o: f"{i.folder__h5}: is a folder, not a regular file"),
    case("predict-left-is-a-fifo", lambda i, o: predict(i, o, left=i.fifo__h5), lambda i, o: f"{i.fifo__h5}: is a FIFO (named pipe)"),
    case("predict-left-is-a-folder", lambda i, o: predict(i, o, left=str(Path(i.left).parent)), lambda i, o: f"{Path(i.left).parent}: is a folder, not a regular file"),
    case("predict-right-is-a-device", lambda i, o: predict(i, o, right=i.null__h5), lambda i, o: f"{i.null__h5}: is a device"),
    case("predict-damaged-ms-to-idx-bucket", lambda i, o: predict(i, o, "--timestamps-file", i.bad_bucket_time__txt, left=i.bad_bucket__h5), lambda i, o: f"{i.bad_bucket__h5}: ms_to_idx[{BAD_BUCKET_MS}] = "),
    case("info-raw-time-jump", lambda i, o: ["info", i.time_jump__raw], lambda i, o: f"{i.time_jump__raw}: time runs backwards at byte offset"),
    case("predict-raw-time-jump", lambda i, o: predict(i, o, left=i.time_jump__raw, right=i.clean__raw), "time runs backwards at byte offset"),
    case("info-npz-header-claims-2-40", lambda i, o: ["info", i.huge_header__npz], "array 'x' claims shape (1099511627776,)"),
    case("predict-npz-header-claims-2-40", lambda i, o: predict(i, o, left=i.huge_header__npz, right=i.good__npz), "claims shape (1099511627776,)"),
    case("info-npz-huge-height", lambda i, o: ["info", i.huge_height__npz], "'height' is 1000000, expected 1 to"),
    # sizes and threads
    case("predict-huge-sensor", lambda i, o: predict(i, o, "--sensor-size", "100000", "100000"), "sensor_size (--sensor-size) must be two whole numbers of pixels from 1 to 8192, got 100000 100000"),
    case("predict-huge-threads", lambda i, o: predict(i, o, "--threads", "100000"), "--threads must be from 1 to"),
    case("train-huge-threads-variable", lambda i, o: train(i, o), "EVSTEREO_NUM_THREADS must be from 1 to", env={"EVSTEREO_NUM_THREADS": "100000"}),
    case("train-1e20-threads-variable", lambda i, o: train(i, o), "EVSTEREO_NUM_THREADS must be from 1 to", env={"EVSTEREO_NUM_THREADS": str(10**20)}),
    case("train-text-threads-variable", lambda i, o: train(i, o), "EVSTEREO_NUM_THREADS must be a whole number of threads, got 'many'", env={"EVSTEREO_NUM_THREADS": "many"}),
    case("export-huge-onnx", lambda i, o: ["export", str(i.checkpoint), "--onnx", str(o / "m.onnx"), "--height", "100000", "--width", "100000"], "export size must be two whole numbers of pixels from 1 to 8192, got 100000 100000"),
    case("export-onnx-beyond-memory", lambda i, o: ["export", str(i.checkpoint), "--onnx", str(o / "m.onnx"), "--height", "8192", "--width", "8192"], "GiB of memory"),
    case("synth-huge-rig", lambda i, o: synth(i, o, "--set", "rig.height=100000", "--out", str(o / "d")), "rig.height/rig.width must be"),
    case("synth-huge-frames", lambda i, o: synth(i, o, "--set", "dataset.frames_per_sequence=1000000000", "--out", str(o / "d")), "dataset.frames_per_sequence must be"),
    # calibrations and rectify maps that cannot be right
    case("predict-calibration-zero-focal", lambda i, o: predict(i, o, "--calibration", i.zero_focal__yaml), lambda i, o: f"{i.zero_focal__yaml}: field 'intrinsics.camRect0.camera_matrix' has focal lengths fx=0.0, fy=0.0"),
    case("predict-calibration-nan-focal", lambda i, o: predict(i, o, "--calibration", i.nan_focal__yaml), "field 'intrinsics.cam0.camera_matrix' holds a value that is NaN or infinite"),
    case("predict-calibration-text-in-matrix", lambda i, o: predict(i, o, "--calibration", i.text_matrix__yaml), lambda i, o: f"{i.text_matrix__yaml}: field 'intrinsics.cam3.camera_matrix' must hold numbers only"),
    case("predict-calibration-negative-baseline", lambda i, o: predict(i, o, "--calibration", i.negative_baseline__yaml), "both must be finite and positive"),
    case("predict-calibration-binary", lambda i, o: predict(i, o, "--calibration", i.binary__yaml), lambda i, o: f"{i.binary__yaml}: not valid YAML"),
    case("predict-rectify-maps-nan", lambda i, o: predict(i, o, "--rectify-maps", i.nan_map__h5, i.nan_map__h5), lambda i, o: f"{i.nan_map__h5}: rectify_map holds 6144 values that are NaN or infinite"),
    case("predict-rectify-maps-scaled", lambda i, o: predict(i, o, "--rectify-maps", i.scaled_map__h5, i.scaled_map__h5), "raw pixels outside the 48x64 rectified image"),
    case("predict-rectify-maps-too-small", lambda i, o: predict(i, o, "--rectify-maps", i.small_map__h5, i.small_map__h5, "--max-frames", "1"), lambda i, o: f"{i.left} (its sensor size taken from the given rectify maps {i.small_map__h5}, {i.small_map__h5}): 2188 of 3661 events fall outside the 24x32 image"),
    case("predict-map-file-without-a-rectify-map", lambda i, o: predict(i, o, "--rectify-maps", i.no_map_inside__h5, i.no_map_inside__h5), lambda i, o: f"{i.no_map_inside__h5}: a readable HDF5 file, but its '/rectify_map' is missing"),
    case("predict-a-map-beside-one-camera-only", lambda i, o: predict(i, o, left=str(i.bad / "one_map" / "left" / "events.h5"), right=str(i.bad / "one_map" / "right" / "events.h5")), lambda i, o: f"{i.bad / 'one_map' / 'left' / 'rectify_map.h5'} lies beside one camera's events, but {i.bad / 'one_map' / 'right' / 'rectify_map.h5'} is missing"),
    case("predict-a-fifo-as-the-map-beside-the-events", lambda i, o: predict(i, o, left=str(i.bad / "fifo_map" / "left" / "events.h5"), right=str(i.bad / "fifo_map" / "right" / "events.h5")), lambda i, o: f"{i.bad / 'fifo_map' / 'right' / 'rectify_map.h5'}: is a FIFO (named pipe), not a regular file: cannot be read as the rectify map"),
    case("evaluate-a-fifo-among-the-ground-truth", lambda i, o: ["evaluate", str(i.checkpoint), "--data", str(i.bad / "fifo_tree"), "--split", "test", "--out", str(o / "e")], lambda i, o: f"{i.bad / 'fifo_tree' / 'test' / 'synth_planes_test_00' / 'disparity' / 'event' / '000002.png'}: is a FIFO (named pipe), not a regular file: cannot be read as the ground-truth PNG"),
    case("train-a-fifo-among-the-ground-truth", lambda i, o: ["train", TINY, "--set", f"data.root={i.bad / 'fifo_tree'}", "--set", "data.train_split=test", "--set", "data.val_split=", "--out", str(o / "run")], "is a FIFO (named pipe), not a regular file: cannot be read as the ground-truth PNG"),
    case("info-negative-x", lambda i, o: ["info", i.negative_x__h5], lambda i, o: f"{i.negative_x__h5}: field 'events/x' holds -3 at event 3; a pixel coordinate is never negative"),
    case("predict-negative-x", lambda i, o: predict(i, o, left=i.negative_x__h5), lambda i, o: f"{i.negative_x__h5}: field 'x' holds -3 at index 3; a pixel coordinate is never negative"),
    # checkpoints that are not torch's, or would run a shell command
    case("evaluate-plain-pickle", lambda i, o: evaluate(i, o, checkpoint=i.plain_pickle__pt), lambda i, o: f"{i.plain_pickle__pt}: not a torch checkpoint"),
    case("evaluate-shell-command-in-checkpoint", lambda i, o: evaluate(i, o, checkpoint=i.system__pt), lambda i, o: f"{i.system__pt}: refused: would run code (posix.system)"),
    case("export-shell-command-in-checkpoint", lambda i, o: ["export", i.system__pt, "--weights", str(o / "w.pt")], "refused: would run code (posix.system)"),
    case("predict-fifo-checkpoint", lambda i, o: ["predict", i.fifo__pt, i.left, i.right, "--out", str(o / "pred")], lambda i, o: f"{i.fifo__pt}: "),
    # configs: tags that would build Python objects, nesting, binary files
    case("train-python-tag-in-set", lambda i, o: train(i, o, "--set", "optim.lr=!!python/object/apply:os.system ['true']"), "optim.lr=!!python/object/apply:os.system"),
    case("train-deep-yaml", lambda i, o: ["train", i.deep__yaml, "--out", str(o / "run")], lambda i, o: f"{i.deep__yaml}: "),
    case("train-binary-config", lambda i, o: ["train", i.binary__yaml, "--out", str(o / "run")], lambda i, o: f"{i.binary__yaml}: "),
    case("preprocess-binary-config", lambda i, o: ["preprocess", i.binary__yaml], lambda i, o: f"{i.binary__yaml}: "),
    case("submit-existing-zip-without-force", lambda i, o: submit(i, o, "--out", i.existing__zip), lambda i, o: f"{i.existing__zip}: exists; choose another --out, or use --force"),
    case("train-extend-to-1e20", lambda i, o: ["train", "--resume", str(i.locked_run), "--extend-to", str(10**20)], "--extend-to must be a whole number from 1 to 1,000,000,000"),
    case("info-npz-time-2-64", lambda i, o: ["info", i.t_max__npz], "t[0] = 18446744073709551615 us does not fit a signed 64-bit time"),
    case("predict-follow-header-half-written", lambda i, o: predict(i, o, "--follow", left=i.half_header__raw, right=i.clean__raw), lambda i, o: f"{i.half_header__raw}: its header is not written whole yet"),
    case("predict-follow-nothing-written", lambda i, o: predict(i, o, "--follow", "--follow-idle", "0.2", left=i.header_only__raw, right=i.header_only__raw), "no frame was made"),
    case("predict-rate-1e9", lambda i, o: predict(i, o, "--rate", "1e9"), "--rate must be at most 1e+06 frames per second (one per microsecond), got 1e+09"),
    # demo: checked before any data is generated
    case("demo-zero-minutes", lambda i, o: ["demo", "--minutes", "0", "--out", str(o / "demo")], "--minutes must be a positive number of minutes, got 0"),
    case("demo-negative-minutes", lambda i, o: ["demo", "--minutes", "-3", "--out", str(o / "demo")], "got -3"),
    case("demo-nan-minutes", lambda i, o: ["demo", "--minutes", "nan", "--out", str(o / "demo")], "got nan"),
    case("demo-unknown-device", lambda i, o: ["demo", "--device", "banana", "--out", str(o / "demo")], "unknown device 'banana'"),
    # -- third round (issue 33): YAML aliases
    case("train-alias-bomb-config", lambda i, o: ["train", i.alias_bomb__yaml, "--out", str(o / "run")], lambda i, o: f"{i.alias_bomb__yaml}: not valid YAML (found the alias *a0; aliases are not accepted at line 1"),
    case("train-alias-bomb-in-set", lambda i, o: train(i, o, "--set", f"name={_alias_bomb(5)}"), "aliases are not accepted"),
    case("predict-alias-in-set", lambda i, o: predict(i, o, "--set", "data.representation.num_events=[&n 1, *n]"), "found the alias *n; aliases are not accepted"),
    # counts, sizes and seeds bounded where the config is read, before anything is forked or allocated
    case("train-huge-num-workers", lambda i, o: train(i, o, "--set", "data.num_workers=100000"), "data.num_workers must be a whole number from 0 to 64, got 100000"),
    case("preprocess-huge-workers", lambda i, o: ["preprocess", i.no_cache__yaml, "--set", f"cache_dir={o / 'c'}", "--workers", "100000"], "--workers must be a whole number from 0 to 64, got 100000"),
    case("synth-huge-workers", lambda i, o: ["synth", "--preset", "tiny", "--workers", "100000", "--out", str(o / "d")], "--workers must be a whole number from 1 to 64, got 100000"),
    case("synth-huge-seed", lambda i, o: synth(i, o, "--seed", str(10**23), "--out", str(o / "d")), "--seed must be a whole number from 0 to 4,294,967,295"),
    case("train-huge-model-width", lambda i, o: train(i, o, "--set", "model.fpn_channels=1000000"), "model.fpn_channels must be a whole number from 1 to 4,096, got 1000000"),
    case("train-model-beyond-memory", lambda i, o: train(i, o, *[item for name in ("eaa_channels", "eaa_spade_hidden", "feature_channels", "fpn_channels", "mga_ffn_channels", "refinement_channels") for item in ("--set", f"model.{name}=4096")]), "the config's model: training of a model of"),
    case("train-huge-pad-multiple", lambda i, o: train(i, o, "--set", "data.pad_multiple=10000000"), "data.pad_multiple must be a whole number from 1 to 1,024, got 10000000"),
    case("train-negative-seed", lambda i, o: train(i, o, "--set", "seed=-1"), "seed must be a whole number from 0 to 4,294,967,295, got -1"),
    case("train-seed-1e23", lambda i, o: train(i, o, "--set", "seed=1.0e+23"), "seed must be a whole number from 0 to 4,294,967,295"),
    case("predict-checkpoint-huge-width", lambda i, o: ["predict", i.huge_width__pt, i.left, i.right, "--out", str(o / "pred")], lambda i, o: f"{i.huge_width__pt}: its config is refused: model.fpn_channels must be a whole number from 1 to 4,096"),
    case("evaluate-checkpoint-huge-width", lambda i, o: evaluate(i, o, checkpoint=i.huge_width__pt), "its config is refused: model.fpn_channels"),
    # declared sizes checked before anything of that size is read
    case("info-raw-huge-geometry", lambda i, o: ["info", i.huge_geometry__raw], lambda i, o: f"{i.huge_geometry__raw}: header field 'geometry' must be two whole numbers of pixels from 1 to 8192, got 100000 100000"),
    case("predict-raw-huge-geometry", lambda i, o: predict(i, o, left=i.huge_geometry__raw, right=i.clean__raw), "header field 'geometry' must be two whole numbers of pixels from 1 to 8192"),
    case("info-raw-text-geometry", lambda i, o: ["info", i.text_geometry__raw], lambda i, o: f"{i.text_geometry__raw}: header field 'format' gives {{'height': 'abc', 'width': '64'}}"),
    case("predict-raw-negative-geometry", lambda i, o: predict(i, o, left=i.negative_geometry__raw, right=i.clean__raw), lambda i, o: f"{i.negative_geometry__raw}: header field 'geometry' is '-64x48', expected WIDTHxHEIGHT"),
    case("info-raw-negative-geometry", lambda i, o: ["info", i.negative_geometry__raw], lambda i, o: f"{i.negative_geometry__raw}: header field 'geometry' is '-64x48', expected WIDTHxHEIGHT"),
    case("predict-rectify-map-declares-32768-squared", lambda i, o: predict(i, o, "--rectify-maps", i.huge_map__h5, i.huge_map__h5), lambda i, o: f"{i.huge_map__h5}: rectify_map declares 32768x32768 pixels"),
    case("predict-rectify-map-is-a-group", lambda i, o: predict(i, o, "--rectify-maps", i.group_map__h5, i.group_map__h5), lambda i, o: f"{i.group_map__h5}: a readable HDF5 file, but its '/rectify_map' is a group, not a dataset"),
    # paths to read that would block forever or never end: refused before they are opened
    case("predict-timestamps-file-is-a-fifo", lambda i, o: predict(i, o, "--timestamps-file", i.fifo__txt), lambda i, o: f"{i.fifo__txt}: is a FIFO (named pipe), not a regular file: cannot be read as the timestamps file"),
    case("predict-timestamps-file-is-dev-zero", lambda i, o: predict(i, o, "--timestamps-file", i.zero__txt), lambda i, o: f"{i.zero__txt}: is a device, not a regular file: cannot be read as the timestamps file"),
    case("predict-onnx-is-a-fifo", lambda i, o: predict(i, o, "--onnx", i.fifo__onnx), lambda i, o: f"{i.fifo__onnx}: is a FIFO (named pipe), not a regular file: cannot be read as the ONNX model"),
    case("predict-onnx-missing", lambda i, o: predict(i, o, "--onnx", str(o / "absent.onnx")), lambda i, o: f"{o / 'absent.onnx'}: ONNX model not found"),
    case("predict-onnx-is-a-folder", lambda i, o: predict(i, o, "--onnx", str(i.bad / "used")), lambda i, o: f"{i.bad / 'used'}: is a folder, not a regular file: cannot be read as the ONNX model"),
    case("predict-calibration-is-a-fifo", lambda i, o: predict(i, o, "--calibration", i.fifo__yaml), lambda i, o: f"{i.fifo__yaml}: is a FIFO (named pipe), not a regular file: cannot be read as the calibration file"),
    case("predict-rectify-map-is-a-fifo", lambda i, o: predict(i, o, "--rectify-maps", i.fifo__h5, i.fifo__h5), lambda i, o: f"{i.fifo__h5}: is a FIFO (named pipe), not a regular file: cannot be read as the rectify map"),
    case("predict-lidar-is-a-fifo", lambda i, o: predict(i, o, "--calibration", str(i.tree / "test" / "synth_planes_test_00" / "calibration" / "cam_to_cam.yaml"), "--lidar", i.fifo__npy), lambda i, o: f"{i.fifo__npy}: is a FIFO (named pipe), not a regular file: cannot be read as the LiDAR points file"),
    case("train-config-is-a-fifo", lambda i, o: ["train", i.fifo__yaml, "--out", str(o / "run")], lambda i, o: f"{i.fifo__yaml}: is a FIFO (named pipe), not a regular file: cannot be read as the config file"),
    case("preprocess-config-is-a-folder", lambda i, o: ["preprocess", i.folder__yaml], lambda i, o: f"{i.folder__yaml}: is a folder, not a regular file: cannot be read as the config file"),
    case("plan-config-is-a-device", lambda i, o: ["plan", i.zero__txt], lambda i, o: f"{i.zero__txt}: is a device, not a regular file: cannot be read as the config file"),
    case("predict-timestamps-file-over-64-mib", lambda i, o: predict(i, o, "--timestamps-file", i.huge_timestamps__txt), lambda i, o: f"{i.huge_timestamps__txt}: the timestamps file holds 68,157,440 bytes, more than the 67,108,864 accepted"),
    case("adapt-calibration-is-a-fifo", lambda i, o: ["adapt", str(i.checkpoint), i.left, i.right, "--calibration", i.fifo__yaml, "--out", str(o / "a")], lambda i, o: f"{i.fifo__yaml}: is a FIFO (named pipe), not a regular file: cannot be read as the calibration file"),
    case("info-npz-x-is-2d", lambda i, o: ["info", i.x_2d__npz], lambda i, o: f"{i.x_2d__npz}: array 'x' has shape (200, 2), expected one dimension (N,)"),
    # calibrations of another size: depth from them would be silently wrong
    case("predict-calibration-of-another-size", lambda i, o: predict(i, o, "--calibration", i.vga_calibration__yaml), lambda i, o: f"{i.vga_calibration__yaml}: the left camera is calibrated as a 480x640 sensor rectified to 480x640, but the recording's is 48x64 rectified to 48x64"),
    case("predict-calibration-claims-8192", lambda i, o: predict(i, o, "--calibration", i.huge_calibration__yaml), "is calibrated as a 8192x8192 sensor rectified to 8192x8192, but the recording's is 48x64"),
    # readers: one line naming the file and the field, never a traceback
    case("info-nan-t-offset", lambda i, o: ["info", i.nan_t_offset__h5], lambda i, o: f"{i.nan_t_offset__h5}: 't_offset' is nan, not a whole number of microseconds"),
    case("predict-nan-t-offset", lambda i, o: predict(i, o, left=i.nan_t_offset__h5), lambda i, o: f"{i.nan_t_offset__h5}: 't_offset' is nan"),
    case("info-p-is-a-group", lambda i, o: ["info", i.p_is_a_group__h5], lambda i, o: f"{i.p_is_a_group__h5}: 'events/p' is a group, not a dataset"),
    case("predict-p-is-a-group", lambda i, o: predict(i, o, right=i.p_is_a_group__h5), lambda i, o: f"{i.p_is_a_group__h5}: 'events/p' is a group, not a dataset"),
    case("info-polarity-7", lambda i, o: ["info", i.polarity_7__h5], lambda i, o: f"{i.polarity_7__h5}: field 'events/p' holds 7 at event 5; a polarity is 0 (OFF) and 1 (ON)"),
    case("predict-polarity-7", lambda i, o: predict(i, o, left=i.polarity_7__h5), lambda i, o: f"{i.polarity_7__h5}: polarity must be 0/1 or -1/+1"),
    case("predict-rectify-maps-swapped", lambda i, o: predict(i, o, "--calibration", i.shifted_calibration__yaml, "--rectify-maps", i.shifted_right_map__h5, i.shifted_left_map__h5), lambda i, o: f"{i.shifted_right_map__h5} and {i.shifted_left_map__h5} are swapped: by {i.shifted_calibration__yaml} the first is the right camera's rectify map (median 0.00 px from it, 3.00 px from the left's)"),
    case("adapt-rectify-maps-swapped-beside-the-events", lambda i, o: ["adapt", str(i.checkpoint), str(i.bad / "swapped_maps" / "left" / "events.h5"), str(i.bad / "swapped_maps" / "right" / "events.h5"), "--calibration", i.shifted_calibration__yaml, "--out", str(o / "a")], "the first is the right camera's rectify map"),
    case("info-float-x", lambda i, o: ["info", i.float_x__h5], lambda i, o: f"{i.float_x__h5}: 'events/x' holds float32 of shape"),
    # compiler caches another user could write
    case("predict-compile-into-a-shared-cache", lambda i, o: predict(i, o, "--compile"), lambda i, o: f"TORCHINDUCTOR_CACHE_DIR={i.bad / 'shared_inductor_cache'}: is writable by others (mode 777)", env={"TORCHINDUCTOR_CACHE_DIR": "{bad}/shared_inductor_cache"}),
    # -- third round, doubtful input: refused where it cannot be meant
    case("train-config-key-given-twice", lambda i, o: ["train", i.twice__yaml, "--out", str(o / "run")], lambda i, o: f"{i.twice__yaml}: not valid YAML (the key 'optim' is given twice (first at line 1) at line 5, column 1)"),
    case("train-set-key-given-twice", lambda i, o: train(i, o, "--set", "optim={lr: 0.1, lr: 0.2}"), "the key 'lr' is given twice"),
    case("train-empty-config", lambda i, o: ["train", i.empty__yaml, "--out", str(o / "run")], lambda i, o: f"{i.empty__yaml}: the config file is empty (no setting, only blanks or comments): write the settings, or `{{}}` to take every default"),
    case("plan-empty-config", lambda i, o: ["plan", i.empty__yaml], "the config file is empty"),
    case("predict-calibration-unknown-distortion-model", lambda i, o: predict(i, o, "--calibration", i.fisheye_calibration__yaml), lambda i, o: f"{i.fisheye_calibration__yaml}: field 'intrinsics.cam3.distortion_model' is 'equidistant'; only 'radtan'"),
    case("predict-calibration-absurd-k1", lambda i, o: predict(i, o, "--calibration", i.absurd_k1_calibration__yaml), lambda i, o: f"{i.absurd_k1_calibration__yaml}: field 'intrinsics.cam3.distortion_coeffs' holds [1e+30, 0.0, 0.0, 0.0]: a coefficient beyond +-100 is no lens's"),
    case("adapt-calibration-absurd-k1", lambda i, o: ["adapt", str(i.checkpoint), i.left, i.right, "--calibration", i.absurd_k1_calibration__yaml, "--out", str(o / "a")], "a coefficient beyond +-100 is no lens's"),
    case("predict-calibration-three-coefficients", lambda i, o: predict(i, o, "--calibration", i.three_coefficient_calibration__yaml), "must be [k1, k2, p1, p2] or [k1, k2, p1, p2, k3], got 3 value(s)"),
    # -- third round: predict --force judges its files before the work, by what they hold
    case("predict-force-link-planted-as-a-frame", lambda i, o: ["predict", str(i.checkpoint), i.left, i.right, "--out", str(i.bad / "planted_link_out"), "--force"], lambda i, o: f"{i.bad / 'planted_link_out' / 'disparity' / '000000.png'}: evstereo predict writes a regular file here, but it is a symbolic link; nothing was written"),
    case("predict-force-keeps-a-note-named-like-a-frame", lambda i, o: ["predict", str(i.checkpoint), i.left, i.right, "--out", str(i.bad / "users_note_out"), "--force"], lambda i, o: f"{i.bad / 'users_note_out' / 'disparity' / '000005.png'}: not a file evstereo predict wrote (not a 16-bit greyscale PNG), though it has the name of one: it is kept and nothing was written"),
    case("predict-force-keeps-a-picture-of-another-kind", lambda i, o: ["predict", str(i.checkpoint), i.left, i.right, "--out", str(i.bad / "users_picture_out"), "--force"], lambda i, o: f"{i.bad / 'users_picture_out' / 'color' / '000001.png'}: not a file evstereo predict wrote (not an 8-bit colour PNG)"),
    case("predict-force-keeps-a-frame-of-another-size", lambda i, o: ["predict", str(i.checkpoint), i.left, i.right, "--out", str(i.bad / "odd_size_out"), "--force"], lambda i, o: f"{i.bad / 'odd_size_out' / 'disparity' / '000002.png'}: not a file evstereo predict wrote (a 10x12 frame, where the others are 48x64)"),
    # -- third round: "no frame to predict" says why
    case("predict-recording-shorter-than-the-rate-period", lambda i, o: predict(i, o, left=i.short_left__raw, right=i.short_right__raw), "both cameras recorded): at --rate 10 Hz the first frame comes 100.0 ms after the first shared event, past the end; give --rate above"),
    case("predict-window-longer-than-the-recording", lambda i, o: predict(i, o, "--rate", "100", "--window", "time", "--window-us", "500000", left=i.short_left__raw, right=i.short_right__raw), "has its 500000 us window inside that range (the window is longer than the recording)"),
    # -- third round: a sensor size asked for that is not the file's own
    case("predict-sensor-size-overrides-an-npz", lambda i, o: predict(i, o, "--sensor-size", "40", "60", left=i.good__npz, right=i.good_right__npz), lambda i, o: f"{i.good__npz}: the file says its sensor is 48x64 (its 'height'/'width' entries), but 40x60 was asked for"),
    case("predict-sensor-size-overrides-a-raw-header", lambda i, o: predict(i, o, "--sensor-size", "480", "640", left=i.short_left__raw, right=i.short_right__raw), lambda i, o: f"{i.short_left__raw}: the file says its sensor is 48x64 (its header's geometry), but 480x640 was asked for"),
    # -- third round: numbers with an upper bound where none was
    case("train-epochs-1e20", lambda i, o: train(i, o, "--set", f"train.epochs={10**20}"), "train.epochs must be a whole number from 1 to 1,000,000,000, got 100000000000000000000"),
    case("train-max-steps-1e20", lambda i, o: train(i, o, "--set", f"train.max_steps={10**20}"), "train.max_steps must be a whole number from 1 to 1,000,000,000"),
    case("synth-num-train-sequences-1e8", lambda i, o: synth(i, o, "--set", f"dataset.num_train_sequences={10**8}", "--out", str(o / "d")), "dataset.num_train_sequences must be <= 100,000, got 100000000"),
    case("synth-seed-1e20", lambda i, o: synth(i, o, "--seed", str(10**20), "--out", str(o / "d")), "--seed must be a whole number from 0 to 4,294,967,295"),
    case("demo-infinite-lr", lambda i, o: ["demo", "--preset", "tiny", "--set", "optim.lr=.inf", "--out", str(o / "demo")], "optim.lr: must be a finite number"),
]  # fmt: skip


def run_main(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's own errors
        return exc.code if isinstance(exc.code, int) else 1


@pytest.mark.parametrize("bad", CASES)
def test_bad_input_fails_with_one_clear_line_and_changes_nothing(
    bad: Case, inputs: Inputs, tmp_path, capsys, monkeypatch, recwarn
):
    """One error line and nothing else on stderr but a progress bar already under way (a fault
    found during the work): no warning beside it (pytest catches warnings in the process, so
    they are read from ``recwarn``), no traceback."""
    for name, value in bad.env.items():
        monkeypatch.setenv(name, value.format(bad=inputs.bad))
    watched = (tmp_path, inputs.bad, inputs.tree)
    before = [folder_state(folder) for folder in watched]
    code = run_main(bad.argv(inputs, tmp_path))
    out, err = capsys.readouterr()
    expected = bad.expect(inputs, tmp_path)
    assert code != 0, out + err
    assert "Traceback" not in err, err
    error_lines = [line for line in err.splitlines() if "error:" in line]
    assert len(error_lines) == 1, err
    assert expected in error_lines[0], error_lines[0]
    others = [line for line in err.splitlines() if line.strip() and line != error_lines[0]]
    assert all(PROGRESS_LINE.match(line) for line in others), others
    assert [str(w.message) for w in recwarn] == []
    assert [folder_state(folder) for folder in watched] == before
    assert not (inputs.bad / "created_by_evil_pt").exists()
    assert not (inputs.bad / "created_by_system_pt").exists()
    assert (inputs.bad / "victim.txt").read_text() == "must survive"


def test_the_table_covers_every_command():
    from evstereo.cli import build_parser

    commands = set(build_parser()._subparsers._group_actions[0].choices)
    covered = {param.id.split("-")[0] for param in CASES}
    assert commands <= covered and len(CASES) >= 236


def test_the_real_gen3_recording_at_the_default_rate_says_why_it_gives_no_frame(
    shared_data, untrained_checkpoint, tmp_path, capsys
):
    """The real 96 ms Gen3 fixture is shorter than the default 10 Hz period: the error says so and
    what to change, instead of only "no frame to predict"."""
    raw = shared_data / "real_gen3_vga" / "recording.evt2.raw"
    copy = tmp_path / "right.raw"  # the same events, not the same file
    copy.write_bytes(raw.read_bytes())
    out = tmp_path / "pred"
    assert run_main(["predict", str(untrained_checkpoint), str(raw), str(copy), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert (
        len(err) == 1
        and "ms both cameras recorded): at --rate 10 Hz the first frame comes 100.0 ms" in err[0]
    )
    assert "give --rate above 10.4 Hz, or --timestamps" in err[0]
    assert not out.exists()


def test_the_same_file_as_left_and_right_is_warned_in_one_line(inputs, tmp_path, recwarn):
    """Allowed (a quick look at one camera), but never a stereo pair: one warning line on a real
    process's stderr, and the run goes on."""
    out = tmp_path / "pred"
    argv = [
        "predict",
        str(inputs.checkpoint),
        inputs.left,
        inputs.left,
        "--out",
        str(out),
        "--max-frames",
        "1",
    ]
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT / "src")}
    done = subprocess.run(
        [sys.executable, "-m", "evstereo", *argv, "--quiet"],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert done.stderr.strip().splitlines() == [
        f"evstereo predict: warning: {inputs.left}: given as both the left and the right events: the two "
        "views are identical, so no depth can come of them (give the right camera's file as RIGHT)"
    ]
    assert (out / "disparity" / "000000.png").is_file()
    # Positive control: the real pair warns of nothing.
    pair = ["predict", str(inputs.checkpoint), inputs.left, inputs.right, "--out", str(tmp_path / "p2")]
    assert run_main([*pair, "--max-frames", "1", "--quiet"]) == 0
    assert not [w for w in recwarn if issubclass(w.category, SameFileWarning)]


def test_a_run_given_a_relative_data_root_resumes_from_another_working_folder(
    tiny_tree, tmp_path, monkeypatch, capsys
):
    """``config.yaml`` keeps ``data.root`` absolute (and, on its first line, what was typed), so
    ``train --resume`` works wherever it is run from."""
    run = tmp_path / "run"
    monkeypatch.chdir(tiny_tree.parent)
    argv = ["train", TINY, "--set", f"data.root={tiny_tree.name}", "--set", "train.max_steps=2"]
    assert run_main([*argv, "--set", "data.val_split=", "--out", str(run)]) == 0
    text = (run / "config.yaml").read_text()
    assert text.splitlines()[0] == f'# data.root as given: "{tiny_tree.name}" (in "{tiny_tree.parent}")'
    assert yaml.safe_load(text)["data"]["root"] == str(tiny_tree)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    capsys.readouterr()
    assert run_main(["train", "--resume", str(run), "--extend-to", "3"]) == 0, capsys.readouterr().err
    text = (run / "config.yaml").read_text()
    assert text.splitlines()[0] == f'# data.root as given: "{tiny_tree.name}" (in "{tiny_tree.parent}")'
    assert yaml.safe_load(text)["data"]["root"] == str(tiny_tree)

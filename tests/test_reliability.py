"""Regression tests of issue 13: safe checkpoints, runs that cannot clobber each other, no silent wrong answers.

Each test reproduces one fault of the issue (it fails on the code before the fix) with the real
thing: real checkpoints and pickles, real HDF5 files, real processes for locks, kills and workers.
"""

import json
import os
import pickle
import random
import shutil
import signal
import stat as stat_module
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
import yaml

from conftest import REPO_ROOT, folder_state, swap_neighbours_in_one_millisecond
from evstereo.cli import main
from evstereo.config import save_yaml
from evstereo.data import DataConfig
from evstereo.data.catalog import split_sequence_names
from evstereo.events import DsecEventReader, EventFileError, summarize_event_file
from evstereo.experiment.checkpoint import (
    CheckpointError,
    load_checkpoint,
    restore_rng_states,
    safe_load,
    save_checkpoint,
)
from evstereo.experiment.config import load_experiment
from evstereo.training.run_dir import read_metrics
from evstereo.training.trainer import resolve

TINY = str(REPO_ROOT / "configs" / "tiny.yaml")


def events_of(tiny_tree, side="left") -> Path:
    return tiny_tree / "test" / "synth_planes_test_00" / "events" / side / "events.h5"


def recorded_range(tiny_tree) -> tuple[int, int]:
    ranges = []
    for side in ("left", "right"):
        with DsecEventReader(events_of(tiny_tree, side), 48, 64) as reader:
            ranges.append(reader.time_range())
    return max(r[0] for r in ranges), min(r[1] for r in ranges)


def predict_args(checkpoint, tiny_tree, out, *extra) -> list[str]:
    left, right = (str(events_of(tiny_tree, side)) for side in ("left", "right"))
    return ["predict", str(checkpoint), left, right, "--out", str(out), *extra]


# -- 1. loading a checkpoint runs no code from it ----------------------------------------------------
class _CreatesAFileWhenUnpickled:
    def __init__(self, path: Path):
        self.path = path

    def __reduce__(self):
        return open, (str(self.path), "w")


def test_a_malicious_checkpoint_is_refused_without_running_its_code(
    untrained_checkpoint, tiny_tree, tmp_path, capsys
):
    marker = tmp_path / "created_by_the_checkpoint"
    state = torch.load(untrained_checkpoint, weights_only=True)
    state["metrics"]["payload"] = _CreatesAFileWhenUnpickled(marker)
    evil = tmp_path / "evil.pt"
    torch.save(state, evil)
    assert main(["evaluate", str(evil), "--data", str(tiny_tree), "--split", "test"]) == 2
    err = capsys.readouterr().err
    assert f"{evil}: refused: it holds the Python object 'io.open'" in err and "Traceback" not in err
    with pytest.raises(CheckpointError, match="refused"):
        safe_load(evil)
    assert not marker.exists()
    torch.load(evil, weights_only=False)  # what the old loader did: the payload runs
    assert marker.exists()


def test_rng_states_survive_a_safe_checkpoint_exactly(tmp_path):
    random.seed(1)
    np.random.seed(2)  # noqa: NPY002 - the global state the checkpoint saves
    torch.manual_seed(3)
    random.gauss(0, 1)  # leaves a cached Gaussian in Python's state ...
    np.random.standard_normal()  # noqa: NPY002 - ... and in NumPy's

    def draws():
        return (
            random.random(),
            random.gauss(0, 1),
            np.random.random(),  # noqa: NPY002
            np.random.standard_normal(),  # noqa: NPY002
            torch.rand(3),
        )

    path = save_checkpoint(tmp_path / "c.pt", config={}, model=torch.nn.Linear(2, 2))
    expected = draws()
    restore_rng_states(load_checkpoint(path)["rng"], path)
    got = draws()
    assert got[:4] == expected[:4] and torch.equal(got[4], expected[4])


# -- 2. a corrupt ms_to_idx is refused ----------------------------------------------------------------
@pytest.mark.parametrize("damage", ["reversed", "shifted by one millisecond"])
def test_a_corrupt_ms_to_idx_is_refused_naming_the_file(
    untrained_checkpoint, tiny_tree, tmp_path, capsys, damage
):
    left = Path(shutil.copy(events_of(tiny_tree, "left"), tmp_path / "left.h5"))
    right = Path(shutil.copy(events_of(tiny_tree, "right"), tmp_path / "right.h5"))
    with h5py.File(left, "r+") as f:
        index = f["ms_to_idx"][:]
        f["ms_to_idx"][...] = index[::-1] if damage == "reversed" else np.concatenate([index[1:], index[-1:]])
    with pytest.raises(EventFileError, match=rf"{left}: ms_to_idx"):
        DsecEventReader(left, 48, 64).time_range()
    out = tmp_path / "pred"
    args = ["predict", str(untrained_checkpoint), str(left), str(right), "--out", str(out)]
    assert main([*args, "--sensor-size", "48", "64"]) == 2
    assert f"{left}: ms_to_idx" in capsys.readouterr().err and not out.exists()


# -- 3. info on unsorted timestamps --------------------------------------------------------------------
def test_info_refuses_a_dsec_file_whose_timestamps_are_out_of_order(tiny_tree, tmp_path, capsys):
    path = Path(shutil.copy(events_of(tiny_tree), tmp_path / "events.h5"))
    first_out_of_order = swap_neighbours_in_one_millisecond(path)  # ms_to_idx, first and last stay right
    with pytest.raises(EventFileError, match=rf"timestamps are not sorted: t\[{first_out_of_order}\]"):
        summarize_event_file(path)
    assert main(["info", str(path)]) == 2
    assert f"{path}: timestamps are not sorted" in capsys.readouterr().err


# -- 4. predict at timestamps outside the recording ---------------------------------------------------
def test_predict_refuses_timestamps_whose_window_lies_outside_the_recording(
    untrained_checkpoint, tiny_tree, tmp_path, capsys
):
    first, last = recorded_range(tiny_tree)
    out = tmp_path / "pred"
    for stamps in ([first - 10**6], [last + 10**6], [first + 50_000, last + 2]):
        assert (
            main(predict_args(untrained_checkpoint, tiny_tree, out, "--timestamps", *map(str, stamps))) == 2
        )
        assert "lie outside the recording" in capsys.readouterr().err
    assert not out.exists()
    window = ["--window", "time", "--window-us", "60000", "--rate", "40"]
    assert main(predict_args(untrained_checkpoint, tiny_tree, out, *window)) == 0
    rows = (out / "timestamps.csv").read_text().splitlines()[1:]
    stamps = [int(row.split(",")[1]) for row in rows]
    assert stamps and all(first <= t - 60_000 and t <= last + 1 for t in stamps)


# -- 5. predict into a folder that holds an earlier prediction -----------------------------------------
def test_predict_needs_force_for_a_used_folder_and_force_replaces_only_its_own_files(
    untrained_checkpoint, tiny_tree, tmp_path, capsys
):
    out = tmp_path / "pred"
    assert main(predict_args(untrained_checkpoint, tiny_tree, out, "--rate", "40")) == 0
    assert len(list((out / "disparity").glob("*.png"))) > 2
    (out / "notes.txt").write_text("mine")
    before = folder_state(out)
    assert main(predict_args(untrained_checkpoint, tiny_tree, out, "--rate", "10")) == 2
    assert "is not empty" in capsys.readouterr().err and folder_state(out) == before
    assert main(predict_args(untrained_checkpoint, tiny_tree, out, "--rate", "10", "--force")) == 0
    pngs = sorted(p.name for p in (out / "disparity").iterdir())
    assert pngs == ["000000.png", "000001.png"] == sorted(p.name for p in (out / "color").iterdir())
    assert len((out / "timestamps.csv").read_text().splitlines()) == 1 + len(pngs)
    assert sorted(p.name for p in out.iterdir()) == ["color", "disparity", "notes.txt", "timestamps.csv"]
    assert (out / "notes.txt").read_text() == "mine"


# -- 6. a NaN model ---------------------------------------------------------------------------------------
@pytest.fixture
def nan_checkpoint(untrained_checkpoint, tmp_path) -> Path:
    state = load_checkpoint(untrained_checkpoint)
    for value in state["model"].values():
        if value.is_floating_point():
            value.fill_(float("nan"))
    path = tmp_path / "nan.pt"
    torch.save(state, path)
    return path


def strict_json(text: str):
    def refuse(name):
        raise AssertionError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def test_a_nan_model_is_wrong_at_every_pixel_and_its_metrics_are_strict_json(
    nan_checkpoint, tiny_tree, tmp_path
):
    out = tmp_path / "eval"
    assert (
        main(
            ["evaluate", str(nan_checkpoint), "--data", str(tiny_tree), "--split", "test", "--out", str(out)]
        )
        == 0
    )
    content = strict_json((out / "metrics.json").read_text())
    for kind in ("pooled", "per_image_mean"):
        summary = content["disparity"]["All"][kind]
        assert summary["1pe"] == summary["2pe"] == 100.0
        assert summary["mae"] is None and summary["rmse"] is None
        assert summary["non_finite"] == summary["num_pixels"] > 0
    assert "predicted pixels were NaN or infinite" in (out / "report.md").read_text()


def test_predict_and_submit_refuse_a_model_whose_output_is_not_finite(
    nan_checkpoint, tiny_tree, tmp_path, capsys
):
    out = tmp_path / "pred"
    assert main(predict_args(nan_checkpoint, tiny_tree, out)) == 2
    assert "disparity is NaN or infinite" in capsys.readouterr().err and not out.exists()
    archive = tmp_path / "submission.zip"
    assert main(["submit", str(nan_checkpoint), "--dsec-root", str(tiny_tree), "--out", str(archive)]) == 2
    assert "disparity is NaN or infinite" in capsys.readouterr().err and not archive.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nan.pt"]


# -- 7. a failing validation keeps the training; a run resumes where its data moved ------------------------
def test_a_failed_validation_keeps_the_training_and_the_run_resumes_from_moved_data(
    tiny_tree, tmp_path, capsys
):
    data = Path(shutil.copytree(tiny_tree, tmp_path / "data"))
    val_split = load_experiment(TINY).data.val_split
    _, split_dir, names = split_sequence_names(DataConfig(root=str(data)), val_split)
    png = sorted((data / split_dir / names[0] / "disparity" / "event").glob("*.png"))[1]
    intact = png.read_bytes()
    png.write_bytes(intact[:64])  # a PNG header that promises the right size, then nothing
    run = tmp_path / "run"
    assert (
        main(["train", TINY, "--set", f"data.root={data}", "--set", "train.max_steps=3", "--out", str(run)])
        == 2
    )
    err = capsys.readouterr().err
    assert "validation after epoch 0 failed" in err and str(png) in err and f"--resume {run}" in err
    state = load_checkpoint(run / "checkpoints" / "last.pt")
    assert state["step"] == 3 and state["metrics"]["validation_pending"] == 0

    moved = tmp_path / "moved"
    shutil.move(data, moved)
    (moved / png.relative_to(data)).write_bytes(intact)
    assert main(["train", "--resume", str(run)]) == 2
    assert f"{data / 'train'}: folder not found" in capsys.readouterr().err
    assert main(["train", "--resume", str(run), "--data-root", str(moved)]) == 0
    records = read_metrics(run / "metrics.jsonl")
    assert [r["step"] for r in records if r["kind"] == "train"] == [1, 2, 3]
    assert [r["epoch"] for r in records if r["kind"] == "val"] == [0]
    assert yaml.safe_load((run / "config.yaml").read_text())["data"]["root"] == str(moved)
    last = load_checkpoint(run / "checkpoints" / "last.pt")
    assert last["step"] == 3 and "validation_pending" not in last["metrics"]
    assert (run / "checkpoints" / "best.pt").is_file()


def test_a_run_that_stopped_before_its_first_checkpoint_says_how_to_resume_or_remove_it(
    tiny_tree, tmp_path, capsys
):
    run = tmp_path / "run"
    save_yaml(resolve(load_experiment(TINY, [f"data.root={tiny_tree}"])), run / "config.yaml")
    (run / "metrics.jsonl").write_text('{"kind": "train", "step": 1, "loss": 1.0}\n')
    before = folder_state(run)
    assert main(["train", TINY, "--set", f"data.root={tiny_tree}", "--out", str(run)]) == 2
    err = capsys.readouterr().err
    assert "stopped before its first checkpoint" in err and f"--resume {run}" in err and f"rm -r {run}" in err
    assert folder_state(run) == before


# -- 9. two runs in one folder -----------------------------------------------------------------------------
@pytest.mark.slow
def test_a_second_run_is_refused_while_the_first_holds_the_folder_and_not_after_it_was_killed(
    tiny_tree, tmp_path, capsys
):
    run = tmp_path / "run"
    settings = [
        "--set",
        f"data.root={tiny_tree}",
        "--set",
        "train.max_steps=3",
        "--set",
        "train.val_every_epochs=0",
    ]
    log = open(tmp_path / "first.log", "w")  # noqa: SIM115 - the child writes to it
    first = subprocess.Popen(
        [sys.executable, "-m", "evstereo", "train", TINY, *settings, "--out", str(run)],
        stdout=log,
        stderr=log,
    )
    try:
        deadline = time.monotonic() + 300
        lock = run / ".lock"
        config = run / "config.yaml"  # written under the lock
        while not (config.is_file() and lock.read_text().strip() == str(first.pid)):
            assert first.poll() is None, (tmp_path / "first.log").read_text()[-2000:]
            assert time.monotonic() < deadline, "the first run did not take the lock in time"
            time.sleep(0.02)
        os.kill(first.pid, signal.SIGSTOP)  # it keeps the lock, frozen wherever it was
        assert main(["train", "--resume", str(run)]) == 2
        err = capsys.readouterr().err
        assert (
            f"{run} is in use by another evstereo train (PID {first.pid})" in err and "Traceback" not in err
        )
    finally:
        first.kill()
        first.wait()
        log.close()
    leftover = run / "checkpoints" / ".last.pt.k1ll3d00.pt"  # what a SIGKILL during a write leaves
    leftover.parent.mkdir(exist_ok=True)
    leftover.write_bytes(b"")
    assert main(["train", "--resume", str(run)]) == 0
    assert not leftover.exists()
    assert [r["step"] for r in read_metrics(run / "metrics.jsonl") if r["kind"] == "train"] == [1, 2, 3]
    assert load_checkpoint(run / "checkpoints" / "last.pt")["step"] == 3


# -- 10. synth --force and killed generations ----------------------------------------------------------------
SMALL_SYNTH = ["--preset", "tiny", "--workers", "1", "--quiet", "--set", "dataset.num_train_sequences=1"]


def test_synth_force_replaces_only_a_folder_that_holds_nothing_but_a_generation(tmp_path, capsys):
    out = tmp_path / "data"
    args = ["synth", *SMALL_SYNTH, "--out", str(out)]
    assert main(args) == 0
    # (a file of the user's, the entry the refusal names and that the user then removes)
    extras = [
        ("notes.txt", "notes.txt"),
        ("runs/demo/last.pt", "runs"),
        ("train/synth_planes_train_00/notes.txt", "train/synth_planes_train_00/notes.txt"),
        ("test/synth_planes_test_99/events.h5", "test/synth_planes_test_99"),
    ]
    for extra, named in extras:
        (out / extra).parent.mkdir(parents=True, exist_ok=True)
        (out / extra).write_text("mine")
        before = folder_state(out)
        assert main([*args, "--force", "--seed", "1"]) == 2
        err = capsys.readouterr().err
        assert f"refusing to replace {out}: it holds {named}, which no generation wrote" in err
        assert folder_state(out) == before
        shutil.rmtree(out / named) if (out / named).is_dir() else (out / named).unlink()
    assert main([*args, "--force", "--seed", "1"]) == 0
    assert yaml.safe_load((out / "meta.yaml").read_text())["seed"] == 1


def _children(pid: int) -> set[int]:
    found = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.add(int(stat.parent.name))
    return found


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc to find worker processes")
def test_a_killed_synth_leaves_no_workers_and_the_next_run_removes_its_partial_folder(tmp_path):
    out = tmp_path / "data"
    long_run = ["--set", "dataset.frames_per_sequence=400", "--set", "dataset.num_test_sequences=2"]
    command = [sys.executable, "-m", "evstereo", "synth", "--preset", "tiny", "--workers", "2", "--quiet"]
    parent = subprocess.Popen([*command, *long_run, "--out", str(out)])
    deadline = time.monotonic() + 300
    while len(_children(parent.pid)) < 3 or not list(tmp_path.glob(".data.partial-*")):
        assert parent.poll() is None and time.monotonic() < deadline, (
            "the generation ended before its workers ran"
        )
        time.sleep(0.05)
    time.sleep(1.0)  # the two workers (and multiprocessing's resource tracker) are at work
    workers = _children(parent.pid)
    parent.kill()
    parent.wait()
    deadline = time.monotonic() + 20
    while any(_running(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_running(pid) for pid in workers), "workers outlived their killed parent"
    assert list(tmp_path.glob(".data.partial-*")) and not out.exists()
    assert main(["synth", *SMALL_SYNTH, "--out", str(out)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data"]


# -- numba's cache when the package folder cannot be written ----------------------------------------------------
def test_the_package_imports_and_caches_when_its_folder_and_home_are_not_writable(tmp_path):
    site = tmp_path / "site"
    package = Path(
        shutil.copytree(
            REPO_ROOT / "src" / "evstereo", site / "evstereo", ignore=shutil.ignore_patterns("__pycache__")
        )
    )
    for folder in [package, *(p for p in package.rglob("*") if p.is_dir())]:
        (folder / "__pycache__").write_text("")  # no cache folder can be made here, even by root
    not_a_folder = tmp_path / "a_file"
    not_a_folder.write_text("")
    (tmp_path / "tmp").mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME")}
    env.update(PYTHONPATH=str(site), HOME=str(not_a_folder / "home"), TMPDIR=str(tmp_path / "tmp"))
    code = (
        "import numpy as np, numba, evstereo\n"
        "from evstereo.events import representations\n"
        "representations._last_index_numba(np.zeros(3, np.uint16), np.zeros(3, np.uint16), 4, 16)\n"
        "print(evstereo.__file__)\n"
        "print(numba.config.CACHE_DIR)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600, cwd=tmp_path
    )
    assert result.returncode == 0, result.stderr[-3000:]
    imported, cache = result.stdout.split()[-2:]
    assert Path(imported).is_relative_to(site)
    assert Path(cache).parent == tmp_path / "tmp" and any(Path(cache).rglob("*.nbi"))


class _RunsWhenUnpickled:
    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return open, (str(self.marker), "w")


@pytest.mark.slow
def test_a_numba_cache_folder_planted_by_another_user_is_never_read(tmp_path):
    """Another user creates the fixed-name cache folder in the shared temporary directory first and
    plants index files that run code when unpickled: evstereo must use a private folder instead."""
    site = tmp_path / "site"
    package = Path(
        shutil.copytree(
            REPO_ROOT / "src" / "evstereo", site / "evstereo", ignore=shutil.ignore_patterns("__pycache__")
        )
    )
    for folder in [package, *(p for p in package.rglob("*") if p.is_dir())]:
        (folder / "__pycache__").write_text("")
    not_a_folder = tmp_path / "a_file"
    not_a_folder.write_text("")
    shared_tmp = tmp_path / "tmp"
    shared_tmp.mkdir()
    shared_tmp.chmod(0o1777)  # a shared temporary directory: sticky, writable by all
    planted = shared_tmp / f"evstereo-numba-cache-{os.getuid()}"
    env = {k: v for k, v in os.environ.items() if k not in ("XDG_CACHE_HOME",)}
    env.update(PYTHONPATH=str(site), HOME=str(not_a_folder / "home"), TMPDIR=str(shared_tmp))
    code = (
        "import numpy as np, numba, evstereo\n"
        "from evstereo.events import representations\n"
        "representations._last_index_numba(np.zeros(3, np.uint16), np.zeros(3, np.uint16), 4, 16)\n"
        "print(numba.config.CACHE_DIR)\n"
    )
    # The attacker's preparation: a real numba cache of the same kernel, made in that folder ...
    prepared = subprocess.run(
        [sys.executable, "-c", code],
        env={**env, "NUMBA_CACHE_DIR": str(planted)},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert prepared.returncode == 0, prepared.stderr[-3000:]
    index_files = list(planted.rglob("*.nbi"))
    assert index_files
    marker = tmp_path / "code_ran"
    for index in index_files:  # ... whose index files now run code when numba unpickles them
        index.write_bytes(pickle.dumps(_RunsWhenUnpickled(marker)))
    for path in [planted, *planted.rglob("*")]:
        path.chmod(0o777 if path.is_dir() else 0o666)
        if os.getuid() == 0:
            os.chown(path, 65534, 65534)  # owned by another user
    env.pop("NUMBA_CACHE_DIR", None)
    result = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600, cwd=tmp_path
    )
    assert result.returncode == 0, result.stderr[-3000:]
    cache = Path(result.stdout.split()[-1])
    assert not marker.exists(), "code planted in the shared cache folder ran"
    assert cache != planted and cache.parent == shared_tmp
    assert stat_module.S_IMODE(cache.stat().st_mode) == 0o700 and any(cache.rglob("*.nbi"))

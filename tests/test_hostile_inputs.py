"""A table of bad inputs, walked through every ``evstereo`` command in this process.

For every case: a non-zero exit, exactly one error line that names the file, field or value, no
Python traceback, and no new or changed file anywhere (the case's output folder, the shared bad
inputs, the data set). The cases run the real entry point, ``evstereo.cli.main(argv)``, on real
files: empty, random, truncated and unsorted event files, a checkpoint that would run code, a run
folder locked by another process.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from conftest import REPO_ROOT, folder_state, random_events, swap_neighbours_in_one_millisecond
from evstereo.cli import main
from evstereo.config import save_yaml
from evstereo.events import write_npz
from evstereo.experiment.config import load_experiment
from evstereo.training.trainer import resolve

TINY = str(REPO_ROOT / "configs" / "tiny.yaml")
NO_CUDA = pytest.mark.skipif(torch.cuda.is_available(), reason="asks for CUDA where there is none")


class _CreatesAFileWhenUnpickled:
    def __init__(self, path: Path):
        self.path = path

    def __reduce__(self):
        return open, (str(self.path), "w")


@dataclass(frozen=True)
class Inputs:
    """The bad inputs of the table (shared, never changed) and the good ones they are mixed with."""

    bad: Path
    tree: Path
    checkpoint: Path
    locked_run: Path
    holder_pid: int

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
    try:
        assert holder.stdout.readline().strip() == "locked"
        yield Inputs(bad, tiny_tree, untrained_checkpoint, locked_run, holder.pid)
    finally:
        holder.kill()
        holder.wait()


@dataclass(frozen=True)
class Case:
    """``argv(inputs, out)`` must fail with one error line holding ``expect(inputs, out)``."""

    argv: Callable[[Inputs, Path], list[str]]
    expect: Callable[[Inputs, Path], str]


def case(id: str, argv, expect, marks=()):
    expect_fn = expect if callable(expect) else (lambda i, o, text=expect: text)
    return pytest.param(Case(argv, expect_fn), id=id, marks=marks)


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
    case("evaluate-random-checkpoint", lambda i, o: evaluate(i, o, checkpoint=i.random__pt), lambda i, o: f"{i.random__pt}: not a readable checkpoint"),
    case("evaluate-out-under-a-file", lambda i, o: evaluate(i, o, "--out", str(Path(i.a_file) / "e")), lambda i, o: f"{i.a_file}: cannot write"),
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
    case("predict-zero-sensor", lambda i, o: predict(i, o, "--sensor-size", "0", "0"), "--sensor-size must be two positive numbers (height width), got 0 0"),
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
    case("predict-zero-threads", lambda i, o: predict(i, o, "--threads", "0"), "--threads must be >= 1, got 0"),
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
    case("export-weights-with-a-size", lambda i, o: ["export", str(i.checkpoint), "--weights", str(o / "w.pt"), "--height", "48"], "--height, --width and --dynamic are ONNX options"),
    case("export-weights-code-in-checkpoint", lambda i, o: ["export", i.evil__pt, "--weights", str(o / "w.pt")], "refused: it holds the Python object"),
    case("evaluate-unknown-model-name", lambda i, o: evaluate(i, o, checkpoint="small"), "checkpoint not found: small (not a file, nor a shipped model"),
    # demo: checked before any data is generated
    case("demo-zero-minutes", lambda i, o: ["demo", "--minutes", "0", "--out", str(o / "demo")], "--minutes must be a positive number of minutes, got 0"),
    case("demo-negative-minutes", lambda i, o: ["demo", "--minutes", "-3", "--out", str(o / "demo")], "got -3"),
    case("demo-nan-minutes", lambda i, o: ["demo", "--minutes", "nan", "--out", str(o / "demo")], "got nan"),
    case("demo-unknown-device", lambda i, o: ["demo", "--device", "banana", "--out", str(o / "demo")], "unknown device 'banana'"),
    case("demo-infinite-lr", lambda i, o: ["demo", "--preset", "tiny", "--set", "optim.lr=.inf", "--out", str(o / "demo")], "optim.lr: must be a finite number"),
]  # fmt: skip


def run_main(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's own errors
        return exc.code if isinstance(exc.code, int) else 1


@pytest.mark.parametrize("bad", CASES)
def test_bad_input_fails_with_one_clear_line_and_changes_nothing(bad: Case, inputs: Inputs, tmp_path, capsys):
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
    assert [folder_state(folder) for folder in watched] == before
    assert not (inputs.bad / "created_by_evil_pt").exists()


def test_the_table_covers_every_command():
    from evstereo.cli import build_parser

    commands = set(build_parser()._subparsers._group_actions[0].choices)
    covered = {param.id.split("-")[0] for param in CASES}
    assert commands <= covered and len(CASES) >= 40

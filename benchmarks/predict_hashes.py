"""SHA-256 of everything ``evstereo predict``, ``--follow`` and ``StereoStream`` write, to tell that a
change kept predictions bit-identical.

Runs the shipped ``small-synthetic`` weights on the ``tiny`` synthetic preset (generated once into
``WORK/data``, seed 0, and reused by later runs) and, when the real fixtures are found, on the real
Gen3 recording (``events.h5`` and ``.raw``) with the DSEC calibration; ``--follow`` on ``.raw``
copies of finished files; the stream fed with packets of the tiny sequence (its frames saved as
``.npy``); ``predict --onnx`` when onnxruntime is installed. Prints one JSON object, output file ->
SHA-256, and writes it to ``--json``. Run it before and after a change and compare the files::

    python benchmarks/predict_hashes.py --work /tmp/hashes --json before.json
    python benchmarks/predict_hashes.py --work /tmp/hashes --json after.json
    cmp before.json after.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
from pathlib import Path

import numpy as np

from evstereo.cli import main
from evstereo.events import Events, read_events
from evstereo.stream import StereoStream
from evstereo.synthetic import generate

#: The real data fixtures: ``$EVSTEREO_SHARED_DATA`` or ``../shared/data`` beside the repository.
SHARED = Path(os.environ.get("EVSTEREO_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
SEQUENCE = "synth_planes_test_00"
CAMERAS = ("left", "right")


def evt2_bytes(events: Events) -> bytes:
    """``events`` as a Prophesee EVT 2.0 file of their sensor size."""
    header = f"% evt 2.0\n% geometry {events.width}x{events.height}\n% end\n".encode()
    words = []
    high = None
    for x, y, t, p in zip(events.x.tolist(), events.y.tolist(), events.t.tolist(), events.p.tolist()):
        if t >> 6 != high:
            high = t >> 6
            words.append((0x8 << 28) | (high & 0x0FFFFFFF))
        words.append((p << 28) | ((t & 0x3F) << 22) | (x << 11) | y)
    return header + np.array(words, dtype="<u4").tobytes()


def run_cli(arguments: list[str]) -> None:
    code = main([str(a) for a in arguments])
    if code != 0:
        raise SystemExit(f"evstereo {' '.join(map(str, arguments))} exited with {code}")


def stream_frames(folder: Path, events: list[Path], maps: list[Path], calibration: Path) -> None:
    """The stream's frames of the tiny sequence, pushed in 25 packets per camera, as .npy files."""
    stream = StereoStream.from_checkpoint(
        "small-synthetic", rate_hz=40.0, rectify_maps=maps, calibration=calibration
    )
    recorded = [read_events(path, 48, 64) for path in events]
    cuts = [np.linspace(0, len(e), 26).astype(int) for e in recorded]
    folder.mkdir(parents=True)
    for number in range(25):
        for camera, camera_events, bounds in zip(CAMERAS, recorded, cuts):
            for frame in stream.push(camera, camera_events[bounds[number] : bounds[number + 1]]):
                np.save(folder / f"disparity_{frame.index:06d}_{frame.timestamp_us}.npy", frame.disparity)
                np.save(folder / f"depth_{frame.index:06d}.npy", frame.depth)


def onnx_available() -> bool:
    try:
        import onnxruntime  # noqa: F401
        import onnxscript  # noqa: F401
    except ImportError:
        return False
    return True


def produce(work: Path) -> Path:
    """Every output under ``work/out`` (replaced); the data under ``work/data`` (made once)."""
    data, out = work / "data", work / "out"
    if not (data / "tiny").is_dir():
        generate("tiny", data / "tiny", seed=0, workers=1, progress=False)
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    folder = data / "tiny" / "test" / SEQUENCE
    events = [folder / "events" / camera / "events.h5" for camera in CAMERAS]
    maps = [path.parent / "rectify_map.h5" for path in events]
    calibration = folder / "calibration" / "cam_to_cam.yaml"
    raws = [work / "raw" / f"{camera}.raw" for camera in CAMERAS]
    raws[0].parent.mkdir(exist_ok=True)
    for path, raw in zip(events, raws):
        raw.write_bytes(evt2_bytes(read_events(path, 48, 64)))

    model = "small-synthetic"
    run_cli(
        ["predict", model, *events, "--out", out / "tiny_rate", "--rate", "40", "--calibration", calibration]
    )
    run_cli(["predict", model, *events, "--out", out / "tiny_time", "--window", "time", "--window-us", "60000",
             "--timestamps", "28193560000", "28193650000", "28193790000"])  # fmt: skip
    run_cli(["predict", model, *events, "--out", out / "tiny_count", "--num-events", "2000", "--rate", "20",
             "--rectify-maps", *maps])  # fmt: skip
    run_cli(["predict", model, *raws, "--out", out / "tiny_raw", "--rate", "40", "--rectify-maps", *maps,
             "--calibration", calibration])  # fmt: skip
    run_cli(["predict", model, *raws, "--out", out / "tiny_follow", "--rate", "40", "--rectify-maps", *maps,
             "--calibration", calibration, "--follow", "--follow-idle", "1"])  # fmt: skip
    stream_frames(out / "tiny_stream", events, maps, calibration)
    if onnx_available():
        graph = work / "small_48x64.onnx"
        if not graph.is_file():
            run_cli(["export", model, "--onnx", graph, "--height", "48", "--width", "64"])
        run_cli(["predict", model, *events, "--out", out / "tiny_onnx", "--rate", "20", "--onnx", graph])
    if SHARED.is_dir():
        real = SHARED / "real_gen3_vga"
        real_maps = [SHARED / "dsec_calibration" / f"rectify_map_{camera}.h5" for camera in CAMERAS]
        real_calibration = SHARED / "dsec_calibration" / "cam_to_cam.yaml"
        run_cli(["predict", model, real / "events.h5", real / "events.h5", "--out", out / "real_h5",
                 "--rectify-maps", *real_maps, "--calibration", real_calibration, "--num-events", "100000",
                 "--rate", "40"])  # fmt: skip
        run_cli(["predict", model, real / "recording.evt2.raw", real / "recording.evt2.raw", "--out",
                 out / "real_raw", "--calibration", real_calibration, "--window", "time", "--window-us",
                 "20000", "--rate", "30"])  # fmt: skip
        run_cli(["predict", model, real / "recording.evt2.raw", real / "recording.evt2.raw", "--out",
                 out / "real_follow", "--rectify-maps", *real_maps, "--num-events", "100000", "--rate", "40",
                 "--follow", "--follow-idle", "1"])  # fmt: skip
    return out


def sha256_of_files(folder: Path) -> dict[str, str]:
    return {
        str(path.relative_to(folder)): hashlib.sha256(path.read_bytes()).hexdigest()
        for path in sorted(folder.rglob("*"))
        if path.is_file()
    }


def main_() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, required=True, help="working folder (data kept, out replaced)")
    parser.add_argument("--json", type=Path, required=True, help="where to write the hashes")
    args = parser.parse_args()
    hashes = sha256_of_files(produce(args.work))
    text = json.dumps(hashes, indent=1, sort_keys=True)
    args.json.write_text(text + "\n")
    print(text)
    print(f"{len(hashes)} files")


if __name__ == "__main__":
    main_()

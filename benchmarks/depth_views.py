"""The pictures of docs/engine.md, "Seeing the depth": made from what the commands write.

Runs ``evstereo predict small-synthetic`` on the real Gen3 recording (the same file as both
cameras: the fixture is not stereo, so the depth is no measurement of that scene, only a check of
the units) with the DSEC calibration, ``--video`` and ``--pointcloud``; then saves one frame of the
video as OpenCV reads it back and renders the first PLY point cloud, read back with plyfile, from
above and behind the camera.

    python benchmarks/depth_views.py [--out docs/images]

Needs the real data fixtures (``$EVSTEREO_SHARED_DATA`` or ``../shared/data``) and plyfile.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import plyfile  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("EVSTEREO_SHARED_DATA", REPO.parent / "shared" / "data"))


def render_cloud(ply: Path, picture: Path, points_shown: int = 60_000) -> None:
    """An oblique view of the PLY's points in their own colours (x right, y down, z forward)."""
    vertex = plyfile.PlyData.read(str(ply))["vertex"]
    xyz = np.stack([vertex[a] for a in "xyz"], 1)
    rgb = np.stack([vertex[c] for c in ("red", "green", "blue")], 1) / 255.0
    keep = np.random.default_rng(0).permutation(len(xyz))[:points_shown]
    xyz, rgb = xyz[keep], rgb[keep]
    fig = plt.figure(figsize=(8, 5.5))
    ax = fig.add_subplot(projection="3d")
    # Plotted as (x, z, -y): the camera looks along the second axis, up is up.
    ax.scatter(xyz[:, 0], xyz[:, 2], -xyz[:, 1], c=rgb, s=0.3, depthshade=False)
    ax.scatter([0], [0], [0], c="black", s=30, marker="^")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z, forward (m)")
    ax.set_zlabel("-y, up (m)")
    ax.view_init(elev=22, azim=-62)
    ax.set_title(f"{ply.name}: {len(vertex.data):,} points (black: the left camera)", fontsize=10)
    fig.tight_layout()
    fig.savefig(picture, dpi=110)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "images")
    args = parser.parse_args()
    events = SHARED / "real_gen3_vga" / "events.h5"
    calibration = SHARED / "dsec_calibration" / "cam_to_cam.yaml"
    if not events.is_file():
        print(f"real data fixtures not found at {SHARED} (set EVSTEREO_SHARED_DATA)", file=sys.stderr)
        return 1
    with tempfile.TemporaryDirectory() as work:
        work = Path(work)
        video = work / "depth.mp4"
        command = [sys.executable, "-m", "evstereo", "predict", "small-synthetic", str(events), str(events)]
        command += ["--calibration", str(calibration), "--rate", "50", "--out", str(work / "pred")]
        command += ["--video", str(video), "--pointcloud", "--quiet"]
        print(" ".join(command[1:]))
        subprocess.run(command, check=True, env={**os.environ, "PYTHONPATH": str(REPO / "src")})
        capture = cv2.VideoCapture(str(video))
        frames = []
        while True:
            ok, frame = capture.read()
            if not ok:
                break
            frames.append(frame)
        print(f"video: {len(frames)} frames of {frames[0].shape[1]}x{frames[0].shape[0]}")
        args.out.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(args.out / "predict_video_frame.png"), frames[len(frames) // 2])
        render_cloud(
            sorted((work / "pred" / "pointcloud").glob("*.ply"))[0], args.out / "predict_pointcloud.png"
        )
    print(f"written: {args.out / 'predict_video_frame.png'}, {args.out / 'predict_pointcloud.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark: the DSEC data pipeline at 480x640 with N_e = 5,000,000: samples/s from the raw event
files and from the cache, with 0 and 2 DataLoader workers, through the loader training uses
(``evstereo.data.make_loader``), and where the time of a raw sample goes.

Two trees, both in the DSEC layout:

* ``random`` (built here): one sequence whose cameras hold enough uniformly random events that every
  window holds the full 5,000,000, rectified with the real DSEC maps of the real-data fixtures (``$EVSTEREO_SHARED_DATA``,
  by default ``../shared/data`` beside the repository; or a
  distorted map when they are absent) - the load of real DSEC.
* ``synthetic``: the ``dsec`` preset of ``evstereo.synthetic`` (identity rectify maps); its windows
  hold as many events as its sequences have, printed below.

    python benchmarks/bench_data.py [--source random synthetic] [--frames 12] [--repeats 3] [--workdir DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Subset

from common import machine_description, shared_data_dir
from evstereo.data import DataConfig, DsecStereo, expand_mes_batch, layout, make_loader, preprocess
from evstereo.data.representation import camera_representation, decode_mes
from evstereo.data.transforms import augment, pad_frame
from evstereo.disparity_io import write_disparity_png
from evstereo.events import (
    Events,
    identity_rectify_map,
    load_rectify_map,
    rectify_events,
    write_dsec_events,
    write_rectify_map,
)

HEIGHT, WIDTH = 480, 640
NUM_EVENTS = 5_000_000
EVENT_RATE_PER_S = 5_000_000  # per camera; real DSEC driving is of this order
FRAME_US = 100_000
T0_US = 10**9
SHARED_MAPS = shared_data_dir() / "dsec_calibration"


def rectify_map(side: str) -> tuple[np.ndarray, str]:
    path = SHARED_MAPS / f"rectify_map_{side}.h5"
    if path.is_file():
        return load_rectify_map(path), "the real DSEC rectify maps"
    grid = identity_rectify_map(HEIGHT, WIDTH)
    centre = np.array([WIDTH / 2, HEIGHT / 2], np.float32)
    radius2 = ((grid - centre) ** 2).sum(-1, keepdims=True) / (WIDTH / 2) ** 2
    return (centre + (grid - centre) * (1 + 0.05 * radius2)).astype(np.float32), "a radially distorted map"


def build_random_tree(root: Path, frames: int) -> str:
    """One training sequence with ``frames`` usable frames, each window holding NUM_EVENTS events."""
    directory = layout.sequence_path(root, "train", "zurich_city_00_a")
    duration_us = (NUM_EVENTS * 1_000_000) // EVENT_RATE_PER_S + (frames + 1) * FRAME_US
    n = duration_us * EVENT_RATE_PER_S // 1_000_000
    rng = np.random.default_rng(0)
    for side in layout.CAMERAS:
        t = np.sort(rng.integers(T0_US, T0_US + duration_us, n)).astype(np.int64)
        events = Events.from_arrays(
            rng.integers(0, WIDTH, n).astype(np.uint16),
            rng.integers(0, HEIGHT, n).astype(np.uint16),
            t,
            rng.integers(0, 2, n).astype(np.uint8),
            HEIGHT,
            WIDTH,
        )
        write_dsec_events(layout.events_path(directory, side), events, t_offset=T0_US)
        rect, source = rectify_map(side)
        write_rectify_map(layout.rectify_map_path(directory, side), rect)
    # Ground truth only where the windows are full; the frames before are not in the file.
    first = T0_US + duration_us - frames * FRAME_US
    timestamps = first + FRAME_US * np.arange(frames)
    disparity = rng.uniform(1, 100, (HEIGHT, WIDTH))
    for i in range(frames):
        write_disparity_png(layout.disparity_path(directory, layout.file_index(i)), disparity)
    layout.timestamps_path(directory).write_text("\n".join(map(str, timestamps)) + "\n")
    return f"{n:,} random events per camera over {duration_us / 1e6:.2f} s, {source}"


def samples_per_second(
    dataset, batch_size: int, workers: int, min_samples: int, repeats: int
) -> tuple[float, float]:
    """(median, best) rate over ``repeats`` timed passes of at least ``min_samples`` samples, after
    one warm-up pass, through the loader training uses (``make_loader``: a shuffled order, workers
    started for every pass as for every epoch); the data set is repeated to fill whole batches.
    Batches of a ``compact_mes`` data set are expanded to float32 stacks in this process, as a
    training loop would."""
    repeated = Subset(dataset, [i % len(dataset) for i in range(max(len(dataset), 4 * batch_size))])
    order = torch.randperm(len(repeated), generator=torch.Generator().manual_seed(0)).tolist()
    loader = make_loader(repeated, batch_size, order, num_workers=workers)
    passes = max(1, -(-min_samples // (len(loader) * batch_size)))
    for _ in loader:  # starts the workers, compiles, fills the page cache
        pass
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        count = 0
        for _ in range(passes):
            for batch in loader:
                if dataset.compact_mes:
                    batch = expand_mes_batch(batch, dataset.config.representation.num_channels)
                count += batch["left_mes"].shape[0]
        rates.append(count / (time.perf_counter() - start))
    return statistics.median(rates), max(rates)


def cpu_ms_per_sample(dataset, samples: int) -> float:
    """CPU time of ``dataset[i]`` in this process, milliseconds (not inflated by other users' load)."""
    dataset[0]
    start = time.process_time()
    for i in range(samples):
        dataset[i % len(dataset)]
    return 1000 * (time.process_time() - start) / samples


def stage_profile(dataset: DsecStereo, repeats: int) -> dict[str, float]:
    """Milliseconds per sample of each stage of the raw path (median over frames and repeats)."""
    sequence = dataset.sequences[0]
    config = dataset.config.representation
    cameras = layout.CAMERAS
    maps = [load_rectify_map(layout.rectify_map_path(sequence.directory, c)) for c in cameras]
    stages = {
        name: []
        for name in ("h5 read + decompress", "clip", "rectify", "rectify (event core)", "MES + motion")
    }
    stages |= {"ground-truth PNG": [], "crop + flip + pad + expand MES": []}
    for index in range(min(len(sequence), 4)):
        t = int(sequence.timestamps[index])
        for _ in range(repeats):
            start = time.perf_counter()
            raw = [sequence.source.sources[c].read_newest(config.num_events, t) for c in cameras]
            stages["h5 read + decompress"].append(time.perf_counter() - start)
            start = time.perf_counter()
            lo = max(int(e.t[0]) for e in raw)
            hi = min(int(e.t[-1]) for e in raw) + 1
            clipped = [e.time_window(lo, hi) for e in raw]
            stages["clip"].append(time.perf_counter() - start)
            start = time.perf_counter()
            rectified = [sequence.source.lookups[c].apply(e) for c, e in zip(cameras, clipped)]
            stages["rectify"].append(time.perf_counter() - start)
            start = time.perf_counter()
            for e, m in zip(clipped, maps):
                rectify_events(e, m)
            stages["rectify (event core)"].append(time.perf_counter() - start)
            start = time.perf_counter()
            reps = [camera_representation(e, sequence.height, sequence.width, config) for e in rectified]
            stages["MES + motion"].append(time.perf_counter() - start)
            start = time.perf_counter()
            disparity = sequence.disparity(index)
            stages["ground-truth PNG"].append(time.perf_counter() - start)
            start = time.perf_counter()
            frame = {"left_code": reps[0][0], "right_code": reps[1][0], "left_motion": reps[0][1]}
            frame |= {"right_motion": reps[1][1], "disparity": disparity}
            tensors, _ = pad_frame(augment(frame, dataset.config.crop, 0.5), dataset.config.pad_multiple or 1)
            for side in cameras:
                decode_mes(tensors[f"{side}_code"].numpy(), config.num_channels)
            stages["crop + flip + pad + expand MES"].append(time.perf_counter() - start)
    return {name: 1000 * statistics.median(times) for name, times in stages.items()}


def bench_tree(name: str, root: Path, description: str, args, cache_dir: Path) -> list[str]:
    config = DataConfig(root=str(root), train_split="train", val_split="", test_split="", cache_dir="")
    raw = DsecStereo.from_config(config, "train", augment=True)
    windows = [raw.frame_representation(i) for i in range(len(raw))]
    left_counts = [w.left_events for w in windows]
    lines = [
        f"### tree `{name}`: {description}",
        f"{len(raw)} frames; events per window after clipping and rectification: "
        f"left {min(left_counts):,}-{max(left_counts):,}, right "
        f"{min(w.right_events for w in windows):,}-{max(w.right_events for w in windows):,}",
        "",
        "raw path, ms per sample (2 cameras), one process:",
    ]
    for stage, ms in stage_profile(raw, args.repeats).items():
        lines.append(f"  {stage:32s} {ms:8.1f}")
    lines.append(f"  {'CPU time of one sample':32s} {cpu_ms_per_sample(raw, 4):8.1f}")
    lines.append("")
    lines.append("| source | mode | workers | batch | samples/s, median (best) |")
    lines.append("|---|---|---|---|---|")
    for workers in (0, 2):
        median, best = samples_per_second(raw, 2, workers, len(raw), args.repeats)
        lines.append(f"| raw h5 | train (crop 432x576 + flip) | {workers} | 2 | {median:.2f} ({best:.2f}) |")
    cached_config = dataclasses.replace(config, cache_dir=str(cache_dir))
    start = time.perf_counter()
    report = preprocess(cached_config, ["train"], workers=2, progress=False)
    preprocess_rate = report.written / (time.perf_counter() - start)
    cpu_ms = {}
    modes = (
        (True, False, "train (crop 432x576 + flip)", 16),
        (True, True, "train, compact MES expanded after the loader", 16),
        (False, False, "eval (480x648 padded)", 4),
    )
    for augment_mode, compact, mode, batch in modes:
        cached = DsecStereo.from_config(cached_config, "train", augment_mode, compact)
        assert cached.cached_frames == len(cached)
        cpu_ms[mode] = cpu_ms_per_sample(cached, 32)
        for workers in (0, 2):
            median, best = samples_per_second(cached, batch, workers, 192, args.repeats)
            lines.append(f"| cache | {mode} | {workers} | {batch} | {median:.1f} ({best:.1f}) |")
    size = sum(p.stat().st_size for p in cache_dir.rglob("*.npz")) / report.written / 1e6
    lines += [""] + [f"CPU time of one cached sample, {mode}: {ms:.1f} ms" for mode, ms in cpu_ms.items()]
    lines += [
        f"evstereo preprocess, 2 workers: {preprocess_rate:.2f} frames/s; {size:.2f} MB per cached frame",
        f"load average (5 min, this benchmark included): {os.getloadavg()[1]:.1f} on {os.cpu_count()} cores",
    ]
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--source", nargs="+", choices=("random", "synthetic"), default=["random", "synthetic"]
    )
    parser.add_argument("--frames", type=int, default=12, help="frames of the random tree")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--workdir", type=Path, help="where to build the trees (default: a temporary folder)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory(dir=args.workdir) as tmp:
        work = Path(tmp)
        lines = [f"machine: {machine_description()}", f"N_e = {NUM_EVENTS:,}, L = 10, tau = 50 ms", ""]
        for source in args.source:
            root = work / source
            if source == "random":
                start = time.perf_counter()
                description = build_random_tree(root, args.frames)
                description += f" (written in {time.perf_counter() - start:.0f} s)"
            else:
                try:
                    import evstereo.synthetic as synthetic
                except ImportError:
                    lines.append("tree `synthetic`: evstereo.synthetic is not installed; skipped")
                    continue
                start = time.perf_counter()
                synthetic.generate("dsec", root, seed=0, progress=False)
                description = (
                    f"synthetic `dsec` preset, seed 0 (generated in {time.perf_counter() - start:.0f} s)"
                )
            lines += bench_tree(source, root, description, args, work / f"cache_{source}")
            lines.append("")
            print("\n".join(lines), flush=True)
            lines = []


if __name__ == "__main__":
    main()

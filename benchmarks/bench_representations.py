"""Benchmark: MES (L = 10) + motion confidence map from 5,000,000 events at 480x640, and EVT2 decoding.

Compares, in the same run, the package's one-pass representation (numba and numpy backends) with a
straightforward L-pass "last write wins" reference (one fancy-index assignment per channel).

    python benchmarks/bench_representations.py [--events 5000000] [--repeats 7]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from common import machine_description, median_time
from evstereo.events import Events, mes_and_motion, read_evt2


def random_window(n: int, height: int, width: int, seed: int = 0) -> Events:
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, 200_000, n)).astype(np.int64)
    return Events.from_arrays(
        rng.integers(0, width, n).astype(np.uint16),
        rng.integers(0, height, n).astype(np.uint16),
        t,
        rng.integers(0, 2, n).astype(np.uint8),
        height,
        width,
    )


def l_pass_reference(events: Events, height: int, width: int, num_channels: int, tau_us: float):
    """One pass per channel over its newest N / 2**l events; the last write of a pixel wins."""
    n = len(events)
    polarity = events.p.astype(np.float32) * 2 - 1
    mes = np.zeros((num_channels, height, width), np.float32)
    for level in range(num_channels):
        start = n - (n >> level)
        mes[level, events.y[start:], events.x[start:]] = polarity[start:]
    t_last = np.full((height, width), -1, np.int64)
    t_last[events.y, events.x] = events.t
    motion = np.where(t_last >= 0, np.exp(-(events.t[-1] - t_last) / tau_us), 0.0).astype(np.float32)
    return mes, motion[None]


def encode_evt2(events: Events) -> bytes:
    """A vectorised EVT 2.0 encoder (one EV_TIME_HIGH word per change of the upper time bits)."""
    high = events.t >> 6
    new_high = np.ones(len(events), bool)
    new_high[1:] = high[1:] != high[:-1]
    cd = (
        (events.p.astype(np.uint32) << 28)
        | ((events.t & 0x3F).astype(np.uint32) << 22)
        | (events.x.astype(np.uint32) << 11)
        | events.y.astype(np.uint32)
    )
    time_high = (np.uint32(0x8) << 28) | (high & 0x0FFFFFFF).astype(np.uint32)
    words = np.empty(len(events) + int(new_high.sum()), np.uint32)
    slots = np.arange(len(events)) + np.cumsum(new_high)
    words[slots] = cd
    words[slots[new_high] - 1] = time_high[new_high]
    return b"% evt 2.0\n% geometry 640x480\n% end\n" + words.astype("<u4").tobytes()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--events", type=int, default=5_000_000)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--channels", type=int, default=10)
    parser.add_argument("--tau-us", type=float, default=50_000.0)
    args = parser.parse_args()
    height, width = 480, 640
    print(machine_description())
    events = random_window(args.events, height, width)
    print(
        f"{args.events:,} random sorted events at {height}x{width}, L = {args.channels}, median of {args.repeats}"
    )

    def ours(backend):
        return lambda: mes_and_motion(events, height, width, args.channels, None, args.tau_us, backend)

    reference = l_pass_reference(events, height, width, args.channels, args.tau_us)
    for backend in ("numba", "numpy"):
        mes, motion = ours(backend)()
        assert np.array_equal(mes, reference[0]), backend
        assert np.allclose(motion, reference[1], rtol=1e-6), backend
    timings = {
        "L-pass reference (numpy)": median_time(
            lambda: l_pass_reference(events, height, width, args.channels, args.tau_us), args.repeats
        ),
        "one pass, numpy backend": median_time(ours("numpy"), args.repeats),
        "one pass, numba backend": median_time(ours("numba"), args.repeats),
    }
    base = timings["L-pass reference (numpy)"]
    print(f"{'MES + motion map':<28} {'ms':>8} {'Mev/s':>8} {'speed-up':>9}")
    for name, seconds in timings.items():
        print(f"{name:<28} {seconds * 1e3:8.1f} {args.events / seconds / 1e6:8.1f} {base / seconds:8.2f}x")

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.raw"
        path.write_bytes(encode_evt2(events))
        assert read_evt2(path).equals(events)
        seconds = median_time(lambda: read_evt2(path), max(3, args.repeats // 2))
        size_mb = path.stat().st_size / 1e6
    print(
        f"EVT2 decode: {args.events:,} events ({size_mb:.0f} MB) in {seconds * 1e3:.0f} ms = "
        f"{args.events / seconds / 1e6:.1f} Mev/s"
    )


if __name__ == "__main__":
    main()

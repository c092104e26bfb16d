"""Cost of the synthetic generator per scene family, against the ``planes`` family and today's code.

For each family it simulates whole sequences of the preset in this process (scene drawing,
rendering, events of both cameras, ground truth), then writes them in the DSEC layout. The figure
that compares across families is the cost per pixel-second of sequence (compute seconds divided by
``width * height * simulated seconds``), as a ratio to the ``planes`` family of the same run and,
with ``--reference DIR``, to a checkout of another version of the package run in a subprocess on
the same sequences (its preset's default world), e.g. the code before the scene families::

    mkdir -p /tmp/before && git archive main src | tar -x -C /tmp/before
    python benchmarks/bench_synthetic.py --reference /tmp/before            # demo, 2 sequences per family
    python benchmarks/bench_synthetic.py --families driving --sequences 1 --frames 11

The machine and its load are printed first: figures from a loaded machine are higher, ratios
measured in one run are what to compare. Reference and families are interleaved, one sequence
each in turn, so that a change of load hits them alike.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time

from common import machine_description
from evstereo.synthetic import FAMILIES, family_rig, get_preset, sequence_jobs, simulate_job, write_sequence
from evstereo.synthetic.generator import GT_INTERVAL_US

_REFERENCE_SCRIPT = """
import json, sys, time
from evstereo.config import apply_overrides
from evstereo.synthetic import get_preset, simulate_job
from evstereo.synthetic.generator import sequence_jobs
preset, index, frames = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
config = apply_overrides(get_preset(preset), [f"dataset.frames_per_sequence={frames}",
    f"dataset.num_train_sequences={index + 1}", "dataset.num_test_sequences=0"])
warm = apply_overrides(get_preset("tiny"), ["dataset.frames_per_sequence=2"])
simulate_job(warm, sequence_jobs(warm)[0], seed=0)
job = sequence_jobs(config)[index]
start = time.perf_counter()
data = simulate_job(config, job, seed=0)
print(json.dumps({"seconds": time.perf_counter() - start, "subframes": int(data.num_subframes)}))
"""


def family_config(preset: str, family: str, sequences: int, frames: int):
    config = get_preset(preset)
    dataset = dataclasses.replace(
        config.dataset, frames_per_sequence=frames, num_train_sequences=sequences, num_test_sequences=0
    )
    return dataclasses.replace(config, families=type(config.families).only(family), dataset=dataset)


def run_family_sequence(preset: str, family: str, index: int, frames: int, folder: str) -> dict:
    """Simulate and write sequence ``index`` of ``family``; seconds of each part."""
    config = family_config(preset, family, index + 1, frames)
    job = sequence_jobs(config)[index]
    start = time.perf_counter()
    data = simulate_job(config, job, seed=0)
    simulate_s = time.perf_counter() - start
    start = time.perf_counter()
    write_sequence(os.path.join(folder, job.name), data, family_rig(config, family))
    return {
        "seconds": simulate_s,
        "write_seconds": time.perf_counter() - start,
        "subframes": int(data.num_subframes),
        "events": int(sum(len(e) for e in data.events.values())),
    }


def run_reference_sequence(reference: str, preset: str, index: int, frames: int) -> dict:
    env = dict(os.environ, PYTHONPATH=os.path.join(reference, "src"))
    output = subprocess.run(
        [sys.executable, "-c", _REFERENCE_SCRIPT, preset, str(index), str(frames)],
        env=env,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return json.loads(output.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="demo", choices=("demo", "dsec", "tiny"))
    parser.add_argument("--families", nargs="+", choices=FAMILIES, default=list(FAMILIES))
    parser.add_argument("--sequences", type=int, default=2, help="sequences per family (default 2)")
    parser.add_argument(
        "--frames", type=int, default=21, help="ground-truth maps per sequence (default 21: 2 s)"
    )
    parser.add_argument("--reference", help="a source checkout (holding src/evstereo) to compare against")
    args = parser.parse_args()
    print(f"machine: {machine_description()}; load {', '.join(f'{v:.2f}' for v in os.getloadavg())}")
    config = get_preset(args.preset)
    duration_s = (args.frames - 1) * GT_INTERVAL_US / 1e6
    pixel_seconds = config.rig.width * config.rig.height * duration_s
    warm = get_preset("tiny")
    warm.dataset.frames_per_sequence = 2
    for family in FAMILIES:  # numba compilation or cache load
        warm.families = type(warm.families).only(family)
        simulate_job(warm, sequence_jobs(warm)[0], seed=0)
    results: dict[str, list[dict]] = {name: [] for name in args.families}
    if args.reference:
        results["reference"] = []
    with tempfile.TemporaryDirectory() as folder:
        for index in range(args.sequences):
            if args.reference:
                results["reference"].append(
                    run_reference_sequence(args.reference, args.preset, index, args.frames)
                )
            for family in args.families:
                results[family].append(run_family_sequence(args.preset, family, index, args.frames, folder))
    cost = {
        name: sum(r["seconds"] for r in runs) / (len(runs) * pixel_seconds) for name, runs in results.items()
    }
    print(
        f"{args.preset} {config.rig.width}x{config.rig.height}, {args.sequences} x {duration_s:.1f} s per row"
    )
    print(
        f"{'':>10} {'s/seq':>7} {'sub-frames/s':>13} {'us/(px s)':>10} {'vs planes':>10} {'vs reference':>13}"
    )
    for name, runs in results.items():
        seconds = sum(r["seconds"] for r in runs) / len(runs)
        subframes = sum(r["subframes"] for r in runs) / (len(runs) * duration_s)
        versus_planes = f"{cost[name] / cost['planes']:.2f}" if "planes" in cost else "-"
        versus_reference = f"{cost[name] / cost['reference']:.2f}" if "reference" in cost else "-"
        print(
            f"{name:>10} {seconds:7.1f} {subframes:13.0f} {1e6 * cost[name]:10.2f} {versus_planes:>10} {versus_reference:>13}"
        )


if __name__ == "__main__":
    main()

"""Helpers shared by the benchmarks: the machine description and robust timing."""

from __future__ import annotations

import os
import statistics
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

from evstereo.system_info import machine_description

__all__ = ["data_provenance", "export_revision", "machine_description", "median_time", "shared_data_dir"]


def shared_data_dir() -> Path:
    """The real-data fixtures (a DSEC calibration and rectify maps, a real Prophesee Gen3 recording):
    ``$EVSTEREO_SHARED_DATA``, else ``../shared/data`` beside the repository, as the tests find them."""
    default = Path(__file__).resolve().parents[2] / "shared" / "data"
    return Path(os.environ.get("EVSTEREO_SHARED_DATA", default))


def data_provenance(root: Path) -> dict:
    """How to make the data set at ``root`` again, for a results file that means something in any
    clone: the ``evstereo synth`` command of a synthetic tree (its preset and seed from
    ``meta.yaml``), else only the folder's name (a machine's path says nothing elsewhere)."""
    from evstereo.synthetic import PRESET_NAMES, get_preset, read_meta

    try:
        meta = read_meta(root)
    except (OSError, ValueError):
        return {"data": Path(root).name}
    name = meta.config.name
    command = f"evstereo synth --preset {name} --seed {meta.seed} --out data/{name}"
    if name not in PRESET_NAMES or meta.config != get_preset(name):
        command += " with --set overrides: its meta.yaml holds the whole configuration"
    return {"data": f"data/{name}", "data_made_by": command}


def median_time(fn: Callable[[], object], repeats: int = 7, warmup: int = 1) -> float:
    """Median wall time of ``fn()`` in seconds over ``repeats`` runs after ``warmup`` runs."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def export_revision(revision: str, folder: Path) -> str:
    """``git archive`` of ``revision`` unpacked into ``folder``; returns the commit's short hash."""
    repo = Path(__file__).resolve().parent.parent
    commit = subprocess.run(
        ["git", "-C", str(repo), "rev-parse", "--short", revision], check=True, capture_output=True, text=True
    ).stdout.strip()
    archive = subprocess.run(["git", "-C", str(repo), "archive", commit], check=True, capture_output=True)
    subprocess.run(["tar", "-x", "-C", str(folder)], input=archive.stdout, check=True)
    return commit

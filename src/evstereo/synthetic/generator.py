"""Generate a whole data set: sequences in parallel processes, written atomically, with ``meta.yaml``.

The tree is built in a hidden sibling folder (``.<name>.partial-`` and a random suffix, a
:class:`~evstereo.locking.StagingFolder`) and renamed to its final name only when every sequence
and ``meta.yaml`` are written, so an interrupted run never leaves a tree that looks complete (the
partial folder is removed on any error, including Ctrl-C, and by the next run after a SIGKILL;
worker processes end with their parent). ``force`` replaces only a folder that holds nothing but
what a generation wrote (:mod:`evstereo.synthetic.ownership`).

Sequences: each split is shared among the scene families by ``config.families`` (largest
remainders); sequence ``i`` of family ``f`` in split ``s`` is named ``synth_<f>_<s>_<i>``
(:func:`evstereo.data.layout.synthetic_sequence_name`), e.g.
``synth_indoor_test_00``, and draws its randomness from ``SeedSequence(seed, spawn_key=(s, f, i))``,
so it depends only on the seed, its split, its family and its index: not on the number of workers,
nor on the other families' weights (a one-family data set holds the same sequences of that family).
"""

from __future__ import annotations

import multiprocessing
import os
import shutil
import tempfile
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml
from tqdm import tqdm

import evstereo
from evstereo.config import dump_yaml, from_dict, parse_yaml, to_dict
from evstereo.data import layout
from evstereo.data.layout import CAMERAS
from evstereo.errors import EvstereoError
from evstereo.io_utils import atomic_write_text, check_output_path
from evstereo.limits import MAX_SEED, MAX_WORKERS, check_count
from evstereo.locking import StagingFolder
from evstereo.parent_watch import exit_when_parent_dies
from evstereo.synthetic.config import FAMILIES, SynthConfig, SynthConfigError
from evstereo.synthetic.families import family_rig, sample_family
from evstereo.synthetic.ownership import foreign_entries
from evstereo.synthetic.presets import get_preset
from evstereo.synthetic.preview import write_overview, write_preview
from evstereo.synthetic.sequence import SequenceData, simulate_sequence
from evstereo.synthetic.writer import write_sequence

SPLITS = layout.SPLIT_FOLDERS
META_FILE = "meta.yaml"
META_FORMAT = "evstereo-synthetic"
META_FORMAT_VERSION = 2
GT_INTERVAL_US = 100_000
PREVIEW_DIR = "preview"
OVERVIEW_FILE = "families.png"
WINDOW_50MS_US = 50_000
# Sequence clocks start at a random microsecond in this range, like the system clocks of DSEC.
CLOCK_START_RANGE_US = (10**9, 6 * 10**10)


class MetaFormatError(EvstereoError, ValueError):
    """A ``meta.yaml`` that does not describe an evstereo synthetic data set this version reads."""


@dataclass(frozen=True)
class SequenceJob:
    """One sequence to generate: its split, family, index within both, and directory name."""

    split: str
    index: int
    name: str
    family: str = "planes"


@dataclass(frozen=True)
class SyntheticMeta:
    """What ``meta.yaml`` says about a generated tree.

    Attributes:
        config: every generation parameter.
        seed: the seed it was generated with.
        sequences: one dict per sequence (name, split, t_offset_us, event counts and rates, ...).
        summary: data-set totals (event rate per camera, events per 50 ms window, disparity range).
        evstereo_version: the version that wrote it.
    """

    config: SynthConfig
    seed: int
    sequences: tuple[dict, ...]
    summary: dict
    evstereo_version: str


def resolve_config(preset_or_config: str | SynthConfig) -> SynthConfig:
    """The configuration named or given (a SynthConfig checks itself when it is built)."""
    if isinstance(preset_or_config, str):
        return get_preset(preset_or_config)
    if isinstance(preset_or_config, SynthConfig):
        return preset_or_config
    raise TypeError(f"expected a preset name or a SynthConfig, got {type(preset_or_config).__name__}")


def family_counts(weights: dict[str, float], count: int) -> dict[str, int]:
    """``count`` sequences shared by ``weights``: ``floor(count * w / total)`` each, then one more for
    the largest remainders (ties to the family listed first); families of weight 0 get none."""
    total = sum(weights.values())
    quotas = {name: count * w / total for name, w in weights.items()}
    counts = {name: int(np.floor(q)) for name, q in quotas.items()}
    leftover = count - sum(counts.values())
    order = sorted(quotas, key=lambda name: (-(quotas[name] - counts[name]), FAMILIES.index(name)))
    for name in order[:leftover]:
        counts[name] += 1
    return counts


def sequence_jobs(config: SynthConfig) -> list[SequenceJob]:
    """Every sequence of the data set, train first, families in :data:`FAMILIES` order:
    ``synth_planes_train_00``, ..., ``synth_indoor_test_01``."""
    weights = config.families.as_dict()
    jobs = []
    for split, count in zip(SPLITS, (config.dataset.num_train_sequences, config.dataset.num_test_sequences)):
        for family, number in family_counts(weights, count).items():
            digits = max(2, len(str(number - 1)))
            jobs.extend(
                SequenceJob(split, i, layout.synthetic_sequence_name(family, split, i, digits), family)
                for i in range(number)
            )
    return jobs


def simulate_job(config: SynthConfig, job: SequenceJob, seed: int) -> SequenceData:
    """Simulate one sequence in memory (what :func:`generate` writes for it)."""
    key = (SPLITS.index(job.split), FAMILIES.index(job.family), job.index)
    clock_seed, scene_seed, left_seed, right_seed = np.random.SeedSequence(seed, spawn_key=key).spawn(4)
    rig = family_rig(config, job.family)
    num_maps = config.dataset.frames_per_sequence
    t_first = int(np.random.default_rng(clock_seed).integers(*CLOCK_START_RANGE_US))
    gt_timestamps = t_first + GT_INTERVAL_US * np.arange(num_maps, dtype=np.int64)
    duration_s = (num_maps - 1) * GT_INTERVAL_US / 1e6
    scene = sample_family(job.family, np.random.default_rng(scene_seed), rig, config, duration_s)
    rngs = {"left": np.random.default_rng(left_seed), "right": np.random.default_rng(right_seed)}
    blur = config.appearance.optical_blur_sigma_px
    return simulate_sequence(scene, rig, gt_timestamps, config.events, config.motion, blur, rngs)


def _generate_sequence(config: SynthConfig, job: SequenceJob, seed: int, root: str, preview: bool) -> dict:
    """Simulate and write one sequence under ``root``; returns its summary for ``meta.yaml``."""
    data = simulate_job(config, job, seed)
    rig = family_rig(config, job.family)
    sequence_dir = Path(root) / job.split / job.name
    stride = config.dataset.test_csv_stride if job.split == "test" else None
    write_sequence(sequence_dir, data, rig, stride)
    if preview:
        write_preview(sequence_dir, Path(root) / PREVIEW_DIR / f"{job.name}.png", rig.height, rig.width)
    return _sequence_summary(job, data)


def _sequence_summary(job: SequenceJob, data: SequenceData) -> dict:
    duration_s = (int(data.gt_timestamps_us[-1]) - int(data.gt_timestamps_us[0])) / 1e6
    valid = data.disparity[data.disparity > 0]
    summary = {
        "name": job.name,
        "split": job.split,
        "family": job.family,
        "t_offset_us": int(data.gt_timestamps_us[0]),
        "num_disparity_maps": int(len(data.gt_timestamps_us)),
        "last_file_index": layout.file_index(len(data.gt_timestamps_us) - 1),
        "duration_s": round(duration_s, 6),
        "num_subframes": int(data.num_subframes),
        "largest_subframe_shift_px": round(float(data.largest_subframe_shift_px), 4),
        "valid_disparity_fraction": round(float(valid.size / data.disparity.size), 4),
        "disparity_min_px": round(float(valid.min()), 3) if valid.size else 0.0,
        "disparity_max_px": round(float(valid.max()), 3) if valid.size else 0.0,
    }
    for camera in CAMERAS:
        events = data.events[camera]
        summary[f"events_{camera}"] = int(len(events))
        summary[f"event_rate_{camera}_hz"] = round(len(events) / duration_s, 1)
        summary[f"on_fraction_{camera}"] = round(float(events.p.mean()) if len(events) else 0.0, 4)
    return summary


def _data_set_summary(sequences: list[dict]) -> dict:
    summary = _group_summary(sequences)
    summary["families"] = {
        family: _group_summary([s for s in sequences if s["family"] == family])
        for family in FAMILIES
        if any(s["family"] == family for s in sequences)
    }
    return summary


def _group_summary(sequences: list[dict]) -> dict:
    rates = [s[f"event_rate_{c}_hz"] for s in sequences for c in CAMERAS]
    mean_rate = float(np.mean(rates))
    return {
        "num_sequences": len(sequences),
        "num_disparity_maps": int(sum(s["num_disparity_maps"] for s in sequences)),
        "mean_event_rate_per_camera_hz": round(mean_rate, 1),
        "mean_events_per_camera_per_50ms": round(mean_rate * WINDOW_50MS_US / 1e6, 1),
        "disparity_min_px": min(s["disparity_min_px"] for s in sequences),
        "disparity_max_px": max(s["disparity_max_px"] for s in sequences),
        "mean_valid_disparity_fraction": round(
            float(np.mean([s["valid_disparity_fraction"] for s in sequences])), 4
        ),
    }


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _worker_init() -> None:
    cv2.setNumThreads(1)


def _available_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _start_worker(parent_pid: int) -> None:
    _worker_init()
    exit_when_parent_dies(parent_pid)


def _check_output_dir(out_dir: Path, force: bool) -> None:
    if out_dir.exists() and not out_dir.is_dir():
        raise FileExistsError(f"output path {out_dir} exists and is not a folder")
    if out_dir.is_dir() and any(out_dir.iterdir()):
        if not force:
            raise FileExistsError(
                f"output folder {out_dir} is not empty; use --force (force=True) to replace it"
            )
        meta = _synthetic_meta(out_dir)
        if meta is None:
            raise FileExistsError(
                f"refusing to replace {out_dir}: it is not empty and not a synthetic data set "
                f"(no {META_FILE} written by evstereo)"
            )
        foreign = foreign_entries(out_dir, meta, META_FILE, PREVIEW_DIR, (OVERVIEW_FILE,))
        if foreign:
            names = ", ".join(str(p.relative_to(out_dir)) for p in foreign[:3])
            more = f" and {len(foreign) - 3} more" if len(foreign) > 3 else ""
            raise FileExistsError(
                f"refusing to replace {out_dir}: it holds {names}{more}, which no generation wrote "
                f"(see its {META_FILE}); move them away or choose another --out"
            )


def _synthetic_meta(path: Path) -> dict | None:
    """The content of ``path/meta.yaml`` when it describes a synthetic data set, else None."""
    try:
        meta = parse_yaml((path / META_FILE).read_text(), aliases=True)
    except (OSError, yaml.YAMLError):
        return None
    return meta if isinstance(meta, dict) and meta.get("format") == META_FORMAT else None


def _install(partial: Path, out_dir: Path) -> None:
    """Move the finished tree ``partial`` to ``out_dir``, replacing what is there (already checked)."""
    if out_dir.is_dir() and any(out_dir.iterdir()):
        old = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.old-", dir=out_dir.parent))
        os.replace(out_dir, old / out_dir.name)
        os.replace(partial, out_dir)
        shutil.rmtree(old)
    else:
        if out_dir.is_dir():
            out_dir.rmdir()
        os.replace(partial, out_dir)


def generate(
    preset_or_config: str | SynthConfig,
    out_dir: str | os.PathLike,
    seed: int = 0,
    workers: int | None = None,
    preview: bool = False,
    force: bool = False,
    progress: bool = True,
) -> Path:
    """Generate a synthetic stereo event data set in the DSEC layout.

    Args:
        preset_or_config: ``"tiny"``, ``"demo"``, ``"dsec"`` or a :class:`SynthConfig` (its
            ``families`` weights say which scene families, :mod:`evstereo.synthetic.families`).
        out_dir: the tree to create; it must not exist, or be empty (or, with ``force``, hold a
            previously generated data set, which is replaced once the new one is complete).
        seed: same seed and configuration give byte-identical event arrays and PNGs.
        workers: processes (default: one per available CPU, at most one per sequence); 1 runs in
            this process.
        preview: also write ``preview/<seq>.png`` per sequence, and ``preview/families.png``: a
            row per scene family.
        progress: show a progress bar.

    Returns:
        ``out_dir`` as a Path.

    Raises:
        SynthConfigError: unknown preset or impossible parameter.
        FileExistsError: ``out_dir`` is not empty (and not replaceable).
    """
    config = resolve_config(preset_or_config)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise SynthConfigError(f"seed must be a non-negative integer, got {seed!r}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise SynthConfigError(f"workers must be a positive integer, got {workers!r}")
    if workers is not None:
        check_count(workers, "--workers", MAX_WORKERS)
    check_count(int(seed), "--seed", MAX_SEED, minimum=0)
    given = Path(out_dir)
    out_dir = given.absolute()
    _check_output_dir(out_dir, force)
    check_output_path(given, "folder")  # named as given: not the staging folder made beside it
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    jobs = sequence_jobs(config)
    num_workers = min(workers or _available_cpus(), len(jobs))
    staging = StagingFolder(out_dir)  # also removes the partial folders of killed runs
    partial = staging.path
    try:
        # mkdtemp makes the folder private (0700); the finished tree gets the permissions of a mkdir.
        partial.chmod(0o777 & ~_current_umask())
        bar = tqdm(total=len(jobs), desc=f"synth {config.name}", unit="seq", disable=not progress)
        with bar:
            summaries = _run_jobs(config, jobs, int(seed), partial, preview, num_workers, bar)
        if preview:
            shown = {}
            for job in jobs:
                shown.setdefault(job.family, f"{job.split}/{job.name}")
            write_overview(partial, shown, partial / PREVIEW_DIR / OVERVIEW_FILE)
        meta = {
            "format": META_FORMAT,
            "format_version": META_FORMAT_VERSION,
            "evstereo_version": evstereo.__version__,
            "preset": config.name,
            "seed": int(seed),
            "config": to_dict(config),
            "summary": _data_set_summary(summaries),
            "sequences": summaries,
        }
        atomic_write_text(partial / META_FILE, dump_yaml(meta))
        _check_output_dir(out_dir, force)
        _install(partial, out_dir)
    except BaseException:
        staging.discard()
        raise
    staging.close()
    return out_dir


def _run_jobs(config, jobs, seed, root: Path, preview, num_workers, bar) -> list[dict]:
    if num_workers <= 1:
        summaries = []
        for job in jobs:
            summaries.append(_generate_sequence(config, job, seed, str(root), preview))
            bar.update()
        return summaries
    context = multiprocessing.get_context("spawn")
    executor = ProcessPoolExecutor(
        num_workers, mp_context=context, initializer=_start_worker, initargs=(os.getpid(),)
    )
    try:
        futures = {
            executor.submit(_generate_sequence, config, job, seed, str(root), preview): i
            for i, job in enumerate(jobs)
        }
        summaries = [None] * len(jobs)
        for future in as_completed(futures):
            summaries[futures[future]] = future.result()
            bar.update()
        return summaries
    except BaseException:
        # The partial tree is discarded: stop the workers now instead of letting them finish it.
        for process in list((getattr(executor, "_processes", None) or {}).values()):
            process.terminate()
        raise
    finally:
        executor.shutdown(wait=True, cancel_futures=True)


def read_meta(root: str | os.PathLike) -> SyntheticMeta:
    """Read ``root/meta.yaml`` back, the configuration as a :class:`SynthConfig`."""
    path = Path(root) / META_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not found (is {root} a synthetic data set?)")
    meta = parse_yaml(path.read_text(), aliases=True)
    if not isinstance(meta, dict) or meta.get("format") != META_FORMAT:
        raise MetaFormatError(f"{path}: not an evstereo synthetic data set description")
    if meta.get("format_version") != META_FORMAT_VERSION:
        raise MetaFormatError(
            f"{path}: a synthetic data set of format version {meta.get('format_version')!r}, written by "
            f"evstereo {meta.get('evstereo_version')}; this version reads version {META_FORMAT_VERSION} "
            f"(scene families): generate it again"
        )
    return SyntheticMeta(
        config=from_dict(SynthConfig, meta["config"]),
        seed=int(meta["seed"]),
        sequences=tuple(meta["sequences"]),
        summary=dict(meta["summary"]),
        evstereo_version=str(meta["evstereo_version"]),
    )

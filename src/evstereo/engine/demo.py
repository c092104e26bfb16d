"""``demo``: the main job end to end on built-in synthetic data, in minutes, with a report.

1. generate the ``demo`` synthetic set (DSEC layout) unless it is there;
2. train the ``small`` EV-MGDispNet for the time budget (``configs/demo.yaml``);
3. evaluate it on the held-out synthetic test sequences;
4. run the baselines on the same frames: StereoSGBM on event count images (settings tuned once on
   training frames) and the constant median disparity of the training frames;
5. write ``report.md`` (metrics table, training curve, Fig. 4-style panels, timings),
   ``metrics.json`` (one entry per method) and keep the checkpoint for ``evaluate`` / ``predict``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from importlib import resources
from pathlib import Path

import numpy as np
import torch

import evstereo
from evstereo.baselines import fill_holes, sgbm_disparity, tune_sgbm
from evstereo.config import apply_overrides, from_dict
from evstereo.data import DsecStereo
from evstereo.engine.config import ExperimentConfig
from evstereo.engine.distributed import resolve_device
from evstereo.engine.evaluate import frame_figure, network_input_figure
from evstereo.engine.inference import FramePrediction, evaluate_model
from evstereo.engine.loading import load_trained_model
from evstereo.engine.report import consistency_summary, disparity_summary
from evstereo.engine.run_dir import read_metrics
from evstereo.engine.trainer import train
from evstereo.events import event_count_images
from evstereo.io_utils import atomic_output, atomic_write_text, json_text
from evstereo.metrics import MetricsTable, image_errors
from evstereo.synthetic import generate, read_meta
from evstereo.system_info import machine_description

#: The default training budget in minutes of each synthetic preset, on CPU and on a GPU.
DEFAULT_MINUTES = {"demo": {"cpu": 10.0, "cuda": 20.0}, "tiny": {"cpu": 1.0, "cuda": 1.0}}
SGBM_TUNING_FRAMES = 24
NUM_PANELS = 4


#: The experiment config each synthetic preset is trained with (``tiny``: a smoke run of a minute).
PRESET_CONFIGS = {"demo": "configs/demo.yaml", "tiny": "configs/tiny.yaml"}


def demo_config(preset: str = "demo") -> ExperimentConfig:
    """The packaged experiment config for a synthetic preset (``configs/demo.yaml`` for ``demo``)."""
    import yaml

    if preset not in PRESET_CONFIGS:
        raise ValueError(f"the demo runs on the synthetic presets {sorted(PRESET_CONFIGS)}, not {preset!r}")
    text = resources.files("evstereo").joinpath(PRESET_CONFIGS[preset]).read_text()
    return from_dict(ExperimentConfig, yaml.safe_load(text))


def _ensure_data(root: Path, preset: str, seed: int) -> tuple[Path, float]:
    """The synthetic data set at ``root``, generated if absent; returns it and the seconds spent."""
    if (root / "meta.yaml").is_file():
        meta = read_meta(root)
        if meta.config.name != preset:
            raise ValueError(f"{root} holds the synthetic preset {meta.config.name!r}, not {preset!r}")
        return root, 0.0
    start = time.perf_counter()
    generate(preset, root, seed=seed)
    return root, time.perf_counter() - start


def _count_images(dataset: DsecStereo, index: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-polarity event counts (2, H, W) of the left and right windows the network sees."""
    number, frame = dataset.locate(index)
    sequence = dataset.sequences[number]
    left, right = sequence.windows(int(sequence.timestamps[frame]), dataset.config.representation)
    height, width = dataset.height, dataset.width
    return event_count_images(left, height, width), event_count_images(right, height, width)


def _ground_truth(dataset: DsecStereo, index: int) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth disparity (H, W) float32 of sample ``index`` and its validity mask (H, W) (> 0)."""
    number, frame = dataset.locate(index)
    disparity = dataset.sequences[number].disparity(frame)
    return disparity, disparity > 0


def _spread_indices(count: int, wanted: int) -> list[int]:
    """At most ``wanted`` indices of ``range(count)``, evenly spread, first and last included."""
    return sorted({int(i) for i in np.linspace(0, count - 1, min(count, wanted))})


def _baselines(train_set: DsecStereo, test_set: DsecStereo, max_disparity: int) -> tuple[dict, dict]:
    """Metrics of SGBM (raw and hole-filled) and of the median predictor on the test frames."""
    tuning = []
    for index in _spread_indices(len(train_set), SGBM_TUNING_FRAMES):
        left, right = _count_images(train_set, index)
        tuning.append((left, right, *_ground_truth(train_set, index)))
    params, records = tune_sgbm(tuning, max_disparity)
    train_values = np.concatenate([d[v] for _, _, d, v in tuning])
    median = float(np.median(train_values))
    tables = {"sgbm": MetricsTable(), "sgbm_filled": MetricsTable(), "median": MetricsTable()}
    start = time.perf_counter()
    for index in range(len(test_set)):
        number, frame = test_set.locate(index)
        sequence = test_set.sequences[number]
        timestamp = int(sequence.timestamps[frame])
        left, right = _count_images(test_set, index)
        target, valid = (torch.from_numpy(a) for a in _ground_truth(test_set, index))
        raw = sgbm_disparity(left, right, max_disparity, params)
        predicted = torch.from_numpy(np.isfinite(raw))
        tables["sgbm"].add(
            image_errors(
                torch.from_numpy(np.nan_to_num(raw)), target, valid, sequence.name, timestamp, predicted
            )
        )
        tables["sgbm_filled"].add(
            image_errors(torch.from_numpy(fill_holes(raw)), target, valid, sequence.name, timestamp)
        )
        tables["median"].add(
            image_errors(torch.full_like(target, median), target, valid, sequence.name, timestamp)
        )
    seconds = time.perf_counter() - start
    info = {
        "sgbm_params": dataclasses.asdict(params),
        "sgbm_tuning": {"frames": len(tuning), "candidates": records},
        "median_disparity_px": median,
        "baseline_seconds": seconds,
    }
    return tables, info


def _curve_png(path: Path, records: list[dict]) -> Path:
    import matplotlib.pyplot as plt

    train_records = [r for r in records if r.get("kind") == "train"]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    steps = [r["step"] for r in train_records]
    ax[0].plot(steps, [r["loss"] for r in train_records], label="total loss")
    if train_records and "disparity_full" in train_records[0]:
        ax[0].plot(steps, [r["disparity_full"] for r in train_records], label="smooth-L1, full resolution")
    ax[0].set_yscale("log")
    ax[0].set_xlabel("step")
    ax[0].legend()
    ax[0].set_title("training loss")
    ax[1].plot(steps, [r["lr"] for r in train_records])
    ax[1].set_xlabel("step")
    ax[1].set_title("learning rate")
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
    return path


def _row(name: str, summary: dict) -> str:
    e = summary["pooled"]

    def fmt(value: float) -> str:
        return "n/a" if math.isnan(value) else f"{value:.3f}"

    return (
        f"| {name} | {fmt(e.mae)} | {fmt(e.rmse)} | {fmt(e.pe1)} | {fmt(e.pe2)} | {100 * e.density:.1f} % |"
    )


def run_demo(
    out_dir: str | os.PathLike = "evstereo_demo",
    minutes: float | None = None,
    device: str = "auto",
    data_dir: str | os.PathLike | None = None,
    seed: int = 0,
    overrides: list[str] | tuple[str, ...] = (),
    preset: str = "demo",
) -> dict:
    """Run the demo into ``out_dir``; returns the content of ``metrics.json``.

    Args:
        out_dir: where the report, metrics, pictures, the run and (by default) the data go.
        minutes: training budget; default :data:`DEFAULT_MINUTES` (``demo``: 10 on CPU, 20 on a GPU).
        device: ``auto``, ``cpu`` or ``cuda``.
        data_dir: the demo data set (generated there if absent); default ``out_dir/data``.
        seed: seed of the data set and of training.
        overrides: ``key=value`` changes to the preset's config (``configs/demo.yaml``); the seed,
            ``data.root``, ``train.device`` and the time budget come from the other arguments.
        preset: the synthetic preset: ``demo``, or ``tiny`` for a smoke run of a minute.
    """
    out = Path(out_dir)
    timings: dict[str, float] = {}
    started = time.perf_counter()
    torch_device = resolve_device(device)
    config = apply_overrides(demo_config(preset), list(overrides))
    minutes = minutes if minutes is not None else DEFAULT_MINUTES[preset][torch_device.type]
    root, timings["data_generation_s"] = _ensure_data(
        Path(data_dir) if data_dir else out / "data", preset, seed
    )

    train_cfg = dataclasses.replace(config.train, device=str(torch_device), time_budget_s=60.0 * minutes)
    config = dataclasses.replace(
        config, seed=seed, data=dataclasses.replace(config.data, root=str(root)), train=train_cfg
    )
    run_dir = out / "run"
    result = train(config, run_dir)
    timings["training_s"] = result.train_seconds

    checkpoint = (
        run_dir
        / "checkpoints"
        / ("best.pt" if (run_dir / "checkpoints" / "best.pt").is_file() else "last.pt")
    )
    model, trained_config, _ = load_trained_model(checkpoint, torch_device)
    test_set = DsecStereo.from_config(trained_config.data, trained_config.data.test_split, augment=False)
    panel_indices = set(_spread_indices(len(test_set), NUM_PANELS))
    frames: list[FramePrediction] = []
    seen = 0

    def keep_for_panels(frame: FramePrediction) -> None:
        nonlocal seen
        if seen in panel_indices:
            frames.append(frame)
        seen += 1

    start = time.perf_counter()
    evaluation = evaluate_model(model, test_set, torch_device, on_frame=keep_for_panels)
    timings["evaluation_s"] = time.perf_counter() - start
    timings["evaluation_ms_per_frame"] = 1000 * timings["evaluation_s"] / max(1, len(test_set))

    train_set = DsecStereo.from_config(trained_config.data, trained_config.data.train_split, augment=False)
    baseline_tables, baseline_info = _baselines(train_set, test_set, trained_config.model.max_disparity)
    timings["baselines_s"] = baseline_info.pop("baseline_seconds")

    panels = []
    for frame in frames:
        name = f"panel_{frame.sequence}_{frame.file_index:06d}.png"
        frame_figure(frame, out / "figures" / name, trained_config.model.max_disparity)
        panels.append(f"figures/{name}")
    network_input = None
    if frames:
        network_input = network_input_figure(frames[-1], out / "figures" / "network_input.png")
    curve = _curve_png(out / "figures" / "training_curve.png", read_metrics(run_dir / "metrics.jsonl"))

    model_method = f"ev_mgdispnet_{trained_config.model.preset}"
    summaries = {model_method: evaluation.table.overall()}
    summaries.update({name: table.overall() for name, table in baseline_tables.items()})
    timings["total_s"] = time.perf_counter() - started
    content = {
        "evstereo_version": evstereo.__version__,
        "machine": f"{machine_description()}; trained on {torch_device}",
        "preset": preset,
        "config": PRESET_CONFIGS[preset],
        "model_method": model_method,
        "data": str(root),
        "test_split": trained_config.data.test_split,
        "test_frames": len(test_set),
        "checkpoint": str(checkpoint),
        "training": {
            "steps": result.steps,
            "epochs": result.epochs_completed,
            "stopped": result.stopped_because,
        },
        "methods": {
            name: {kind: errors.as_dict() for kind, errors in summary.items()}
            for name, summary in summaries.items()
        },
        "per_sequence": disparity_summary(evaluation.table)["sequences"],
        "eaa_consistency": consistency_summary(evaluation.consistency),
        "baselines": baseline_info,
        "timings": timings,
    }
    content["target"] = _target(summaries, model_method)
    atomic_write_text(out / "metrics.json", json_text(content, indent=2))
    atomic_write_text(
        out / "report.md", _report(content, summaries, curve, panels, network_input, trained_config)
    )
    return content


def _target(summaries: dict, model_method: str) -> dict:
    """The demo's bar: model MAE <= SGBM / 2 and <= median / 4, at >= 90 % density."""
    model = summaries[model_method]["pooled"]
    sgbm = summaries["sgbm"]["pooled"]
    filled = summaries["sgbm_filled"]["pooled"]
    median = summaries["median"]["pooled"]
    checks = {
        "mae_vs_sgbm": model.mae <= sgbm.mae / 2,
        "mae_vs_sgbm_filled": model.mae <= filled.mae / 2,
        "mae_vs_median": model.mae <= median.mae / 4,
        "density": model.density >= 0.9,
    }
    return {
        "model_mae": model.mae,
        "ratio_to_sgbm": model.mae / sgbm.mae,
        "ratio_to_sgbm_filled": model.mae / filled.mae,
        "ratio_to_median": model.mae / median.mae,
        "checks": checks,
        "met": all(checks.values()),
    }


def _report(
    content: dict,
    summaries: dict,
    curve: Path,
    panels: list[str],
    network_input: Path | None,
    config: ExperimentConfig,
) -> str:
    t = content["timings"]
    target = content["target"]
    lines = [
        "# evstereo demo",
        "",
        f"EV-MGDispNet (`{config.model.preset}` preset) trained for {t['training_s'] / 60:.1f} min "
        f"({content['training']['steps']} steps, stopped: {content['training']['stopped']}) on the synthetic "
        f"`{content['preset']}` set, evaluated on its {content['test_frames']} held-out test frames "
        f"(sequences never seen in training). Machine: {content['machine']}.",
        "",
        "## Disparity errors on the test sequences",
        "",
        "Pooled over all valid ground-truth pixels; MAE and RMSE in pixels, 1PE / 2PE in % of pixels; "
        "density = share of ground-truth pixels that received an estimate.",
        "",
        "| Method | MAE | RMSE | 1PE | 2PE | Density |",
        "|---|---|---|---|---|---|",
        _row(f"EV-MGDispNet {config.model.preset} (ours)", summaries[content["model_method"]]),
        _row("StereoSGBM on event counts (its own pixels)", summaries["sgbm"]),
        _row("StereoSGBM, holes filled", summaries["sgbm_filled"]),
        _row(f"Constant median ({content['baselines']['median_disparity_px']:.2f} px)", summaries["median"]),
        "",
        f"Target (model MAE <= 1/2 SGBM, <= 1/4 median, density >= 90 %): "
        f"{'met' if target['met'] else 'NOT met'} - model / SGBM = {target['ratio_to_sgbm']:.2f}, "
        f"model / SGBM filled = {target['ratio_to_sgbm_filled']:.2f}, model / median = {target['ratio_to_median']:.2f}.",
        "",
        "SGBM settings, tuned once on "
        f"{content['baselines']['sgbm_tuning']['frames']} training frames by hole-filled MAE: "
        f"`{content['baselines']['sgbm_params']}`.",
        "",
        "## Training curve",
        "",
        f"![training curve](figures/{curve.name})",
        "",
        "## Test frames (paper Fig. 4 layout)",
        "",
    ]
    lines += [f"![{p}]({p})" for p in panels]
    consistency = content["eaa_consistency"].get("All")
    if consistency:
        lines += [
            "",
            f"Left-right consistency of E_EAA on the test frames: PSNR {consistency['psnr']:.2f} dB, "
            f"SSIM {consistency['ssim']:.4f}.",
        ]
    if network_input is not None:
        lines += [
            "",
            "## What the network sees",
            "",
            "Four channels of the mixed-density event stack, the motion confidence map and the EAA "
            "module's event frame E_EAA of the left camera (explained in the package's docs/representations.md).",
            "",
            f"![network input](figures/{network_input.name})",
        ]
    lines += [
        "",
        "## Timings",
        "",
        "| Stage | Time |",
        "|---|---|",
        *[_timing_row(name, value) for name, value in t.items()],
        "",
        f"Config: `{content['config']}` (data `{config.data.root}`, "
        f"{'whole frames' if config.data.crop is None else f'crops {config.data.crop}'}, "
        f"N_e {config.data.representation.num_events}, batch {config.train.batch_size}, lr {config.optim.lr}).",
        "",
    ]
    return "\n".join(lines)


def _timing_row(name: str, value: float) -> str:
    """A row of the timings table; names end in their unit (``_s`` or ``_ms_per_frame``)."""
    if name.endswith("_ms_per_frame"):
        return f"| {name.removesuffix('_ms_per_frame').replace('_', ' ')} per frame | {value:.1f} ms |"
    return f"| {name.removesuffix('_s').replace('_', ' ')} | {value:.1f} s |"

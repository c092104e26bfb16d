"""``demo``: the main job end to end on built-in synthetic data, in minutes, with a report.

1. generate the ``demo`` synthetic set (DSEC layout, four scene families) unless it is there;
2. train the ``small`` EV-MGDispNet for the time budget (``configs/demo.yaml``) on the training
   sequences of every family but the held-out one (``train:-indoor``);
3. evaluate it on the test sequences of the same families (``test:-indoor``) and, apart, on those
   of the held-out family (``test:indoor``): scenes of a kind it never saw;
4. run the baselines on the same frames: StereoSGBM on event count images (settings tuned once on
   training frames) and the constant median disparity of the training frames; and the model
   again on only the pixels SGBM answers (the like-for-like comparison with SGBM's own figure);
5. adapt the model to the held-out family from its events alone (``evstereo adapt`` on the
   family's training sequences, never their ground truth, :data:`ADAPT_SHARE` of the time budget)
   and evaluate it again on the held-out test frames;
6. write ``report.md`` (the tables, training curve, Fig. 4-style panels, timings) and the same as
   one self-contained web page, ``report.html``,
   ``metrics.json`` (one entry per method, in family, held out and held out after adaptation:
   ``held_out_adapted``) and keep the checkpoints for ``evaluate`` / ``predict``.

The held-out families are those the training split leaves out with a ``-`` family filter
(:func:`evstereo.data.splits.split_families`); a training split without one gives no second table.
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
from evstereo.apps.adapt import AdaptJob, AdaptTarget, adapt
from evstereo.apps.html_report import write_html_report
from evstereo.apps.report import consistency_summary, disparity_summary
from evstereo.apps.self_guided import self_guided_tables
from evstereo.baselines import fill_holes, sgbm_disparity, tune_sgbm
from evstereo.config import apply_overrides
from evstereo.data import DsecStereo, split_families
from evstereo.data.errors import DatasetError
from evstereo.errors import InvalidArgumentError
from evstereo.events import event_count_images
from evstereo.experiment.config import ExperimentConfig, load_experiment
from evstereo.experiment.device import resolve_device
from evstereo.experiment.loading import load_trained_model
from evstereo.io_utils import atomic_output, atomic_write_text, json_text, refuse_links_below
from evstereo.metrics import MetricsTable, image_errors
from evstereo.synthetic import generate, read_meta
from evstereo.system_info import machine_description
from evstereo.training.evaluation import FramePrediction, evaluate_model
from evstereo.training.run_dir import read_metrics
from evstereo.training.trainer import train
from evstereo.viz import frame_figure, network_input_figure

#: The default training budget in minutes of each synthetic preset, on CPU and on a GPU.
DEFAULT_MINUTES = {"demo": {"cpu": 10.0, "cuda": 20.0}, "tiny": {"cpu": 1.0, "cuda": 1.0}}
SGBM_TUNING_FRAMES = 24
#: The share of the demo's time budget given to adapting to the held-out family (the rest trains).
ADAPT_SHARE = 0.2
NUM_PANELS = 4


#: The experiment config each synthetic preset is trained with (``tiny``: a smoke run of a minute).
EXPERIMENT_FILES = {"demo": "configs/demo.yaml", "tiny": "configs/tiny.yaml"}


def demo_config(preset: str = "demo") -> ExperimentConfig:
    """The packaged experiment config for a synthetic preset (``configs/demo.yaml`` for ``demo``),
    read by :func:`~evstereo.experiment.config.load_experiment` as every experiment file is."""
    if preset not in EXPERIMENT_FILES:
        raise InvalidArgumentError(
            f"the demo runs on the synthetic presets {sorted(EXPERIMENT_FILES)}, not {preset!r}"
        )
    with resources.as_file(resources.files("evstereo").joinpath(EXPERIMENT_FILES[preset])) as path:
        return load_experiment(path)


def _ensure_data(root: Path, preset: str, seed: int) -> tuple[Path, float]:
    """The synthetic data set at ``root``, generated if absent; returns it and the seconds spent."""
    if (root / "meta.yaml").is_file():
        meta = read_meta(root)
        if meta.config.name != preset:
            raise DatasetError(f"{root} holds the synthetic preset {meta.config.name!r}, not {preset!r}")
        return root, 0.0
    start = time.perf_counter()
    generate(preset, root, seed=seed)
    return root, time.perf_counter() - start


def _count_images(dataset: DsecStereo, index: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-polarity event counts (2, H, W) of the left and right windows the network sees."""
    number, frame = dataset.locate(index)
    sequence = dataset.sequences[number]
    left, right = sequence.source.windows(int(sequence.timestamps[frame]), dataset.config.representation)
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


@dataclasses.dataclass(frozen=True)
class Baselines:
    """SGBM settings tuned on training frames and the median disparity of those frames."""

    params: object
    median_px: float
    info: dict


def tune_baselines(train_set: DsecStereo, max_disparity: int) -> Baselines:
    """Tune SGBM (by hole-filled MAE) on up to :data:`SGBM_TUNING_FRAMES` frames spread over the
    training set, and take their median ground-truth disparity."""
    tuning = []
    for index in _spread_indices(len(train_set), SGBM_TUNING_FRAMES):
        left, right = _count_images(train_set, index)
        tuning.append((left, right, *_ground_truth(train_set, index)))
    params, records = tune_sgbm(tuning, max_disparity)
    median = float(np.median(np.concatenate([d[v] for _, _, d, v in tuning])))
    info = {
        "sgbm_params": dataclasses.asdict(params),
        "sgbm_tuning": {"frames": len(tuning), "candidates": records},
        "median_disparity_px": median,
    }
    return Baselines(params, median, info)


def baseline_tables(
    test_set: DsecStereo, baselines: Baselines, max_disparity: int, model_maps: dict | None = None
) -> dict[str, MetricsTable]:
    """Metrics of SGBM (its own pixels and hole-filled) and of the median predictor on every frame of
    ``test_set``; with ``model_maps`` (``(sequence, timestamp) -> disparity (H, W)`` of the model on
    the same frames) also ``model_on_sgbm_pixels``: the model on exactly the pixels SGBM answers."""
    names = ["sgbm", "sgbm_filled", "median"] + (["model_on_sgbm_pixels"] if model_maps is not None else [])
    tables = {name: MetricsTable() for name in names}
    for index in range(len(test_set)):
        number, frame = test_set.locate(index)
        sequence = test_set.sequences[number]
        timestamp = int(sequence.timestamps[frame])
        left, right = _count_images(test_set, index)
        target, valid = (torch.from_numpy(a) for a in _ground_truth(test_set, index))
        raw = sgbm_disparity(left, right, max_disparity, baselines.params)
        answered = torch.from_numpy(np.isfinite(raw))
        tables["sgbm"].add(
            image_errors(
                torch.from_numpy(np.nan_to_num(raw)), target, valid, sequence.name, timestamp, answered
            )
        )
        tables["sgbm_filled"].add(
            image_errors(torch.from_numpy(fill_holes(raw)), target, valid, sequence.name, timestamp)
        )
        tables["median"].add(
            image_errors(
                torch.full_like(target, baselines.median_px), target, valid, sequence.name, timestamp
            )
        )
        if model_maps is not None:
            model = torch.from_numpy(model_maps[(sequence.name, timestamp)])
            tables["model_on_sgbm_pixels"].add(
                image_errors(model, target, valid, sequence.name, timestamp, answered)
            )
    return tables


def held_out_split(train_split: str, test_split: str) -> str | None:
    """The test split of the families the training split leaves out (``train:-indoor`` -> ``test:indoor``),
    or None when it leaves none out."""
    _, excluded = split_families(train_split)
    if not excluded:
        return None
    return f"{test_split.split(':', 1)[0]}:{'+'.join(excluded)}"


def evaluate_with_maps(model, dataset: DsecStereo, device: torch.device, on_frame=None):
    """:func:`evaluate_model`, also keeping the model's disparity map of every frame (for the
    like-for-like comparison with SGBM): returns (result, ``(sequence, timestamp) -> (H, W)``)."""
    maps = {}

    def keep(frame: FramePrediction) -> None:
        maps[(frame.sequence, frame.timestamp_us)] = frame.disparity
        if on_frame is not None:
            on_frame(frame)

    return evaluate_model(model, dataset, device, on_frame=keep), maps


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
        minutes: training and adaptation budget; default :data:`DEFAULT_MINUTES` (``demo``: 10 on
            CPU, 20 on a GPU); with a held-out family :data:`ADAPT_SHARE` of it adapts.
        device: ``auto``, ``cpu`` or ``cuda``.
        data_dir: the demo data set (generated there if absent); default ``out_dir/data``.
        seed: seed of the data set and of training.
        overrides: ``key=value`` changes to the preset's config (``configs/demo.yaml``); the seed,
            ``data.root``, ``train.device`` and the time budget come from the other arguments.
        preset: the synthetic preset: ``demo``, or ``tiny`` for a smoke run of a minute.
    """
    out = Path(out_dir)
    for written_below in ("run", "figures", "adapt", *(() if data_dir else ("data",))):
        refuse_links_below(out, out / written_below)
    timings: dict[str, float] = {}
    started = time.perf_counter()
    torch_device = resolve_device(device)
    config = apply_overrides(demo_config(preset), list(overrides))
    minutes = minutes if minutes is not None else DEFAULT_MINUTES[preset][torch_device.type]
    root, timings["data_generation_s"] = _ensure_data(
        Path(data_dir) if data_dir else out / "data", preset, seed
    )

    held_split = held_out_split(config.data.train_split, config.data.test_split)
    adapt_minutes = ADAPT_SHARE * minutes if held_split is not None else 0.0
    train_minutes = minutes - adapt_minutes
    train_cfg = dataclasses.replace(
        config.train, device=str(torch_device), time_budget_s=60.0 * train_minutes
    )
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
    evaluation, model_maps = evaluate_with_maps(model, test_set, torch_device, keep_for_panels)
    timings["evaluation_s"] = time.perf_counter() - start
    timings["evaluation_ms_per_frame"] = 1000 * timings["evaluation_s"] / max(1, len(test_set))

    max_disparity = trained_config.model.max_disparity
    train_set = DsecStereo.from_config(trained_config.data, trained_config.data.train_split, augment=False)
    start = time.perf_counter()
    baselines = tune_baselines(train_set, max_disparity)
    baseline_results = baseline_tables(test_set, baselines, max_disparity, model_maps)
    timings["baselines_s"] = time.perf_counter() - start
    guided = trained_config.model.uses_hints
    if guided:
        start = time.perf_counter()
        baseline_results |= self_guided_tables(model, test_set, torch_device, int(max_disparity))
        timings["self_guided_evaluation_s"] = time.perf_counter() - start

    held_out = held_adapted = None
    if held_split is not None:
        start = time.perf_counter()
        held_set = DsecStereo.from_config(trained_config.data, held_split, augment=False)
        held_evaluation, held_maps = evaluate_with_maps(model, held_set, torch_device)
        held_tables = baseline_tables(held_set, baselines, max_disparity, held_maps)
        if guided:
            held_tables |= self_guided_tables(model, held_set, torch_device, int(max_disparity))
        held_out = {
            "families": list(split_families(trained_config.data.train_split)[1]),
            "test_split": held_split,
            "test_frames": len(held_set),
            "summaries": {
                "model": held_evaluation.table.overall(),
                **{k: t.overall() for k, t in held_tables.items()},
            },
        }
        timings["held_out_evaluation_s"] = time.perf_counter() - start
        start = time.perf_counter()
        held_adapted = adapt_to_held_out(
            checkpoint,
            held_set,
            baselines,
            held_out,
            AdaptJob(
                "", AdaptTarget(), str(out / "adapt"), adapt_minutes, device=str(torch_device), progress=False
            ),
        )
        timings["held_out_adaptation_s"] = time.perf_counter() - start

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
    summaries.update(
        {_method_name(name, model_method): table.overall() for name, table in baseline_results.items()}
    )
    timings["total_s"] = time.perf_counter() - started
    content = {
        "evstereo_version": evstereo.__version__,
        "machine": f"{machine_description()}; trained on {torch_device}",
        "preset": preset,
        "config": EXPERIMENT_FILES[preset],
        "model_method": model_method,
        "data": str(root),
        "train_split": trained_config.data.train_split,
        "test_split": trained_config.data.test_split,
        "test_frames": len(test_set),
        "checkpoint": str(checkpoint),
        "training": {
            "steps": result.steps,
            "epochs": result.epochs_completed,
            "stopped": result.stopped_because,
        },
        "methods": _methods_json(summaries),
        "per_sequence": disparity_summary(evaluation.table)["sequences"],
        "eaa_consistency": consistency_summary(evaluation.consistency),
        "baselines": baselines.info,
        "timings": timings,
    }
    held_summaries = None
    if held_out is not None:
        held_summaries = {
            _method_name(name, model_method): summary for name, summary in held_out.pop("summaries").items()
        }
        held_out["methods"] = _methods_json(held_summaries)
        content["held_out"] = held_out
    if held_adapted is not None:
        content["held_out_adapted"] = held_adapted
    content["target"] = _target(summaries, model_method, held_summaries)
    atomic_write_text(out / "metrics.json", json_text(content, indent=2))
    report = _report(content, summaries, held_summaries, curve, panels, network_input, trained_config)
    atomic_write_text(out / "report.md", report)
    write_html_report(out / "report.html", report, "evstereo demo")
    return content


def adapt_to_held_out(
    checkpoint: Path, held_set: DsecStereo, baselines: Baselines, held_out: dict, job: AdaptJob
) -> dict:
    """Adapt the trained model to the held-out families' training sequences from their events alone
    (``job`` gives the run folder, budget and device), then score it on ``held_set``: the content of
    ``metrics.json``'s ``held_out_adapted`` (before / after beside SGBM, and the targets)."""
    config = held_set.config
    adapt_split = f"train:{'+'.join(held_out['families'])}"
    target = AdaptTarget(root=config.root, split=adapt_split)
    result = adapt(dataclasses.replace(job, checkpoint=str(checkpoint), target=target))
    device = resolve_device(job.device)
    model, adapted_config, _ = load_trained_model(result.run_dir / "checkpoints" / "last.pt", device)
    evaluation, maps = evaluate_with_maps(model, held_set, device)
    max_disparity = int(adapted_config.model.max_disparity)
    tables = baseline_tables(held_set, baselines, max_disparity, maps)
    before = held_out["summaries"]
    summaries = {
        "before": before["model"],
        "after": evaluation.table.overall(),
        "after_on_sgbm_pixels": tables["model_on_sgbm_pixels"].overall(),
        "sgbm": before["sgbm"],
        "sgbm_filled": before["sgbm_filled"],
    }
    if adapted_config.model.uses_hints:
        summaries["before_self_guided"] = before["self_guided"]
        summaries["after_self_guided"] = self_guided_tables(model, held_set, device, max_disparity)[
            "self_guided"
        ].overall()
    pooled = {name: summary["pooled"] for name, summary in summaries.items()}
    checks = {
        "mae_below_sgbm_on_its_pixels": pooled["after"].mae < pooled["sgbm"].mae,
        "1pe_below_sgbm": pooled["after"].pe1 < pooled["sgbm"].pe1,
        "not_worse_than_before": pooled["after"].mae <= pooled["before"].mae,
    }
    return {
        "families": held_out["families"],
        "adapt_split": adapt_split,
        "test_split": held_out["test_split"],
        "run": str(result.run_dir),
        "minutes": job.minutes,
        "steps": result.steps,
        "frames": result.frames,
        "proxy_density": result.proxy_density,
        "agreement_before": result.before,
        "agreement_after": result.after,
        "methods": _methods_json(summaries),
        "checks": checks,
        "met": all(checks.values()),
    }


def _method_name(name: str, model_method: str) -> str:
    """``model`` -> the model's method name; ``model_on_sgbm_pixels`` -> ``<model>_on_sgbm_pixels``;
    ``self_guided`` -> ``<model>_self_guided``."""
    if name == "model":
        return model_method
    if name == "model_on_sgbm_pixels":
        return f"{model_method}_on_sgbm_pixels"
    if name == "self_guided":
        return f"{model_method}_self_guided"
    return name


def _methods_json(summaries: dict) -> dict:
    return {
        name: {kind: errors.as_dict() for kind, errors in summary.items()}
        for name, summary in summaries.items()
    }


def _target(summaries: dict, model_method: str, held_out: dict | None = None) -> dict:
    """The demo's bar: model MAE <= SGBM / 2 and <= median / 4, at >= 90 % density; like for like, on
    the pixels SGBM answers, model MAE <= SGBM's / 2 and model 1PE below SGBM's; on the held-out
    family, model MAE below hole-filled SGBM's and at most 1.5x the in-family MAE."""
    model = summaries[model_method]["pooled"]
    like = summaries[f"{model_method}_on_sgbm_pixels"]["pooled"]
    sgbm = summaries["sgbm"]["pooled"]
    filled = summaries["sgbm_filled"]["pooled"]
    median = summaries["median"]["pooled"]
    checks = {
        "mae_vs_sgbm": model.mae <= sgbm.mae / 2,
        "mae_vs_sgbm_filled": model.mae <= filled.mae / 2,
        "mae_vs_median": model.mae <= median.mae / 4,
        "density": model.density >= 0.9,
        "mae_on_sgbm_pixels_vs_sgbm": like.mae <= sgbm.mae / 2,
        "1pe_on_sgbm_pixels_vs_sgbm": like.pe1 < sgbm.pe1,
    }
    target = {
        "model_mae": model.mae,
        "ratio_to_sgbm": model.mae / sgbm.mae,
        "ratio_to_sgbm_filled": model.mae / filled.mae,
        "ratio_to_median": model.mae / median.mae,
        "ratio_to_sgbm_on_its_pixels": like.mae / sgbm.mae,
    }
    if held_out is not None:
        held = held_out[model_method]["pooled"]
        checks["held_out_mae_vs_sgbm_filled"] = held.mae < held_out["sgbm_filled"]["pooled"].mae
        checks["held_out_mae_vs_in_family"] = held.mae <= 1.5 * model.mae
        target["held_out_ratio_to_sgbm_filled"] = held.mae / held_out["sgbm_filled"]["pooled"].mae
        target["held_out_ratio_to_in_family"] = held.mae / model.mae
    target["checks"] = checks
    target["met"] = all(checks.values())
    return target


def _method_rows(summaries: dict, content: dict, config: ExperimentConfig) -> list[str]:
    model = content["model_method"]
    return [
        "| Method | MAE | RMSE | 1PE | 2PE | Density |",
        "|---|---|---|---|---|---|",
        _row(f"EV-MGDispNet {config.model.preset} (ours)", summaries[model]),
        _row("EV-MGDispNet on the pixels SGBM answers", summaries[f"{model}_on_sgbm_pixels"]),
        *(
            [
                _row(
                    "EV-MGDispNet self-guided (proxy hints; no ground truth)",
                    summaries[f"{model}_self_guided"],
                ),
                _row("Proxy labels alone (their own pixels)", summaries["proxies"]),
            ]
            if f"{model}_self_guided" in summaries
            else []
        ),
        _row("StereoSGBM on event counts (its own pixels)", summaries["sgbm"]),
        _row("StereoSGBM, holes filled", summaries["sgbm_filled"]),
        _row(f"Constant median ({content['baselines']['median_disparity_px']:.2f} px)", summaries["median"]),
    ]


def _report(
    content: dict,
    summaries: dict,
    held_out: dict | None,
    curve: Path,
    panels: list[str],
    network_input: Path | None,
    config: ExperimentConfig,
) -> str:
    t = content["timings"]
    target = content["target"]
    checks = target["checks"]
    lines = [
        "# evstereo demo",
        "",
        f"EV-MGDispNet (`{config.model.preset}` preset) trained for {t['training_s'] / 60:.1f} min "
        f"({content['training']['steps']} steps, stopped: {content['training']['stopped']}) on the synthetic "
        f"`{content['preset']}` set (split `{content['train_split']}`), evaluated on its {content['test_frames']} "
        f"test frames of the same scene families (`{content['test_split']}`: sequences never seen in "
        f"training). Machine: {content['machine']}.",
        "",
        "## Disparity errors on the test sequences",
        "",
        "Pooled over all valid ground-truth pixels; MAE and RMSE in pixels, 1PE / 2PE in % of pixels; "
        "density = share of ground-truth pixels that received an estimate. The second row is the model "
        "on exactly the pixels SGBM answers: the like-for-like comparison with SGBM's own figure.",
        "",
        *_method_rows(summaries, content, config),
        "",
        f"Target (model MAE <= 1/2 SGBM, <= 1/4 median, density >= 90 %; on SGBM's pixels MAE <= 1/2 and "
        f"1PE below SGBM's): {'met' if target['met'] else 'NOT met'} - model / SGBM = {target['ratio_to_sgbm']:.2f}, "
        f"on SGBM's pixels {target['ratio_to_sgbm_on_its_pixels']:.2f} "
        f"(1PE {'below' if checks['1pe_on_sgbm_pixels_vs_sgbm'] else 'not below'} SGBM's), "
        f"model / SGBM filled = {target['ratio_to_sgbm_filled']:.2f}, model / median = {target['ratio_to_median']:.2f}.",
        "",
    ]
    if held_out is not None:
        info = content["held_out"]
        lines += [
            f"## A scene family never seen in training: {', '.join(info['families'])}",
            "",
            f"The same model on the {info['test_frames']} test frames of the held-out family "
            f"(`{info['test_split']}`), with the same SGBM settings and median.",
            "",
            *_method_rows(held_out, content, config),
            "",
            f"Held-out MAE / hole-filled SGBM's = {target['held_out_ratio_to_sgbm_filled']:.2f} (target < 1), "
            f"/ in-family MAE = {target['held_out_ratio_to_in_family']:.2f} (target <= 1.5).",
            "",
        ]
    adapted = content.get("held_out_adapted")
    if adapted is not None:
        lines += _adapted_lines(adapted)
    lines += [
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
        f"window {config.data.representation.describe_window()}, batch {config.train.batch_size}, lr {config.optim.lr}).",
        "",
    ]
    return "\n".join(lines)


def _adapted_lines(adapted: dict) -> list[str]:
    """The report's section on the adaptation to the held-out family."""
    methods = adapted["methods"]

    def row(label: str, name: str) -> str:
        e = methods[name]["pooled"]
        return f"| {label} | {e['mae']:.3f} | {e['rmse']:.3f} | {e['1pe']:.3f} | {e['2pe']:.3f} | {100 * e['density']:.1f} % |"

    before, after = adapted["agreement_before"], adapted["agreement_after"]
    checks = adapted["checks"]
    return [
        f"## After adapting to {', '.join(adapted['families'])} without its ground truth",
        "",
        f"`evstereo adapt` on the events of `{adapted['adapt_split']}` ({adapted['frames']} frames, "
        f"{adapted['steps']} steps in {adapted['minutes']:.1f} min; proxy labels on "
        f"{100 * adapted['proxy_density']:.1f} % of the pixels; agreement with them "
        f"{before['mae_px']:.3f} px before, {after['mae_px']:.3f} px after), scored on `{adapted['test_split']}`.",
        "",
        "| Method | MAE | RMSE | 1PE | 2PE | Density |",
        "|---|---|---|---|---|---|",
        row("EV-MGDispNet before adaptation", "before"),
        row("EV-MGDispNet after adaptation", "after"),
        row("after adaptation, on the pixels SGBM answers", "after_on_sgbm_pixels"),
        *(
            [
                row("self-guided before adaptation", "before_self_guided"),
                row("self-guided after adaptation", "after_self_guided"),
            ]
            if "after_self_guided" in methods
            else []
        ),
        row("StereoSGBM on event counts (its own pixels)", "sgbm"),
        row("StereoSGBM, holes filled", "sgbm_filled"),
        "",
        f"Targets: MAE below SGBM's on its pixels {'met' if checks['mae_below_sgbm_on_its_pixels'] else 'NOT met'}, "
        f"1PE below SGBM's {'met' if checks['1pe_below_sgbm'] else 'NOT met'}, "
        f"no worse than before {'met' if checks['not_worse_than_before'] else 'NOT met'}.",
        "",
    ]


def _timing_row(name: str, value: float) -> str:
    """A row of the timings table; names end in their unit (``_s`` or ``_ms_per_frame``)."""
    if name.endswith("_ms_per_frame"):
        return f"| {name.removesuffix('_ms_per_frame').replace('_', ' ')} per frame | {value:.1f} ms |"
    return f"| {name.removesuffix('_s').replace('_', ' ')} | {value:.1f} s |"

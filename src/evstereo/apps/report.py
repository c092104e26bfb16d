"""Evaluation results as JSON and as markdown tables laid out like the paper's Tables 1, 3 and 4."""

from __future__ import annotations

import math
from collections.abc import Iterable

from evstereo.data.splits import CITY_GROUPS, city_of
from evstereo.metrics import MetricsTable
from evstereo.training.evaluation import ConsistencyScore, EvaluationResult

ALL = "All"
_SHORT = {"Interlaken": "Inter", "Thun": "Thun", "Zurich City": "City"}


def groups_present(table: MetricsTable) -> list[str]:
    """The city groups of the paper that the table's sequences fall into, plus other groups, in order."""
    present = {city_of(i.sequence) for i in table.images}
    ordered = [g for g in CITY_GROUPS if g in present]
    return ordered + sorted(present - set(CITY_GROUPS))


def _fmt(value: float, digits: int = 3) -> str:
    return (
        "n/a" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}f}"
    )


def disparity_summary(table: MetricsTable, night_sequences: Iterable[str] = ()) -> dict:
    """JSON-ready metrics: per sequence, per city group and All (pooled and per-image mean), and night."""
    by_city = table.grouped(city_of)
    result = {
        "sequences": {name: _as_dict(s) for name, s in table.grouped(lambda name: name).items()},
        "cities": {name: _as_dict(s) for name, s in by_city.items()},
        ALL: _as_dict(table.overall()),
    }
    night = table.subset(night_sequences)
    if night.images:
        result["night"] = _as_dict(night.overall())
    return result


def _as_dict(summary: dict) -> dict:
    return {kind: errors.as_dict() for kind, errors in summary.items()}


def consistency_summary(scores: list[ConsistencyScore]) -> dict:
    """Mean PSNR / SSIM of E_EAA per city group and All over the frames where both are finite.

    ``frames`` counts those frames and ``non_finite_frames`` the others (a NaN E_EAA, or an
    infinite PSNR); a group without a finite frame has PSNR and SSIM ``nan`` (``null`` in JSON).
    """
    groups: dict[str, list[ConsistencyScore]] = {}
    for score in scores:
        groups.setdefault(city_of(score.sequence), []).append(score)
        groups.setdefault(ALL, []).append(score)

    def mean(values: list[float]) -> float:
        return sum(values) / len(values) if values else math.nan

    summary = {}
    for name, group in groups.items():
        finite = [s for s in group if math.isfinite(s.psnr) and math.isfinite(s.ssim)]
        summary[name] = {
            "psnr": mean([s.psnr for s in finite]),
            "ssim": mean([s.ssim for s in finite]),
            "frames": len(finite),
            "non_finite_frames": len(group) - len(finite),
        }
    return summary


def table1_markdown(
    summary: dict, groups: list[str], kind: str = "pooled", label: str = "EV-MGDispNet"
) -> str:
    """Paper Table 1 layout: MAE and RMSE, then 1PE and 2PE, per city group and All."""
    columns = [_SHORT.get(g, g) for g in groups] + [ALL]
    cells = [summary["cities"].get(g, {}).get(kind, {}) for g in groups] + [summary[ALL][kind]]

    def block(first: str, second: str) -> list[str]:
        header = "| Method | " + " | ".join(f"{first} {c}" for c in columns) + " | "
        header += " | ".join(f"{second} {c}" for c in columns) + " |"
        rule = "|---" * (1 + 2 * len(columns)) + "|"
        row = f"| {label} | " + " | ".join(_fmt(c.get(first.lower())) for c in cells) + " | "
        row += " | ".join(_fmt(c.get(second.lower())) for c in cells) + " |"
        return [header, rule, row]

    lines = block("MAE", "RMSE") + [""] + block("1PE", "2PE")
    return "\n".join(lines)


def table3_markdown(summary: dict, kind: str = "pooled", label: str = "EV-MGDispNet") -> str:
    """Paper Table 3 layout (night scenes): 1PE, 2PE, MAE, RMSE."""
    night = summary.get("night", {}).get(kind)
    if night is None:
        return "(no night sequences in this split)"
    return "\n".join(
        [
            "| Night | 1PE | 2PE | MAE | RMSE |",
            "|---|---|---|---|---|",
            f"| {label} | {_fmt(night['1pe'])} | {_fmt(night['2pe'])} | {_fmt(night['mae'])} | {_fmt(night['rmse'])} |",
        ]
    )


def table4_markdown(consistency: dict, groups: list[str], label: str = "EV-MGDispNet") -> str:
    """Paper Table 4 layout: PSNR and SSIM of E_EAA per city group and All."""
    names = [g for g in groups if g in consistency] + [ALL]
    if ALL not in consistency:
        return "(no E_EAA consistency: the model has no E_EAA output or the split has no ground truth)"
    columns = [_SHORT.get(g, g) for g in names]
    header = "| E_EAA | " + " | ".join(f"PSNR {c}" for c in columns) + " | "
    header += " | ".join(f"SSIM {c}" for c in columns) + " |"
    rule = "|---" * (1 + 2 * len(columns)) + "|"
    row = f"| {label} | " + " | ".join(_fmt(consistency[n]["psnr"], 4) for n in names) + " | "
    row += " | ".join(_fmt(consistency[n]["ssim"], 4) for n in names) + " |"
    return "\n".join([header, rule, row])


def sequence_table_markdown(summary: dict, kind: str = "pooled") -> str:
    """One row per sequence: frames, MAE, RMSE, 1PE, 2PE."""
    lines = ["| Sequence | Frames | MAE | RMSE | 1PE | 2PE |", "|---|---|---|---|---|---|"]
    for name, entry in summary["sequences"].items():
        e = entry[kind]
        lines.append(
            f"| {name} | {e['num_images']} | {_fmt(e['mae'])} | {_fmt(e['rmse'])} | {_fmt(e['1pe'])} | {_fmt(e['2pe'])} |"
        )
    return "\n".join(lines)


def evaluation_markdown(result: EvaluationResult, summary: dict, consistency: dict, title: str) -> str:
    """The whole evaluation report: Tables 1, 3, 4 (pooled), per-image means, per sequence."""
    groups = groups_present(result.table)
    non_finite = summary[ALL]["pooled"].get("non_finite", 0)
    warning = (
        [
            f"**{non_finite} predicted pixels were NaN or infinite**: each counts as an error above every "
            "nPE threshold, and MAE and RMSE are infinite.",
            "",
        ]
        if non_finite
        else []
    )
    parts = [
        f"# {title}",
        "",
        "Disparity errors pooled over all valid pixels (MAE, RMSE in px; 1PE, 2PE in % of pixels).",
        "",
        *warning,
        "## Table 1 layout",
        "",
        table1_markdown(summary, groups),
        "",
        "Mean of per-image values (as the Concentration Net code reports them):",
        "",
        table1_markdown(summary, groups, kind="per_image_mean"),
        "",
        "## Table 3 layout (night sequences)",
        "",
        table3_markdown(summary),
        "",
        "## Table 4 layout (left-right consistency of E_EAA)",
        "",
        table4_markdown(consistency, groups),
        "",
        "## Per sequence",
        "",
        sequence_table_markdown(summary),
        "",
    ]
    return "\n".join(parts)

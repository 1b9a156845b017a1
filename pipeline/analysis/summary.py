"""The readable table ``vdop-doe analyze`` prints: display units at this edge only."""
from __future__ import annotations

import math

from ..recording import display_unit

__all__ = ["summary_text"]

# indices that carry the metric's unit (converted for display); the others are dimensionless
_IN_METRIC_UNITS = {"mu", "mu_star", "sigma", "delta", "main_effect"}


def _unit(metric: str) -> tuple[str, float]:
    _, unit, scale = display_unit(metric)
    if metric in ("oscillating", "stable"):
        return "probability", 1.0
    return unit, scale


def _cell(value: float, low: float, high: float, scale: float) -> str:
    if not math.isfinite(value):
        return "n/a"
    text = f"{value * scale:.3g}"
    if math.isfinite(low) and math.isfinite(high):
        text += f" ±{(high - low) / 2 * abs(scale):.2g}"
    return text


def _level_row(row: str, kind: str | None, level: float, scale: float) -> str:
    """A level's row as the run labels write it (designs.Factor.level_label): a factor given by
    ``values`` as ``key=0.5`` (the absolute value), one given by ``scale`` as ``key x1.5``."""
    if kind == "values" and math.isfinite(level):
        return f"{row}={level:g}"
    return f"{row} x{scale:g}" if math.isfinite(scale) else row


def summary_text(analysis) -> str:
    """One block per metric: factors as rows, indices as columns, ``value ±half-width``."""
    frame = analysis.indices
    dropped = getattr(analysis, "dropped", None)
    runs = (f"{analysis.n_runs} of {dropped.n_design_runs} runs ({dropped.n_runs} dropped: --drop-failed)"
            if dropped is not None else f"{analysis.n_runs} runs")
    lines = [f"{analysis.folder}: {analysis.design} design, {runs}, method {analysis.method}"]
    for metric, block in frame.groupby("metric", sort=False):
        unit, scale = _unit(metric)
        lines.append("")
        with_unit = unit and block["index"].isin(_IN_METRIC_UNITS).any()
        lines.append(f"{metric}" + (f" [{unit}]" if with_unit else ""))
        table = block.copy()
        table["cell"] = [
            _cell(v, lo, hi, scale if idx in _IN_METRIC_UNITS else (100.0 if idx == "relative" else 1.0))
            + ("%" if idx == "relative" and math.isfinite(v) else "")
            for v, lo, hi, idx in zip(table["value"], table["conf_low"], table["conf_high"], table["index"])]
        table["row"] = [f if not isinstance(f2, str) else f"{f} x {f2}"
                        for f, f2 in zip(table["factor"], table["factor_2"])]
        if table["scale"].notna().any() or table["level"].notna().any():
            kinds = getattr(analysis, "factor_kinds", {})
            table["row"] = [_level_row(r, kinds.get(f), lv, s)
                            for r, f, lv, s in zip(table["row"], table["factor"], table["level"], table["scale"])]
        pivot = table.pivot_table(index="row", columns="index", values="cell", aggfunc="first", sort=False)
        pivot = pivot.fillna("")
        pivot.index.name = None
        pivot.columns.name = None
        lines += ["  " + line for line in pivot.to_string().splitlines()]
    for metric, why in analysis.not_analysable.items():
        lines.append(f"not analysable: {metric}: {why}")
    lines += analysis.notes
    if analysis.verdict:
        lines.append(analysis.verdict)
    lines.append("wrote: " + ", ".join(p.name for p in analysis.files))
    return "\n".join(lines)

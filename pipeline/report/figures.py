"""The report's figures: one function per picture over the stored (tidy) data, matplotlib Agg.

Every figure is returned as a :class:`Figure`: a PNG embedded as base64 and the sha256 of the
numbers it drew (``data_sha256``), so a test can tell that a figure follows the stored data.
Units are converted here, at the edge: bar, L/min, rpm, pu; a factor's axis carries its SI unit
(:func:`factor_label`) and is logarithmic where its values span a decade or more (:func:`log_axis`).
A panel with nothing to draw (a metric no run has, e.g. a steady study's ``energy_saved_j``) is
left out, and the caption says so.
"""
from __future__ import annotations

import base64
import hashlib
import io
import math
import re
from dataclasses import dataclass

import numpy as np
import pandas as pd

from model.params import unit_of

from ..recording import display_unit, nan_percentiles

__all__ = ["Figure", "overlay", "bands", "index_bars", "index_heatmap", "convergence", "time_resolved",
           "scatter_matrix", "design_space", "steady_curves", "PANELS", "factor_label", "log_axis",
           "with_data", "axis_exponent", "LOG_RATIO"]

# (column, axis label, display scale): the thesis' Figs 3.2-3.5 and 3.11-3.14 quantities
PANELS = (("gallery_pressure_pa", "gallery pressure [bar]", 1e-5),
          ("eccentricity_pu", "eccentricity e/e_max [pu]", 1.0),
          ("valve_opening_pu", "valve opening h/d_h [pu]", 1.0),
          ("flows", "flow [L/min]", 6e4))
FLOWS = (("pump_flow_m3s", "pump"), ("engine_flow_m3s", "to engine"), ("control_flow_m3s", "control"))
X_LABELS = {"engine_speed_rpm": "engine speed [rpm]", "time_s": "time [s]"}
STATUS_COLOURS = {"regulating": "#1f77b4", "not regulating": "#ff7f0e", "oscillating": "#d62728",
                  "failed": "#000000"}
WIDTH_IN = 11.0
MAP_MAX_POINTS = 3000
# a factor whose largest value is at least this many times its smallest (all > 0) is drawn on a
# log axis: on a linear one its lower decade is squeezed into the first tenth of the panel
LOG_RATIO = 10.0


@dataclass(frozen=True)
class Figure:
    id: str
    title: str
    caption: str
    png_base64: str
    data_sha256: str


def _digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(np.asarray(a, dtype=np.float64)).tobytes())
    return h.hexdigest()


def _finish(fig, fig_id: str, title: str, caption: str, data) -> Figure:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=96, bbox_inches="tight")
    plt.close(fig)
    return Figure(fig_id, title, caption, base64.b64encode(buf.getvalue()).decode("ascii"), _digest(*data))


def _figure(rows: int, cols: int, height_per_row: float = 3.0, sharex: bool | str = False):
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, cols, figsize=(WIDTH_IN, height_per_row * rows), squeeze=False,
                             layout="constrained", sharex=sharex)
    return fig, axes


def _colours(n: int):
    import matplotlib

    cmap = matplotlib.colormaps["viridis"]
    return [cmap(i / (n - 1) if n > 1 else 0.5) for i in range(n)]


def _unit_text(unit: str) -> str:
    """'m2/s' -> 'm²/s', 'degC' -> '°C' (the pump file's plain unit spellings, as printed)."""
    if unit == "degC":
        return "°C"
    return re.sub(r"(?<=[A-Za-z])[23]", lambda m: "²" if m.group() == "2" else "³", unit)


_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def factor_label(key: str, exponent: int = 0) -> str:
    """The axis label of a factor: its dotted key and its SI unit, ``spool.spring_rate [N/m]``
    (``[-]`` dimensionless; the bare key where :func:`model.params.unit_of` does not know it);
    ``exponent`` n: the ticks are in 10^n of the unit, ``spool.precompression [10⁻³ m]``."""
    unit = unit_of(key)
    power = f"10{str(exponent).translate(_SUPERSCRIPT)}" if exponent else ""
    if unit is None:
        return f"{key} [{power}]" if power else key
    text = _unit_text(unit)
    return f"{key} [{' '.join(p for p in (power, text) if p) or '-'}]"


def axis_exponent(values) -> int:
    """The power of ten (a multiple of 3) a linear axis' ticks are given in: 0 while the largest
    value |v| is within 0.01..10 000 (plain ticks read well), else the engineering exponent of it
    (2e-3 m -> -3: ticks 2.0, 2.5 in 10⁻³ m -- not "0.0025", nor "2.5m", which reads as metres)."""
    v = np.abs(np.asarray(values, dtype=np.float64))
    v = v[np.isfinite(v)]
    top = v.max() if v.size else 0.0
    if top == 0.0 or 1e-2 <= top < 1e4:
        return 0
    return 3 * math.floor(math.log10(top) / 3)


def log_axis(values) -> bool:
    """Whether a factor's values are drawn on a log axis: all finite ones > 0 and spanning
    :data:`LOG_RATIO` (10x) or more."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return bool(v.size and v.min() > 0.0 and v.max() >= LOG_RATIO * v.min())


def with_data(runs: pd.DataFrame, metrics: list[str]) -> list[str]:
    """The metrics of ``metrics`` that some run has a finite value of (the others' panels would be
    empty: a steady study has no ``energy_saved_j``)."""
    out = []
    for m in metrics:
        if m in runs and np.isfinite(pd.to_numeric(runs[m], errors="coerce").to_numpy(dtype=np.float64, na_value=np.nan)).any():
            out.append(m)
    return out


# ------------------------------------------------------------------------- traces


def _columns(panel: str) -> list[str]:
    return [c for c, _ in FLOWS] if panel == "flows" else [panel]


def _finite(values) -> bool:
    return bool(np.isfinite(np.asarray(values, dtype=np.float64)).any())


def _panel_axes(panels: list):
    """A 2-column grid of one axes per panel (one column for a single panel), the spare cell hidden."""
    n = max(len(panels), 1)
    cols = 2 if n > 1 else 1
    fig, axes = _figure(math.ceil(n / cols), cols)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    return fig, list(axes.flat)[: len(panels)]


def _left_out_note(left_out: list) -> str:
    return f" Left out (no run has a value): {', '.join(label for _, label, _ in left_out)}." if left_out else ""


def overlay(fig_id: str, title: str, traces: list[tuple[str, pd.DataFrame]], x: str, caption: str) -> Figure:
    """Gallery pressure, eccentricity, valve opening and flows of a few runs against ``x``, one
    colour per run (levels in order), legend by run label; a panel none of the runs has a value
    of is left out."""
    panels = [p for p in PANELS if any(c in frame and _finite(frame[c]) for _, frame in traces for c in _columns(p[0]))]
    fig, axes = _panel_axes(panels)
    data = []
    colours = _colours(len(traces))
    for (label, frame), colour in zip(traces, colours):
        xv = frame[x].to_numpy()
        data.append(xv)
        for ax, (column, _, scale) in zip(axes, panels):
            if column == "flows":
                for (col, _), style in zip(FLOWS, ("-", "--", ":")):
                    if col in frame:
                        ax.plot(xv, frame[col] * scale, style, color=colour, lw=1.2)
                        data.append(frame[col].to_numpy())
            elif column in frame:
                ax.plot(xv, frame[column] * scale, color=colour, lw=1.4, label=label)
                data.append(frame[column].to_numpy())
    for ax, (_, ylabel, _) in zip(axes, panels):
        ax.set_xlabel(X_LABELS[x])
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    lines = [ax for ax, p in zip(axes, panels) if p[0] != "flows"]
    if len(traces) <= 12 and lines:
        lines[0].legend(fontsize=8, loc="best")
    for ax, p in zip(axes, panels):
        if p[0] == "flows":         # the flows panel: line style = which flow
            for (_, name), style in zip(FLOWS, ("-", "--", ":")):
                ax.plot([], [], style, color="0.3", label=name)
            ax.legend(fontsize=7, loc="best")
    fig.suptitle(title)
    return _finish(fig, fig_id, title, caption + _left_out_note([p for p in PANELS if p not in panels]), data)


def bands(fig_id: str, title: str, x: np.ndarray, mats: dict[str, np.ndarray], base: pd.DataFrame | None,
          xname: str, caption: str) -> Figure:
    """Median and 5-95 % band of each signal over all runs (no spaghetti), plus the base run; a
    panel none of the runs has a value of is left out."""
    panels = [p for p in PANELS if any(c in mats and _finite(mats[c]) for c in _columns(p[0]))]
    fig, axes = _panel_axes(panels)
    data = [x]
    for ax, (column, ylabel, scale) in zip(axes, panels):
        for col, colour in zip(_columns(column), ("#1f77b4", "#2ca02c", "#9467bd")):
            if col not in mats:
                continue
            with np.errstate(all="ignore"):
                p05, p50, p95 = nan_percentiles(mats[col].astype(np.float64), [5, 50, 95], axis=0, overwrite_input=True)
            data += [p05, p50, p95]
            name = dict(FLOWS).get(col, "")
            ax.fill_between(x, p05 * scale, p95 * scale, color=colour, alpha=0.25,
                            label=f"{name} 5-95 %".strip())
            ax.plot(x, p50 * scale, color=colour, lw=1.4, label=f"{name} median".strip())
            if base is not None and col in base:
                ax.plot(base[xname], base[col] * scale, color="k", lw=1.0, ls="--",
                        label=f"{name} base".strip())
                data.append(base[col].to_numpy())
        ax.set_xlabel(X_LABELS[xname])
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(title)
    return _finish(fig, fig_id, title, caption + _left_out_note([p for p in PANELS if p not in panels]), data)


# -------------------------------------------------------------------- sensitivity


# SI suffixes of metrics that the recordings' display units do not convert (drawn as stored)
SI_SUFFIXES = {"_j": "J", "_hz": "Hz", "_ratio": "-"}


def _metric_label(metric: str) -> str:
    """'regulated_pressure [bar]', 'energy_saved [J]', 'least_damped_damping_ratio [-]'."""
    if metric == "oscillating":
        return "oscillating [probability]"
    name, unit, _ = display_unit(metric)
    if unit:
        return f"{name} [{unit}]"
    for suffix, si in SI_SUFFIXES.items():
        if metric.endswith(suffix) and len(metric) > len(suffix):
            return f"{metric if si == '-' else metric[: -len(suffix)]} [{si}]"
    return metric


def index_bars(fig_id: str, table: pd.DataFrame, metrics: list[str], indices: list[str], caption: str) -> Figure:
    """Bars of the indices of each factor with their confidence intervals, one panel per metric."""
    n = len(metrics)
    cols = 2 if n > 1 else 1
    fig, axes = _figure(math.ceil(n / cols), cols, 3.2)
    data = []
    for ax, metric in zip(axes.flat, metrics):
        block = table[(table["metric"] == metric) & table["index"].isin(indices) & table["factor_2"].isna()]
        factors = list(dict.fromkeys(block["factor"]))
        width = 0.8 / max(len(indices), 1)
        for i, index in enumerate(indices):
            rows = block[block["index"] == index].set_index("factor").reindex(factors)
            pos = np.arange(len(factors)) + (i - (len(indices) - 1) / 2) * width
            value = rows["value"].to_numpy(dtype=float)
            err = np.vstack([value - rows["conf_low"].to_numpy(dtype=float),
                             rows["conf_high"].to_numpy(dtype=float) - value])
            err = np.where(np.isfinite(err), err, 0.0)
            ax.barh(pos, value, height=width, xerr=err, capsize=2, label=index)
            data += [value, err]
        ax.set_yticks(np.arange(len(factors)), factors, fontsize=8)
        ax.invert_yaxis()
        ax.axvline(0.0, color="k", lw=0.6)
        ax.set_title(_metric_label(metric), fontsize=9)
        ax.grid(alpha=0.3, axis="x")
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    return _finish(fig, fig_id, "Sensitivity indices with confidence intervals", caption, data)


def index_heatmap(fig_id: str, table: pd.DataFrame, index: str, caption: str) -> Figure:
    """Metrics x factors map of one index (for many factors and metrics at a glance)."""
    block = table[(table["index"] == index) & table["factor_2"].isna()]
    grid = block.pivot_table(index="metric", columns="factor", values="value", aggfunc="first", sort=False)
    # a metric (row) or factor (column) with no index at all is left out: a blank band reads as 0
    empty = [str(m) for m, v in block.groupby("metric", sort=False)["value"] if not v.notna().any()]
    grid = grid.dropna(axis=0, how="all").dropna(axis=1, how="all")
    if empty:
        caption += f" Left out (no index): {', '.join(empty)}."
    fig, axes = _figure(1, 1, max(2.5, 0.35 * len(grid) + 1.5))
    ax = axes[0, 0]
    values = grid.to_numpy(dtype=float)
    limit = np.nanmax(np.abs(values)) if np.isfinite(values).any() else 1.0
    image = ax.imshow(values, cmap="RdBu_r", vmin=-limit, vmax=limit, aspect="auto")
    ax.set_xticks(np.arange(grid.shape[1]), grid.columns, rotation=30, ha="right", fontsize=8)
    ax.set_yticks(np.arange(grid.shape[0]), grid.index, fontsize=8)
    for (i, j), v in np.ndenumerate(values):
        if np.isfinite(v):
            ax.text(j, i, f"{v:.2g}", ha="center", va="center", fontsize=7)
    fig.colorbar(image, ax=ax, label=index)
    return _finish(fig, fig_id, f"{index} of every metric and factor", caption, [values])


def convergence(fig_id: str, table: pd.DataFrame, metrics: list[str], index: str, caption: str) -> Figure:
    """Each factor's index against the design size, with its CI, one panel per metric."""
    n = len(metrics)
    cols = 2 if n > 1 else 1
    fig, axes = _figure(math.ceil(n / cols), cols, 3.0)
    data = []
    for ax, metric in zip(axes.flat, metrics):
        block = table[(table["metric"] == metric) & (table["index"] == index) & table["factor_2"].isna()]
        factors = list(dict.fromkeys(block["factor"]))
        for factor, colour in zip(factors, _colours(len(factors))):
            rows = block[block["factor"] == factor].sort_values("size")
            ax.fill_between(rows["size"], rows["conf_low"], rows["conf_high"], color=colour, alpha=0.2)
            ax.plot(rows["size"], rows["value"], "o-", color=colour, label=factor, ms=3)
            data += [rows["size"].to_numpy(), rows["value"].to_numpy()]
        ax.set_xscale("log", base=2)
        ax.set_xlabel("design size")
        ax.set_ylabel(index)
        ax.set_title(_metric_label(metric), fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    return _finish(fig, fig_id, f"Convergence of {index} with the design size", caption, data)


def time_resolved(fig_id: str, table: pd.DataFrame, index: str, x: np.ndarray | None, xname: str,
                  caption: str) -> Figure:
    """``index`` of every factor over the cycle, one panel per signal (x: speed at each output time)."""
    signals = list(dict.fromkeys(table["signal"]))
    fig, axes = _figure(len(signals), 1, 2.6)
    data = []
    for ax, signal in zip(axes[:, 0], signals):
        block = table[(table["signal"] == signal) & (table["index"] == index)]
        factors = list(dict.fromkeys(block["factor"]))
        for factor, colour in zip(factors, _colours(len(factors))):
            rows = block[block["factor"] == factor].sort_values("time_s")
            xv = rows["time_s"].to_numpy() if x is None else x[: len(rows)]
            ax.plot(xv, rows["value"], color=colour, lw=1.2, label=factor)
            data += [rows["value"].to_numpy()]
        ax.set_ylabel(f"{index} of {display_unit(signal)[0]}", fontsize=8)
        ax.set_xlabel(X_LABELS[xname if x is not None else "time_s"])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    return _finish(fig, fig_id, f"Time-resolved {index}", caption, data)


def scatter_matrix(fig_id: str, runs: pd.DataFrame, factors: list[str], metrics: list[str], caption: str) -> Figure:
    """The design-space map (:func:`design_space`) as a report figure."""
    fig, caption, data = design_space(runs, factors, metrics, caption)
    return _finish(fig, fig_id, "Where in the design space the pump works", caption, data)


def design_space(runs: pd.DataFrame, factors: list[str], metrics: list[str], caption: str = ""):
    """Each metric against each factor, runs coloured by what the pump did: regulating, not
    regulating (no regulated pressure), oscillating (a steady study's run: unstable at some speed),
    failed (drawn on the lower edge: no metrics).  Returns the matplotlib figure, the caption
    (with the runs' counts and what was left out) and the numbers drawn.

    A metric no run has a value of gets no row (:func:`with_data`); each factor's axis is labelled
    with its unit and logarithmic where it spans a decade (:func:`log_axis`); the legend sits above
    the panels, outside every axes, so it hides no point."""
    from matplotlib.ticker import FuncFormatter, MaxNLocator

    left_out = [m for m in metrics if m not in with_data(runs, metrics)]
    metrics = [m for m in metrics if m not in left_out]
    if left_out:
        caption += (f" Left out (no run has a value): {', '.join(left_out)}.")
    # one x range per factor down its column (a run a metric lacks must not shift that panel's axis)
    fig, axes = _figure(max(len(metrics), 1), len(factors), 2.0, sharex="col")
    oscillating = runs.get("oscillating", pd.Series(False, index=runs.index)).fillna(False).astype(bool)
    if "stable" in runs:            # steady studies: the linearised loop is unstable, so it oscillates
        oscillating = oscillating | ~runs["stable"].fillna(True).astype(bool)
    regulated = runs["regulated_pressure_pa"] if "regulated_pressure_pa" in runs else pd.Series(np.nan, index=runs.index)
    state = np.where(runs["status"] != "ok", "failed",
                     np.where(oscillating,
                              "oscillating",
                              np.where(regulated.isna(), "not regulating", "regulating")))
    # beyond MAP_MAX_POINTS regulating runs, every k-th of them is drawn (all the others always)
    drawn = np.ones(len(runs), dtype=bool)
    regulating = np.flatnonzero(state == "regulating")
    if len(regulating) > MAP_MAX_POINTS:
        drawn[regulating] = False
        drawn[regulating[:: math.ceil(len(regulating) / MAP_MAX_POINTS)]] = True
        caption += f" {int(drawn[regulating].sum())} of the {len(regulating)} regulating runs are drawn."
    data = []
    logs = {f: log_axis(runs[f].to_numpy(dtype=float)) for f in factors}
    exponents = {f: 0 if logs[f] else axis_exponent(runs[f].to_numpy(dtype=float)) for f in factors}
    for i, metric in enumerate(metrics):
        _, unit, scale = display_unit(metric)
        y = runs[metric].astype("float64").to_numpy() * scale
        finite = y[np.isfinite(y)]
        floor = finite.min() if finite.size else 0.0
        data.append(np.nan_to_num(y, nan=-1.0))
        for j, factor in enumerate(factors):
            ax = axes[i, j]
            xv = runs[factor].to_numpy(dtype=float)
            for name, colour in STATUS_COLOURS.items():
                rows = (state == name) & drawn
                if not rows.any():
                    continue
                # a failed run has no metrics: drawn on the lower edge; an undefined metric of a run
                # that ran (no regulated pressure without regulation) is not drawn
                yy = np.full(rows.sum(), floor) if name == "failed" else y[rows]
                ax.scatter(xv[rows], yy, s=8 if name != "failed" else 18, color=colour,
                           marker="x" if name == "failed" else "o", label=f"{name} ({int((state == name).sum())})",
                           alpha=0.8, linewidths=1)
            if logs[factor]:
                ax.set_xscale("log")
            else:           # few ticks, in 10^n of the unit: 0.0012-like labels run into each other
                ax.xaxis.set_major_locator(MaxNLocator(nbins=4))
                if exponents[factor]:
                    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _, n=exponents[factor]: f"{v / 10.0 ** n:g}"))
            if i == len(metrics) - 1:
                ax.set_xlabel(factor_label(factor, exponents[factor]), fontsize=7)
            if j == 0:
                ax.set_ylabel(_metric_label(metric), fontsize=7)
            ax.tick_params(labelsize=6)
            ax.grid(alpha=0.3)
    handles, labels = [], []
    for ax in axes.flat:
        for hh, ll in zip(*ax.get_legend_handles_labels()):
            if ll not in labels:
                handles.append(hh)
                labels.append(ll)
    if handles:     # "outside": constrained layout keeps a band above the panels for it
        fig.legend(handles, labels, loc="outside upper center", ncol=4, fontsize=8)
    codes = {name: k for k, name in enumerate(STATUS_COLOURS)}
    data.append(np.array([codes[s] for s in state], dtype=float))
    counts = ", ".join(f"{name} {int((state == name).sum())}" for name in STATUS_COLOURS)
    return fig, f"{caption} Runs: {counts}.", data


def steady_curves(fig_id: str, frame: pd.DataFrame, caption: str) -> Figure:
    """Static equilibrium of the base pump against engine speed: pressure, eccentricity, control flow."""
    fig, axes = _figure(1, 3, 3.2)
    n = frame["engine_speed_rpm"].to_numpy()
    series = ((frame["gallery_pressure_pa"] * 1e-5, "gallery pressure [bar]"),
              (frame["eccentricity_pu"], "eccentricity e/e_max [pu]"),
              (frame["control_flow_m3s"] * 6e4, "control flow [L/min]"))
    for ax, (values, label) in zip(axes[0], series):
        ax.plot(n, values, color="#1f77b4", lw=1.5)
        ax.set_xlabel("engine speed [rpm]")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    return _finish(fig, fig_id, "Steady characteristic of the base pump", caption,
                   [n] + [np.asarray(v) for v, _ in series])

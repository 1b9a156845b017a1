"""``report.html``: one self-contained page of a study, read like the thesis' results chapter.

Sections (each a ``<section id=...>``; each figure a ``<figure id="fig-..." data-sha256=...>``
whose PNG is embedded as base64, so the page needs no network and no other file):

* ``header``: study, design, runs by status, solver, versions, git commit, wall time;
* ``traces``: gallery pressure, e/e_max, h/d_h and flows against engine speed (ramps, steady
  studies) or time (tables, steps) -- one figure per factor for one-at-a-time studies, all runs
  overlaid for small studies, median and 5-95 % bands plus the base pump for large ones;
* ``sensitivity``: the indices with their CIs, a metric x factor map, the convergence of the
  indices with the design size and the time-resolved indices (the analysis is run when missing);
* ``map``: each key metric against each factor, failed / oscillating / non-regulating runs marked;
* ``steady``: the base pump's static characteristic;
* ``runs``: the runs table in bar / rpm, with the failed runs' messages.
"""
from __future__ import annotations

import html
import math
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd

from .. import store
from ..analysis.study import writable_folder
from . import data as rdata
from . import figures as figs

__all__ = ["build_report", "SECTIONS", "HEADLINE_INDEX"]

SECTIONS = ("header", "traces", "sensitivity", "map", "steady", "runs")
# per method: the indices drawn as bars, and the one index of the heat map / convergence / time plots
BAR_INDICES = {"sobol": ["S1", "ST"], "morris": ["mu_star", "sigma"], "prcc": ["prcc"],
               "one_at_a_time": ["elasticity_fit"], "anova": ["main_share"]}
HEADLINE_INDEX = {"sobol": "ST", "morris": "mu_star", "prcc": "prcc", "one_at_a_time": "elasticity_fit",
                  "anova": "main_share"}
TABLE_MAX_ROWS = 300
TABLE_METRICS = (("regulated_pressure_pa", "regulated [bar]"), ("cracking_speed_rpm", "cracking [rpm]"),
                 ("onset_speed_rpm", "onset [rpm]"), ("max_gallery_pressure_pa", "max P_g [bar]"),
                 ("min_eccentricity_pu", "min e [pu]"), ("oscillating", "oscillating"),
                 ("stable", "stable"), ("unstable_from_rpm", "unstable from [rpm]"),   # steady studies
                 ("energy_saved_j", "energy saved [J]"))

CSS = """
body { font-family: -apple-system, 'Segoe UI', Helvetica, Arial, sans-serif; margin: 0 auto; max-width: 1160px;
       padding: 16px 20px; color: #222; line-height: 1.4; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { border-bottom: 1px solid #ccc; margin-top: 1.6em; }
figure { margin: 1em 0; page-break-inside: avoid; } figure img { max-width: 100%; height: auto; }
figcaption { font-size: 0.9em; color: #555; }
table { border-collapse: collapse; font-size: 0.82em; } td, th { border: 1px solid #ddd; padding: 2px 6px; }
th { background: #f3f3f3; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.failed td { background: #fbe3e3; } .note { color: #8a5a00; } dl { display: grid;
grid-template-columns: max-content auto; gap: 2px 16px; } dt { font-weight: 600; } dd { margin: 0; }
@media print { body { max-width: none; } h2 { page-break-after: avoid; } }
"""


def build_report(folder: str | Path, *, analyze: bool = True, out: str | Path | None = None) -> Path:
    """Write ``<folder>/report.html`` (or ``<out>/report.html``: the study folder is then only
    read, and an analysis the report runs is written there too) and return its path."""
    t0 = time.perf_counter()
    study = rdata.load(folder)
    # a folder the page cannot be written into fails now, not after every figure is drawn
    target = writable_folder(Path(out) if out is not None else study.layout.root)
    study.analysis_out = target
    notes: list[str] = []
    parts = [_header(study), _section("traces", "Pressure, eccentricity, valve opening and flows", _traces(study))]
    parts.append(_section("sensitivity", "Sensitivity", _sensitivity(study, analyze, notes)))
    parts.append(_section("map", "Design-space map", _map(study)))
    parts.append(_section("steady", "Steady characteristic of the base pump", _steady(study, notes)))
    parts.append(_section("runs", "Runs", [_runs_table(study)]))
    body = "\n".join(parts)
    if notes:
        body += "\n" + "".join(f'<p class="note">{html.escape(n)}</p>' for n in notes)
    page = (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>{html.escape(study.manifest['study']['name'])}: vdop-doe report</title>"
            f"<style>{CSS}</style></head><body>\n{body}\n"
            f"<p class=\"note\">written by vdop-doe report in {time.perf_counter() - t0:.1f} s from the files "
            f"in {html.escape(str(study.folder))}</p></body></html>\n")
    path = target / "report.html"
    store.atomic_write(path, lambda tmp: tmp.write_text(page, encoding="utf-8"))
    return path


# ---------------------------------------------------------------------------- sections


def _section(sid: str, title: str, items: list) -> str:
    inner = "\n".join(_figure_html(i) if isinstance(i, figs.Figure) else i for i in items)
    return f'<section id="{sid}">\n<h2>{html.escape(title)}</h2>\n{inner}\n</section>'


def _figure_html(fig: figs.Figure) -> str:
    return (f'<figure id="{html.escape(fig.id)}" data-sha256="{fig.data_sha256}">'
            f'<img alt="{html.escape(fig.title)}" src="data:image/png;base64,{fig.png_base64}">'
            f"<figcaption>{html.escape(fig.caption)}</figcaption></figure>")


def _header(study: rdata.StudyData) -> str:
    m, s = study.manifest, study.manifest["study"]
    counts = study.runs["status"].value_counts().to_dict()
    versions = m.get("versions", {})
    git = m.get("git", {}) or {}
    wall = (m.get("timings") or {}).get("wall_s")
    options = ", ".join(f"{k}={v}" for k, v in s["design"].items() if k != "name")
    rows = {
        "description": s.get("description") or "",
        "design": f"{s['design']['name']} ({options})" if options else s["design"]["name"],
        "factors": ", ".join(study.factors) or "none",
        "runs": f"{len(study.runs)}: " + ", ".join(f"{n} {k}" for k, n in counts.items()),
        **({"warnings": _warnings_text(study.runs)} if "n_warnings" in study.runs else {}),
        "scenario": _scenario_text(s["scenario"]),
        "solver": _solver_text(s, m.get("solver_options_used")),
        "pump": f"{s.get('pump')}",
        "versions": ", ".join(f"{k} {v}" for k, v in versions.items() if v),
        "git commit": f"{git.get('commit') or 'unknown'}" + (" (uncommitted changes)" if git.get("dirty") else ""),
        "wall time": f"{wall:.1f} s (last run, {m.get('finished_at', '')})" if wall is not None else "n/a",
    }
    items = "".join(f"<dt>{html.escape(k)}</dt><dd>{html.escape(str(v))}</dd>" for k, v in rows.items())
    return (f'<section id="header"><h1>{html.escape(s["name"])}</h1><dl>{items}</dl></section>')


def _warnings_text(runs: pd.DataFrame) -> str:
    """'3 of 12 runs: speed_above_max 3, window_law_bound 1' (runs.parquet's n_warnings and warnings)."""
    n = pd.to_numeric(runs["n_warnings"], errors="coerce").fillna(0)
    warned = runs[n > 0]
    if not len(warned):
        return "none"
    codes = pd.Series([c for text in warned.get("warnings", pd.Series(dtype="string")).fillna("")
                       for c in str(text).split(",") if c]).value_counts()
    return f"{len(warned)} of {len(runs)} runs" + (": " + ", ".join(f"{c} {k}" for c, k in codes.items())
                                                   if len(codes) else "")


def _dropped_text(indices: pd.DataFrame) -> str:
    """'3 runs dropped from the analysis' -- sensitivity.parquet's n_dropped (failed runs, the rest
    of a Saltelli block or Morris trajectory that held one, runs where the metric is undefined),
    per metric where they differ; "" when none was (or the table predates the column)."""
    if "n_dropped" not in indices:
        return ""
    per = pd.to_numeric(indices["n_dropped"], errors="coerce").fillna(0).groupby(indices["metric"], sort=False).max()
    per = per[per > 0].astype(int)
    if per.empty:
        return ""
    if per.nunique() == 1 and len(per) == indices["metric"].nunique():     # the same runs for every metric
        return _runs_dropped(int(per.iloc[0]))
    return "; ".join(f"{metric}: {_runs_dropped(k)}" for metric, k in per.items())


def _runs_dropped(k: int) -> str:
    return f"{k} run{'s' if k != 1 else ''} dropped from the analysis"


def _solver_text(study: dict, used: dict | None) -> str:
    """'fast: rtol 0.0001, atol_pu 1e-06 (its defaults)' -- the tolerances the runs used (a manifest
    written before they were recorded: the options the study gave)."""
    given = study.get("solver_options") or {}
    if not used:
        return f"{study.get('solver')} {given or ''}".strip()
    shown = [k for k in ("method", "rtol", "atol_pu", "max_step_s") if k in used
             and not (k == "max_step_s" and used[k] == "inf") and not (k == "method" and study.get("solver") == "fast")]
    text = f"{study.get('solver')}: " + ", ".join(f"{k} {used[k]:g}" if isinstance(used[k], (int, float))
                                                 else f"{k} {used[k]}" for k in shown)
    return text + (f" (solver_options: {', '.join(sorted(given))})" if given else " (its defaults)")


def _scenario_text(scenario: dict) -> str:
    profile = dict(scenario["profile"])
    kind = profile.pop("kind", "")
    return f"{kind} " + ", ".join(f"{k}={v}" for k, v in profile.items()) + \
        f"; output {scenario.get('output_rate_hz', '')} Hz"


def _traces(study: rdata.StudyData) -> list:
    x = study.x_column
    against = "engine speed (thesis' P_g(n) view)" if x == "engine_speed_rpm" else "time"
    if not len(study.ok_runs):
        return ["<p>No finished run has a time series.</p>"]
    if study.large:
        base, note = _base_trace(study)
        caption = (f"Median and 5-95 % band of {len(study.ok_runs)} runs against {against}; dashed: {note}.")
        return [figs.bands("fig-bands", f"{study.manifest['study']['name']}: all runs", study.band_x[x],
                           study.bands, base, x, caption)]
    runs = study.ok_runs
    if study.design == "one_at_a_time" and "varied" in runs and study.factors:
        out = []
        base = runs[runs["label"] == "base"]
        for factor in study.factors:
            rows = pd.concat([base, runs[runs["varied"] == factor]]).sort_values(factor)
            traces = [(label, study.traces[rid]) for rid, label in zip(rows["run_id"], rows["label"])]
            out.append(figs.overlay(f"fig-overlay-{factor}", figs.factor_label(factor), traces, x,
                                    f"{factor} at each level (the others at base) against {against}; one colour "
                                    "per level, low to high."))
        return out
    traces = [(label, study.traces[rid]) for rid, label in zip(runs["run_id"], runs["label"])]
    return [figs.overlay("fig-overlay", study.manifest["study"]["name"], traces, x,
                         f"Every run against {against}, coloured in design order.")]


def _base_trace(study: rdata.StudyData):
    base = study.ok_runs[study.ok_runs["label"] == "base"]
    if len(base):
        frame = rdata._read_one(study.layout, base["run_id"].iloc[0])
        return frame, "the base run"
    from ..analysis.timeresolved import simulate_base

    frame, note = simulate_base(study.manifest)
    return frame, (note if frame is not None else f"no base run ({note})")


def _sensitivity(study: rdata.StudyData, analyze: bool, notes: list[str]) -> list:
    # the analysis --out wrote beside the page, else the study folder's own
    where = rdata.analysis_folder(study.layout, study.analysis_out)
    tables = rdata.sensitivity_tables(study.layout, where)
    stale = "indices" in tables and os.path.getmtime(where / "sensitivity.parquet") < \
        os.path.getmtime(study.layout.runs_parquet)
    if ("indices" not in tables or stale) and analyze:
        from ..analysis import AnalysisError, AnalysisOptions, analyze_study

        try:
            analyze_study(study.folder, AnalysisOptions(out=study.analysis_out))
            notes.append("the sensitivity analysis was run for this report (vdop-doe analyze, default options)")
        except AnalysisError as err:
            return [f"<p>Not available: {html.escape(str(err))}</p>"]
        tables = rdata.sensitivity_tables(study.layout, study.analysis_out)
    if "indices" not in tables or tables["indices"].empty:
        return ["<p>Not available: run <code>vdop-doe analyze</code> first.</p>"]
    indices = tables["indices"]
    method = str(indices["method"].iloc[0])
    drawn = indices[indices["index"].isin(BAR_INDICES[method]) & indices["value"].notna()]
    metrics = [m for m in rdata.KEY_METRICS if m in set(drawn["metric"])][:6]
    headline = HEADLINE_INDEX[method]
    dropped = _dropped_text(indices)
    out: list = [f'<p class="note">{html.escape(method)}: {html.escape(dropped)}</p>'] if dropped else []
    if metrics:
        out.append(figs.index_bars("fig-indices", indices, metrics, BAR_INDICES[method],
                                   f"{method}: {', '.join(BAR_INDICES[method])} of each factor on the key metrics "
                                   "with their bootstrap confidence intervals (none for level designs)."
                                   + (f" {dropped}." if dropped else "")))
    out.append(figs.index_heatmap("fig-heatmap", _normalised(indices, method), headline,
                                  f"{headline} of every analysed metric (rows) and factor (columns)"
                                  + (", mu* divided by the largest mu* of its metric" if method == "morris" else "")
                                  + "."))
    if "convergence" in tables and metrics:
        out.append(figs.convergence("fig-convergence", tables["convergence"], metrics[:4], headline,
                                    f"{headline} and its CI on growing prefixes of the design (1/8, 1/4, 1/2, all)."))
    if "timeseries" in tables:
        ts = tables["timeseries"]
        x = _speed_at(study, ts) if study.x_column == "engine_speed_rpm" else None
        out.append(figs.time_resolved("fig-timeresolved", ts, headline, x, study.x_column,
                                      f"{headline} of each factor at every output time (NaN where all runs agree)."))
    return out


def _normalised(indices: pd.DataFrame, method: str) -> pd.DataFrame:
    if method != "morris":
        return indices
    from ..analysis.study import largest_per_metric

    out = indices.copy()
    rows = out["index"] == "mu_star"
    out.loc[rows, "value"] = out.loc[rows, "value"] / largest_per_metric(out[rows])
    return out


def _speed_at(study: rdata.StudyData, ts: pd.DataFrame) -> np.ndarray | None:
    """Engine speed at each time of the time-resolved table (from a stored trace)."""
    times = np.sort(ts["time_s"].unique())
    if study.large:
        t, n = study.band_x["time_s"], study.band_x["engine_speed_rpm"]
    else:
        frame = next(iter(study.traces.values()))
        t, n = frame["time_s"].to_numpy(), frame["engine_speed_rpm"].to_numpy()
    return np.interp(times, t, n)


def _map(study: rdata.StudyData) -> list:
    metrics = [m for m in ("regulated_pressure_pa", "onset_speed_rpm", "max_gallery_pressure_pa", "energy_saved_j",
                           "least_damped_damping_ratio") if m in study.runs]     # the last: steady studies
    factors = study.factors[:8]
    if not factors or not metrics:
        return ["<p>No factors to map.</p>"]
    if not figs.with_data(study.runs, metrics):
        return ["<p>No run has a value of a key metric: nothing to map.</p>"]
    return [figs.scatter_matrix("fig-map", study.runs, factors, metrics,
                                "Each key metric against each factor; blue regulating, orange not regulating "
                                "(no regulated pressure), red oscillating (steady studies: unstable at some "
                                "speed of the run, eigenvalues of the linearised loop), black crosses failed (drawn on the "
                                "lower edge: a failed run has no metrics)." +
                                (f" The first {len(factors)} of {len(study.factors)} factors." if
                                 len(study.factors) > len(factors) else ""))]


def _steady(study: rdata.StudyData, notes: list[str]) -> list:
    from model.params import ParameterError, pump_from_dict
    from model.steady import characteristic
    from model.system import PumpSystem

    try:
        pump = pump_from_dict(study.manifest["study"]["pump_parameters"])
    except (ParameterError, KeyError) as err:
        return [f"<p>Not available: {html.escape(str(err))}</p>"]
    top = min(pump.geometry.max_speed_rpm / pump.geometry.speed_ratio, 6000.0)
    speeds = np.linspace(0.0, top, 121)
    frame = characteristic(PumpSystem(pump), speeds)
    return [figs.steady_curves("fig-steady", frame,
                               f"Static equilibrium of the study's base pump from 0 to {top:.0f} rpm "
                               "(the model's speed range).")]


def _fmt(value, scale: float = 1.0) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)) or value is pd.NA:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    try:
        return f"{float(value) * scale:.5g}"
    except (TypeError, ValueError):
        return html.escape(str(value))


def _runs_table(study: rdata.StudyData) -> str:
    runs = study.runs
    flagged = runs["status"] != "ok"
    if "n_warnings" in runs:           # runs with warnings are listed whatever the table's size, as failed ones
        flagged |= pd.to_numeric(runs["n_warnings"], errors="coerce").fillna(0).to_numpy() > 0
    failed = runs[flagged]
    shown = pd.concat([failed, runs[~flagged].head(max(TABLE_MAX_ROWS - len(failed), 0))])
    shown = shown.sort_values("case_index") if "case_index" in shown else shown
    metrics = [(c, h) for c, h in TABLE_METRICS if c in runs]
    head = ["run", "label", *study.factors, "status", "warnings", *[h for _, h in metrics], "message"]
    lines = ["<table><thead><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr></thead><tbody>"]
    for _, row in shown.iterrows():
        cells = [f"<td><code>{html.escape(str(row['run_id'])[:8])}</code></td>", f"<td>{html.escape(str(row['label']))}</td>"]
        cells += [f'<td class="num">{_fmt(row[f])}</td>' for f in study.factors]
        cells.append(f"<td>{html.escape(str(row['status']))}</td>")
        codes = row.get("warnings")          # runs.parquet from before the column: none
        codes = "" if codes is None or codes is pd.NA else str(codes)
        cells.append(f"<td>{html.escape(codes)}</td>")
        for column, _ in metrics:
            scale = 1e-5 if column.endswith("_pa") else 1.0
            cells.append(f'<td class="num">{_fmt(row[column], scale)}</td>')
        message = "" if row["status"] == "ok" and not codes else str(row.get("message", ""))
        cells.append(f"<td>{html.escape(message)}</td>")
        css = ' class="failed"' if row["status"] != "ok" else ""
        lines.append(f"<tr{css}>" + "".join(cells) + "</tr>")
    lines.append("</tbody></table>")
    if len(shown) < len(runs):
        lines.append(f"<p>{len(shown)} of {len(runs)} runs shown (every failed run and every run with warnings, "
                     "then the first ok ones); "
                     "all of them are in runs.parquet.</p>")
    return "\n".join(lines)

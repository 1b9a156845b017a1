"""The report's figures a reader can trust: factor axes with units, log axes for factors spanning
a decade, no empty panels, and a design-space legend that hides no point.

The figures are drawn from small hand-made tables (no simulation) and inspected through
matplotlib's public API: axes scales and labels, the visible axes, and the window extents of
the legend and of each axes' data area.  The report page's header and sensitivity section are
checked on a 3-run study with the runs' warnings and the analysis' dropped runs written in.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from model.params import unit_of
from pipeline.report import figures

FACTORS = ["spool.damping", "ring.damping", "ring.spring_rate"]
METRICS = ["regulated_pressure_pa", "energy_saved_j", "least_damped_damping_ratio"]


def _runs(n: int = 48, seed: int = 0) -> pd.DataFrame:
    """A steady-study-like run table: damping factors over decades, a spring rate within 2x, no
    energy_saved_j anywhere (a steady run has none), two failed runs."""
    rng = np.random.default_rng(seed)
    runs = pd.DataFrame({
        "run_id": [f"r{i}" for i in range(n)],
        "status": ["ok"] * (n - 2) + ["failed"] * 2,
        "spool.damping": rng.choice([0.5, 1, 2, 4, 8, 15, 30, 60], n),
        "ring.damping": rng.choice([5, 15, 40, 100, 300, 1000, 3700, 10000], n),
        "ring.spring_rate": rng.uniform(1000.0, 1900.0, n),
    })
    runs["regulated_pressure_pa"] = 3.0e5 + 2.0e3 * rng.normal(size=n)
    runs.loc[:3, "regulated_pressure_pa"] = np.nan           # not regulating
    runs["energy_saved_j"] = np.nan
    runs["least_damped_damping_ratio"] = rng.uniform(-0.1, 0.5, n)
    runs["stable"] = runs["least_damped_damping_ratio"] > 0
    runs.loc[n - 2:, METRICS] = np.nan                       # failed: no metrics
    return runs


@pytest.fixture
def drawn(monkeypatch):
    """The matplotlib figures the report functions draw, kept instead of encoded."""
    kept = []
    monkeypatch.setattr(figures, "_finish", lambda fig, *args: kept.append(fig) or fig)
    return kept


def _visible(fig):
    return [ax for ax in fig.axes if ax.get_visible() and ax.get_label() != "<colorbar>"]


# ------------------------------------------------------------------------------ log axes
@pytest.mark.parametrize("values, log", [
    ([1.0, 9.99], False), ([1.0, 10.0], True), ([5.0, 40.0, 10000.0], True),
    ([0.8, 1.2], False), ([0.0, 4.26e-9], False),         # a zero has no place on a log axis
    ([-20.0, 130.0], False), ([2.0, np.nan, 20.0], True), ([np.nan], False)])
def test_a_factor_spanning_ten_times_or_more_gets_a_log_axis(values, log):
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    assert (v.size > 0 and v.min() > 0 and v.max() / v.min() >= 10) == log      # the rule, spelled out
    assert figures.log_axis(values) is log


def test_the_map_draws_decade_factors_on_log_axes_and_the_others_linear():
    fig, _, _ = figures.design_space(_runs(), FACTORS, METRICS)
    scales = {ax.get_xlabel(): ax.get_xscale() for ax in _visible(fig) if ax.get_xlabel()}
    runs = _runs()
    for factor in FACTORS:
        ratio = runs[factor].max() / runs[factor].min()
        assert scales[figures.factor_label(factor)] == ("log" if ratio >= 10 else "linear"), (factor, ratio)
    assert sorted(scales.values()) == ["linear", "log", "log"]


# ------------------------------------------------------------------------------ units
@pytest.mark.parametrize("key, unit, label", [
    ("spool.spring_rate", "N/m", "spool.spring_rate [N/m]"),
    ("ring.damping", "N s/m", "ring.damping [N s/m]"),
    ("orifice.diameter", "m", "orifice.diameter [m]"),
    ("ring.pilot_area", "m2", "ring.pilot_area [m²]"),
    ("oil.kinematic_viscosity", "m2/s", "oil.kinematic_viscosity [m²/s]"),
    ("oil.temperature_c", "degC", "oil.temperature_c [°C]"),
    ("circuit.reference_temperature_c", "degC", "circuit.reference_temperature_c [°C]"),
    ("leakage.slip_coefficient", "", "leakage.slip_coefficient [-]"),     # dimensionless
    ("valve.flow_law", None, "valve.flow_law"),                           # no number
    ("nothing.such", None, "nothing.such")])
def test_a_factor_label_carries_the_si_unit_of_its_key(key, unit, label):
    assert unit_of(key) == unit
    assert figures.factor_label(key) == label


def test_the_map_factor_axes_are_labelled_with_their_units():
    fig, _, _ = figures.design_space(_runs(), FACTORS, METRICS)
    labels = [ax.get_xlabel() for ax in _visible(fig) if ax.get_xlabel()]
    assert labels == ["spool.damping [N s/m]", "ring.damping [N s/m]", "ring.spring_rate [N/m]"]


@pytest.mark.parametrize("values, exponent", [
    ([1000.0, 1900.0], 0), ([0.8, 1.2], 0), ([0.01, 0.02], 0), ([9999.0], 0), ([0.0, 0.0], 0),
    ([0.0009, 0.0013], -3), ([14000.0, 22000.0], 3), ([0.0, 4.26e-9], -9), ([-0.003, 0.001], -3)])
def test_a_linear_factor_axis_gives_its_ticks_in_an_engineering_power_of_ten(values, exponent):
    assert figures.axis_exponent(values) == exponent


def test_the_map_ticks_and_label_of_a_millimetre_factor_read_in_the_same_power_of_ten():
    runs = _runs()
    runs["spool.precompression"] = np.linspace(0.9e-3, 1.3e-3, len(runs))
    fig, _, _ = figures.design_space(runs, ["spool.precompression"], ["regulated_pressure_pa"])
    fig.canvas.draw()
    (ax,) = _visible(fig)
    assert ax.get_xlabel() == "spool.precompression [10⁻³ m]" and ax.get_xscale() == "linear"
    ticks = [(t.get_text(), t.get_position()[0]) for t in ax.get_xticklabels() if t.get_text()]
    assert ticks and all(math.isclose(float(text), 1e3 * x, rel_tol=1e-9) for text, x in ticks), ticks


# ------------------------------------------------------------------------------ empty panels
def test_a_metric_no_run_has_gets_no_row_of_the_map():
    runs = _runs()
    fig, caption, _ = figures.design_space(runs, FACTORS, METRICS)
    axes = _visible(fig)
    assert len(axes) == 2 * len(FACTORS)                   # two metrics with data, not three
    ylabels = [ax.get_ylabel() for ax in axes if ax.get_ylabel()]
    assert len(ylabels) == 2 and not any("energy_saved" in y for y in ylabels)
    assert all(ax.collections for ax in axes)              # every panel left has points
    assert "Left out (no run has a value): energy_saved_j." in caption
    assert figures.with_data(runs, METRICS) == ["regulated_pressure_pa", "least_damped_damping_ratio"]


def _trace(n: int, with_valve: bool) -> pd.DataFrame:
    speed = np.linspace(1000.0, 3000.0, n)
    frame = pd.DataFrame({"engine_speed_rpm": speed, "gallery_pressure_pa": 1e2 * speed,
                          "eccentricity_pu": 1.0 - speed / 4000.0,
                          "valve_opening_pu": speed / 3000.0 if with_valve else np.full(n, np.nan),
                          "pump_flow_m3s": speed * 1e-7, "engine_flow_m3s": speed * 0.9e-7,
                          "control_flow_m3s": speed * 0.1e-7})
    return frame


def test_a_trace_panel_no_run_has_is_left_out_of_the_overlay_and_the_bands(drawn):
    traces = [("a", _trace(20, False)), ("b", _trace(20, False))]
    figures.overlay("fig-overlay", "t", traces, "engine_speed_rpm", "c.")
    full = [("a", _trace(20, True))]
    figures.overlay("fig-overlay", "t", full, "engine_speed_rpm", "c.")
    mats = {c: np.vstack([f[c].to_numpy() for _, f in traces]) for c in traces[0][1] if c != "engine_speed_rpm"}
    figures.bands("fig-bands", "t", traces[0][1]["engine_speed_rpm"].to_numpy(), mats, None, "engine_speed_rpm", "c.")
    without, with_valve, band = drawn
    assert [ax.get_ylabel() for ax in _visible(with_valve)] == [label for _, label, _ in figures.PANELS]
    for fig in (without, band):
        ylabels = [ax.get_ylabel() for ax in _visible(fig)]
        assert ylabels == [label for column, label, _ in figures.PANELS if column != "valve_opening_pu"]
        assert all(ax.lines for ax in _visible(fig))


# ------------------------------------------------------------------------------ the legend
@pytest.mark.parametrize("n_factors, n_metrics", [(3, 3), (8, 5), (1, 1)])
def test_the_map_legend_covers_no_axes_data_area(n_factors, n_metrics):
    runs = _runs(64)
    factors = [f"f{i}" for i in range(n_factors)]
    for i, f in enumerate(factors):
        runs[f] = np.linspace(1.0, 2.0 + i, len(runs))
    metrics = [f"m{i}_pa" for i in range(n_metrics)]
    for i, m in enumerate(metrics):
        runs[m] = np.where(runs["status"] == "ok", 3e5 + 1e3 * i * np.sin(np.arange(len(runs))), np.nan)
    fig, _, _ = figures.design_space(runs, factors, metrics)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    assert len(fig.legends) == 1
    legend = fig.legends[0].get_window_extent(renderer)
    axes = _visible(fig)
    assert len(axes) == n_factors * n_metrics
    for ax in axes:
        assert not legend.overlaps(ax.get_window_extent(renderer)), ax.get_label()
    # and it is on the figure (above the panels), not cut off
    figure = fig.bbox
    assert figure.y0 <= legend.y0 and legend.y1 <= figure.y1 + 1
    assert legend.y0 >= max(ax.get_window_extent(renderer).y1 for ax in axes)


# ------------------------------------------------------------------------------ the page
@pytest.mark.slow
def test_the_report_shows_the_runs_warnings_and_the_runs_the_analysis_dropped(doe, monkeypatch):
    from typer.testing import CliRunner

    from pipeline.analysis import analyze_study
    from pipeline.cli import app
    from pipeline.report import build_report

    monkeypatch.chdir(doe.tmp_path)
    path = doe.write_study(solver="fast")
    assert CliRunner().invoke(app, ["run", str(path), "--no-rrd"]).exit_code == 0
    folder = doe.tmp_path / "results" / "small"
    runs = pd.read_parquet(folder / "runs.parquet")
    runs["n_warnings"] = pd.Series([0, 2, 1], dtype="int64")
    runs["warnings"] = pd.Series(["", "speed_above_max,window_law_bound", "speed_above_max"], dtype="string")
    runs.to_parquet(folder / "runs.parquet", index=False)
    analyze_study(folder)
    table = pd.read_parquet(folder / "sensitivity.parquet")
    table["n_dropped"] = np.int64(3)
    table.to_parquet(folder / "sensitivity.parquet", index=False)
    text = build_report(folder, analyze=False).read_text(encoding="utf-8")
    assert "<dt>warnings</dt><dd>2 of 3 runs: speed_above_max 2, window_law_bound 1</dd>" in text
    assert "3 runs dropped from the analysis" in text
    # one metric's analysis dropped runs, the others none: said per metric; no run warned
    table["n_dropped"] = np.where(table["metric"] == table["metric"].iloc[0], 1, 0).astype("int64")
    table.to_parquet(folder / "sensitivity.parquet", index=False)
    runs["n_warnings"], runs["warnings"] = np.int64(0), ""
    runs.to_parquet(folder / "runs.parquet", index=False)
    text = build_report(folder, analyze=False).read_text(encoding="utf-8")
    assert f"{table['metric'].iloc[0]}: 1 run dropped from the analysis" in text
    assert "runs dropped" not in text and "<dt>warnings</dt><dd>none</dd>" in text


def test_no_drop_and_no_drop_column_say_nothing():
    from pipeline.report.page import _dropped_text

    table = pd.DataFrame({"metric": ["a", "a", "b"], "n_dropped": np.array([0, 0, 0], dtype="int64")})
    assert _dropped_text(table) == "" and _dropped_text(table.drop(columns="n_dropped")) == ""
    table["n_dropped"] = np.array([2, 2, 2], dtype="int64")
    assert _dropped_text(table) == "2 runs dropped from the analysis"


def test_the_map_metric_axes_carry_their_units_too():
    runs = _runs()
    runs["energy_saved_j"] = np.linspace(500.0, 2000.0, len(runs))
    runs["least_damped_frequency_hz"] = np.linspace(50.0, 200.0, len(runs))
    metrics = ["regulated_pressure_pa", "energy_saved_j", "least_damped_damping_ratio", "least_damped_frequency_hz"]
    fig, _, _ = figures.design_space(runs, ["ring.spring_rate"], metrics)
    assert [ax.get_ylabel() for ax in _visible(fig)] == [
        "regulated_pressure [bar]", "energy_saved [J]", "least_damped_damping_ratio [-]", "least_damped_frequency [Hz]"]


def test_the_map_panels_of_a_factor_share_its_range_whatever_runs_a_metric_lacks():
    runs = _runs()
    low = runs["ring.spring_rate"].idxmin()
    runs.loc[low, "regulated_pressure_pa"] = np.nan           # that run has no regulated pressure
    fig, _, _ = figures.design_space(runs, FACTORS, METRICS)
    axes = np.array(_visible(fig)).reshape(2, len(FACTORS))
    for column in axes.T:
        assert column[0].get_xlim() == column[1].get_xlim()
    lo, hi = axes[0, 2].get_xlim()
    assert lo < runs["ring.spring_rate"].min() and runs["ring.spring_rate"].max() < hi

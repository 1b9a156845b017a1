"""Thesis sensitivity trends (Celebi 2013, §3.4, Figs 3.11-3.14) from the shipped studies.

``configs/springs.yaml`` and ``configs/orifices.yaml`` are run as shipped (the thesis' 0 -> 3000
rpm in 50 s ramp; 7 runs each, ~1 s) and read back from runs.parquet and the stored time series.

Expected values: model-spec §4 (static trends of this pump: spool spring 0.5x -> onset ~1050 rpm
at 1.59 bar, 1.5x -> ~2750 rpm, 2x -> no regulation below 3000 rpm; ring spring, jet and hole
move the plateau by 0.3-1.5 % in the thesis' directions) and the directions the thesis reports
for each figure.  The spec's numbers are rounded ("~"), so onsets are checked to 3 % and the
plateau to 2 %.  Small shifts are compared like with like, gallery pressure at the same speed
(3000 rpm, the ramp's last sample); they are >= 0.17 % (>= 500 Pa), far above the solver's
error (rtol 1e-6, i.e. ~0.3 Pa), so their signs are meaningful; 0.1 % is the floor asserted.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline import store
from pipeline.runner import run_study
from pipeline.study import load_study

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
MIN_SHIFT = 1e-3        # smallest relative plateau shift asserted (see module docstring)
MAX_SHIFT = 2e-2        # spec §4: "only 0.3-1.5 %" (rounded)


def run_shipped(name, tmp_path_factory, overrides=None):
    study = load_study(CONFIGS / f"{name}.yaml", overrides)
    layout = store.study_layout(tmp_path_factory.mktemp(name) / "results", study.name)
    out = run_study(study, layout, jobs=2, recordings=False, progress=None)
    assert (out.table["status"] == "ok").all(), out.table[["label", "status", "message"]]
    return out.table, layout


def pressure_at_3000(table, layout):
    """Gallery pressure [Pa] at the ramp's 3000 rpm end, per (varied, level)."""
    series = pd.read_parquet(layout.timeseries_dir, columns=["run_id", "engine_speed_rpm", "gallery_pressure_pa"])
    at = series[series["engine_speed_rpm"] == 3000.0].groupby("run_id")["gallery_pressure_pa"].last()
    assert set(at.index) == set(table["run_id"])
    return table.assign(p3000_pa=table["run_id"].map(at))


@pytest.fixture(scope="module")
def springs(tmp_path_factory):
    table, layout = run_shipped("springs", tmp_path_factory)
    return pressure_at_3000(table, layout)


@pytest.fixture(scope="module")
def orifices(tmp_path_factory):
    table, layout = run_shipped("orifices", tmp_path_factory)
    return pressure_at_3000(table, layout)


def row(table, varied, level):
    """The run of ``varied`` at ``level`` x base; level 1 is the shared base run."""
    if level == 1:
        return table[table["varied"] == ""].iloc[0]
    match = table[(table["varied"] == varied) & (table["level_scale"] == level)]
    assert len(match) == 1
    return match.iloc[0]


def shift(table, varied, level):
    return row(table, varied, level)["p3000_pa"] / row(table, "", 1)["p3000_pa"] - 1


# ---------------------------------------------------------------------------- Fig 3.11


def test_fig_3_11_soft_spool_spring_regulates_early_and_low(springs):
    soft = row(springs, "spool.spring_rate", 0.5)
    assert soft["onset_speed_rpm"] == pytest.approx(1050, rel=0.03)
    assert soft["p3000_pa"] == pytest.approx(1.59e5, rel=0.02)
    base = row(springs, "", 1)
    assert soft["onset_speed_rpm"] < 0.6 * base["onset_speed_rpm"]
    assert soft["regulated_pressure_pa"] < 0.55 * base["regulated_pressure_pa"]      # never reaches 1 pu


def test_fig_3_11_stiff_spool_springs_regulate_late_or_not_at_all(springs):
    assert row(springs, "spool.spring_rate", 1.5)["onset_speed_rpm"] == pytest.approx(2750, rel=0.03)
    stiffest = row(springs, "spool.spring_rate", 2.0)
    assert np.isnan(stiffest["onset_speed_rpm"]) and np.isnan(stiffest["regulated_pressure_pa"])
    assert stiffest["max_valve_opening_pu"] == 0.0 and stiffest["min_eccentricity_pu"] == 1.0   # the linear line
    onsets = [row(springs, "spool.spring_rate", s)["onset_speed_rpm"] for s in (0.5, 1.0, 1.5)]
    assert onsets == sorted(onsets)


def test_fig_3_11_onsets_match_the_static_equilibrium(tmp_path_factory, springs):
    # independent computation: the same factor levels solved as static equilibria (steady speeds,
    # 25 rpm grid); the slow 50 s ramp tracks them to within one grid step
    grid = {"kind": "steady", "speeds_rpm": [float(n) for n in np.arange(900, 3001, 25)]}
    steady, _ = run_shipped("springs", tmp_path_factory, {"scenario.profile": grid, "name": "springs_steady"})
    for level in (0.5, 1.5):
        ramp_onset = row(springs, "spool.spring_rate", level)["onset_speed_rpm"]
        static_onset = row(steady, "spool.spring_rate", level)["onset_speed_rpm"]
        assert static_onset - 25 <= ramp_onset <= static_onset + 25


# ---------------------------------------------------------------------------- Fig 3.12


def test_fig_3_12_ring_spring_rate_raises_the_plateau(springs):
    shifts = [shift(springs, "ring.spring_rate", s) for s in (0.5, 1.5, 2.0)]
    assert shifts[0] < -MIN_SHIFT and MIN_SHIFT < shifts[1] < shifts[2]
    assert all(abs(s) < MAX_SHIFT for s in shifts)


# ------------------------------------------------------------------------- Figs 3.13-3.14


def test_fig_3_13_jet_diameter_raises_the_plateau(orifices):
    shifts = [shift(orifices, "orifice.diameter", s) for s in (0.5, 1.5, 2.0)]
    assert shifts[0] < -MIN_SHIFT and MIN_SHIFT < shifts[1] < shifts[2]
    assert all(abs(s) < MAX_SHIFT for s in shifts)


def test_fig_3_14_larger_opening_hole_lowers_the_plateau(orifices):
    shifts = [shift(orifices, "valve.hole_diameter", s) for s in (0.5, 1.5, 2.0)]
    assert shifts[0] > MIN_SHIFT and -MIN_SHIFT > shifts[1] > shifts[2]
    assert all(abs(s) < MAX_SHIFT for s in shifts)

"""Thesis sensitivity trends (Celebi 2013, §3.4, Figs 3.11-3.14) from the shipped studies.

``configs/springs.yaml`` and ``configs/orifices.yaml`` are run as shipped (the thesis' 0 -> 3000
rpm in 50 s ramp; 7 runs each, ~1 s) and read back from runs.parquet and the stored time series.

Expected values: the directions the thesis reports for each figure, and for the sizes the static
equilibrium of the same studies (the shipped files with a steady profile, 900-3000 rpm every
25 rpm: model.steady through the pipeline), so that the checks follow the calibrated reference
set instead of numbers of one parameter set.  The slow ramp tracks the static solution: onsets
within one grid step (25 rpm), the gallery pressure at 3000 rpm within 0.2 %, each plateau shift
(relative to the base run) within 0.4 % of the static shift (both pressures of the ratio carry
the ramp's lag).  Shifts are compared like with like,
gallery pressure at the same speed (3000 rpm, the ramp's last sample); they are asserted to be at
least 0.1 % (far above the solver's error, rtol 1e-6, i.e. ~0.3 Pa), so their signs are meaningful.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from model.params import load_pump
from pipeline import store
from pipeline.runner import run_study
from pipeline.study import load_study

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
MIN_SHIFT = 1e-3        # smallest relative plateau shift asserted (see module docstring)
SHIFT_TOL = 2 * 2e-3    # ramp shift against static shift: both pressures of the ratio within P_TOL
P_TOL = 2e-3            # ramp P_g(3000 rpm) against static
GRID_RPM = 25.0
STATIC = {"scenario.profile": {"kind": "steady", "speeds_rpm": [float(n) for n in np.arange(900, 3001, GRID_RPM)]}}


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


@pytest.fixture(scope="module")
def springs_static(tmp_path_factory):
    table, layout = run_shipped("springs", tmp_path_factory, {**STATIC, "name": "springs_static"})
    return pressure_at_3000(table, layout)


@pytest.fixture(scope="module")
def orifices_static(tmp_path_factory):
    table, layout = run_shipped("orifices", tmp_path_factory, {**STATIC, "name": "orifices_static"})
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


def assert_tracks_static(ramp_row, static_row):
    """The ramp's onset within one grid step and its P_g(3000 rpm) within P_TOL of the static one."""
    if np.isnan(static_row["onset_speed_rpm"]):
        assert np.isnan(ramp_row["onset_speed_rpm"])
    else:
        assert abs(ramp_row["onset_speed_rpm"] - static_row["onset_speed_rpm"]) <= GRID_RPM
    assert ramp_row["p3000_pa"] == pytest.approx(static_row["p3000_pa"], rel=P_TOL)


def assert_shifts_track_static(ramp, static, varied):
    for level in (0.5, 1.5, 2.0):
        assert_tracks_static(row(ramp, varied, level), row(static, varied, level))
        assert abs(shift(ramp, varied, level) - shift(static, varied, level)) <= SHIFT_TOL, level


# ---------------------------------------------------------------------------- Fig 3.11


def test_fig_3_11_soft_spool_spring_regulates_early_and_low(springs, springs_static):
    soft, base = row(springs, "spool.spring_rate", 0.5), row(springs, "", 1)
    assert_tracks_static(soft, row(springs_static, "spool.spring_rate", 0.5))
    assert_tracks_static(base, row(springs_static, "", 1))
    assert soft["onset_speed_rpm"] < 0.8 * base["onset_speed_rpm"]                     # earlier
    assert soft["regulated_pressure_pa"] < 0.8 * base["regulated_pressure_pa"]         # and lower:
    one_pu = load_pump(CONFIGS / "pumps" / "reference.yaml").per_unit.pressure
    assert soft["p3000_pa"] < 0.9 * one_pu                                              # below 1 pu


def test_fig_3_11_stiff_spool_springs_regulate_late_or_not_at_all(springs, springs_static):
    for level in (1.5, 2.0):
        assert_tracks_static(row(springs, "spool.spring_rate", level), row(springs_static, "spool.spring_rate", level))
    stiffest = row(springs, "spool.spring_rate", 2.0)
    assert np.isnan(stiffest["onset_speed_rpm"]) and np.isnan(stiffest["regulated_pressure_pa"])
    assert stiffest["min_eccentricity_pu"] == 1.0                      # the ring never leaves its stop
    onsets = [row(springs, "spool.spring_rate", s)["onset_speed_rpm"] for s in (0.5, 1.0, 1.5)]
    assert onsets == sorted(onsets)


# ---------------------------------------------------------------------------- Fig 3.12


def test_fig_3_12_ring_spring_rate_raises_the_plateau(springs, springs_static):
    shifts = [shift(springs, "ring.spring_rate", s) for s in (0.5, 1.5, 2.0)]
    assert shifts[0] < -MIN_SHIFT and MIN_SHIFT < shifts[1] < shifts[2]
    assert_shifts_track_static(springs, springs_static, "ring.spring_rate")


# ------------------------------------------------------------------------- Figs 3.13-3.14


def test_fig_3_13_jet_diameter_raises_the_plateau(orifices, orifices_static):
    shifts = [shift(orifices, "orifice.diameter", s) for s in (0.5, 1.5, 2.0)]
    assert shifts[0] < -MIN_SHIFT and MIN_SHIFT < shifts[1] < shifts[2]
    assert_shifts_track_static(orifices, orifices_static, "orifice.diameter")


def test_fig_3_14_larger_opening_hole_lowers_the_plateau(orifices, orifices_static):
    shifts = [shift(orifices, "valve.hole_diameter", s) for s in (0.5, 1.5, 2.0)]
    assert shifts[0] > MIN_SHIFT and -MIN_SHIFT > shifts[1] > shifts[2]
    assert_shifts_track_static(orifices, orifices_static, "valve.hole_diameter")

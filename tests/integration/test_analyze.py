"""``vdop-doe analyze`` on real, small studies (fast solver, 10 s ramp): what it writes, what it
refuses, and that its numbers are the estimators' on the stored data.

Where expected values come from: the thesis' §3.4 statements for the signs of the one-at-a-time
effects (a stiffer spool spring raises the regulated pressure and delays the onset; a stiffer
ring spring raises the plateau); SALib 1.6 on the stored Parquet for the indices (an independent
implementation of the same estimators); the design's own run ids for reuse.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from SALib.analyze import morris as salib_morris
from SALib.analyze import sobol as salib_sobol
from typer.testing import CliRunner

from model.params import get_value, load_pump
from pipeline.cli import app

CONFIGS = Path(__file__).resolve().parents[2] / "configs"

runner = CliRunner()


def _around(scales: dict[str, tuple[float, float]]) -> dict[str, dict]:
    """Range factors as multiples of the reference pump's values."""
    pump = load_pump(CONFIGS / "pumps" / "reference.yaml")
    return {key: {"range": [lo * get_value(pump, key), hi * get_value(pump, key)]} for key, (lo, hi) in scales.items()}


FACTORS = _around({"spool.spring_rate": (0.85, 1.15), "ring.spring_rate": (0.8, 1.2)})


@pytest.fixture
def in_tmp(doe, monkeypatch):
    monkeypatch.chdir(doe.tmp_path)
    return doe


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def _run(doe, name, rc=0, **overrides):
    path = doe.write_study(f"{name}.yaml", name=name, solver="fast", jobs=1, **overrides)
    done = invoke("run", path, "--no-rrd")
    assert done.exit_code == rc, done.output
    return path, doe.tmp_path / "results" / name


def test_one_at_a_time_signs_on_the_springs_study_match_the_thesis(in_tmp):
    path = in_tmp.configs / "springs.yaml"
    done = invoke("run", path, "--no-rrd", "--set", "solver=fast")
    assert done.exit_code == 0, done.output
    result = invoke("analyze", "results/springs", "-m", "regulated_pressure_pa", "-m", "onset_speed_rpm")
    assert result.exit_code == 0, result.output
    assert "elasticity" in result.output and "spool.spring_rate x0.5" in result.output
    table = pd.read_parquet("results/springs/sensitivity.parquet")
    delta = table[(table["index"] == "delta") & table["value"].notna()]

    def signs(metric, factor):
        rows = delta[(delta["metric"] == metric) & (delta["factor"] == factor)]
        return {float(s): np.sign(v) for s, v in zip(rows["scale"], rows["value"])}

    for metric, factor in (("regulated_pressure_pa", "spool.spring_rate"), ("onset_speed_rpm", "spool.spring_rate"),
                           ("regulated_pressure_pa", "ring.spring_rate")):
        found = signs(metric, factor)
        assert any(s > 1 for s in found) and any(s < 1 for s in found), (metric, factor, found)
        assert all(sign == (1.0 if s > 1 else -1.0) for s, sign in found.items()), (metric, factor, found)
    # the elasticity is d ln y / d ln x: recompute one from runs.parquet
    runs = pd.read_parquet("results/springs/runs.parquet").set_index("label")
    row = table[(table["metric"] == "regulated_pressure_pa") & (table["index"] == "elasticity")
                & (table["factor"] == "ring.spring_rate") & (table["scale"] == 2.0)].iloc[0]
    y0, y2 = runs.loc["base", "regulated_pressure_pa"], runs.loc["ring.spring_rate x2", "regulated_pressure_pa"]
    assert row["value"] == pytest.approx(np.log(y2 / y0) / np.log(2.0), rel=1e-12)


def test_saltelli_study_indices_equal_salib_on_the_stored_data_over_time_too(in_tmp):
    _, folder = _run(in_tmp, "salt", factors=FACTORS, design={"name": "saltelli", "samples": 8})
    done = invoke("analyze", folder, "--resamples", "50", "--seed", "7")
    assert done.exit_code == 0, done.output
    assert "not converged" in done.output and "design.samples" in done.output
    manifest = json.loads((folder / "manifest.json").read_text())
    problem = manifest["study"]["salib_problem"]
    design = pd.read_parquet(folder / "design.parquet")
    runs = pd.read_parquet(folder / "runs.parquet").set_index("run_id")
    y = runs.loc[design["run_id"], "regulated_pressure_pa"].to_numpy()
    ref = salib_sobol.analyze(problem, y, calc_second_order=True, num_resamples=50, seed=7)
    table = pd.read_parquet(folder / "sensitivity.parquet")
    got = table[(table["metric"] == "regulated_pressure_pa") & (table["index"] == "ST")].set_index("factor")
    for j, name in enumerate(problem["names"]):
        assert got.loc[name, "value"] == pytest.approx(ref["ST"][j], abs=1e-10)
        assert got.loc[name, "conf_high"] - got.loc[name, "value"] == pytest.approx(ref["ST_conf"][j], abs=1e-10)
    assert set(table.columns) >= {"metric", "factor", "method", "index", "value", "conf_low", "conf_high", "n_runs"}
    s2 = table[table["index"] == "S2"]
    assert len(s2) and s2["factor_2"].notna().all()
    # convergence: prefixes of the design, the last one the whole design
    conv = pd.read_parquet(folder / "convergence.parquet")
    assert sorted(conv["size"].unique()) == [4, 8]
    # time-resolved: gallery pressure at t = 7 s against SALib on the stored series
    ts = pd.read_parquet(folder / "sensitivity_timeseries.parquet")
    assert set(ts["signal"]) == {"gallery_pressure_pa", "eccentricity_pu", "valve_opening_pu"}
    series = pd.read_parquet(folder / "timeseries", columns=["run_id", "time_s", "gallery_pressure_pa"])
    at = series[np.isclose(series["time_s"], 7.0)].set_index("run_id")["gallery_pressure_pa"]
    ref_t = salib_sobol.analyze(problem, at.loc[design["run_id"]].to_numpy(), calc_second_order=True,
                                num_resamples=50, seed=7)
    got_t = ts[np.isclose(ts["time_s"], 7.0) & (ts["signal"] == "gallery_pressure_pa") & (ts["index"] == "S1")]
    np.testing.assert_allclose(got_t.set_index("factor").loc[problem["names"], "value"], ref_t["S1"], atol=1e-10)
    # the recording: per signal the base pump's signal [bar] and S1/ST of each factor over time
    from pipeline.recording import entity_part, read_series

    recorded = read_series(folder / "sensitivity.rrd")
    st = ts[(ts["signal"] == "gallery_pressure_pa") & (ts["index"] == "ST") & (ts["factor"] == "ring.spring_rate")]
    st = st[np.isfinite(st["value"])]
    times_ns, values = recorded[f"/ST/gallery_pressure/{entity_part('ring.spring_rate')}"]
    np.testing.assert_array_equal(times_ns, np.rint(st["time_s"].to_numpy() * 1e9).astype(np.int64))
    np.testing.assert_allclose(values, st["value"], rtol=1e-15)
    _, base_bar = recorded["/signal/gallery_pressure/base"]
    assert 1.0 < base_bar.max() < 6.0          # a gallery pressure in bar, not Pa


def test_morris_study_with_time_resolved_mu_star(in_tmp):
    _, folder = _run(in_tmp, "mor", factors=FACTORS, design={"name": "morris", "trajectories": 6})
    done = invoke("analyze", folder, "--seed", "3", "--resamples", "40")
    assert done.exit_code == 0, done.output
    manifest = json.loads((folder / "manifest.json").read_text())
    design = pd.read_parquet(folder / "design.parquet")
    runs = pd.read_parquet(folder / "runs.parquet").set_index("run_id")
    x = design[manifest["study"]["salib_problem"]["names"]].to_numpy()
    y = runs.loc[design["run_id"], "onset_speed_rpm"].to_numpy()
    ref = salib_morris.analyze(manifest["study"]["salib_problem"], x, y, num_levels=4, num_resamples=40, seed=3)
    got = pd.read_parquet(folder / "sensitivity.parquet")
    got = got[(got["metric"] == "onset_speed_rpm") & (got["index"] == "mu_star")]
    np.testing.assert_allclose(got["value"], ref["mu_star"], rtol=1e-12)
    ts = pd.read_parquet(folder / "sensitivity_timeseries.parquet")
    assert {"mu", "mu_star", "sigma"} <= set(ts["index"])


def test_a_study_with_a_failed_run_is_refused_naming_it(in_tmp):
    _, folder = _run(in_tmp, "broken", rc=1, factors=None, design={"name": "list", "cases": [
        {"label": "a", "spool.spring_rate": 3500.0}, {"label": "b", "spool.spring_rate": 4000.0},
        {"label": "impossible", "geometry.max_eccentricity": 0.0045},   # rotor + e_max beyond the ring
        {"label": "c", "spool.spring_rate": 4500.0}, {"label": "d", "spool.spring_rate": 5000.0}]})
    failed_id = pd.read_parquet(folder / "runs.parquet").set_index("label").loc["impossible", "run_id"]
    done = invoke("analyze", folder)
    assert done.exit_code == 2
    assert "1 of 5 runs failed" in done.output and failed_id in done.output and "--rerun-failed" in done.output
    assert not (folder / "sensitivity.parquet").exists()


def test_an_undefined_metric_is_not_analysable_unless_dropped(in_tmp):
    # a spool preload x3 does not crack below the ramp's 3000 rpm (x0.8 is open at its 1000 rpm start):
    # cracking_speed_rpm is undefined there
    factors = {**_around({"spool.precompression": (0.8, 3.0)}), **_around({"ring.spring_rate": (0.8, 1.2)})}
    _, folder = _run(in_tmp, "lhs", factors=factors, design={"name": "latin_hypercube", "samples": 24})
    runs = pd.read_parquet(folder / "runs.parquet")
    n_undefined = int(runs["cracking_speed_rpm"].isna().sum())
    assert 0 < n_undefined < len(runs)
    done = invoke("analyze", folder, "-m", "cracking_speed_rpm", "-m", "max_gallery_pressure_pa")
    assert done.exit_code == 0, done.output
    assert f"not analysable: cracking_speed_rpm: undefined in {n_undefined} of 24 runs" in done.output
    table = pd.read_parquet(folder / "sensitivity.parquet")
    assert set(table["metric"]) == {"max_gallery_pressure_pa"} and set(table["index"]) == {"prcc"}
    dropped = invoke("analyze", folder, "-m", "cracking_speed_rpm", "--drop-undefined")
    assert dropped.exit_code == 0 and f"{n_undefined} of 24 runs where it is undefined were dropped" in dropped.output
    table = pd.read_parquet(folder / "sensitivity.parquet").set_index("factor")
    assert (table["n_runs"] == 24 - n_undefined).all()
    assert table.loc["spool.precompression", "value"] > 0.9      # more preload, later cracking


def test_full_factorial_shares_add_up_to_one(in_tmp):
    factors = {"spool.spring_rate": {"scale": [0.8, 1.0, 1.2]}, "ring.spring_rate": {"scale": [0.8, 1.2]}}
    _, folder = _run(in_tmp, "ff", factors=factors, design="full_factorial")
    done = invoke("analyze", folder, "-m", "regulated_pressure_pa")
    assert done.exit_code == 0, done.output
    t = pd.read_parquet(folder / "sensitivity.parquet")
    shares = t[t["index"].isin(["main_share", "interaction_share", "residual_share"])]["value"]
    assert shares.sum() == pytest.approx(1.0, abs=1e-12)
    main = t[t["index"] == "main_share"].set_index("factor")["value"]
    assert main["spool.spring_rate"] > main["ring.spring_rate"]


def test_growing_a_sampled_design_reuses_every_finished_run(in_tmp):
    path, folder = _run(in_tmp, "grow", factors=FACTORS, design={"name": "saltelli", "samples": 4})
    first = set(pd.read_parquet(folder / "runs.parquet")["run_id"])
    path = in_tmp.write_study("grow.yaml", name="grow", solver="fast", jobs=1, factors=FACTORS,
                              design={"name": "saltelli", "samples": 8})
    done = invoke("run", path, "--no-rrd")
    assert done.exit_code == 0, done.output
    second = set(pd.read_parquet(folder / "runs.parquet")["run_id"])
    assert first < second
    assert f"{len(second) - len(first)} run now, {len(first)} already done" in done.output


def test_bad_options_and_metrics_exit_2(in_tmp):
    _, folder = _run(in_tmp, "opts", factors=FACTORS, design={"name": "saltelli", "samples": 4})
    bad = invoke("analyze", folder, "-m", "regulated_presure_pa")
    assert bad.exit_code == 2 and "did you mean 'regulated_pressure_pa'" in bad.output
    assert invoke("analyze", folder, "--conf", "1.5").exit_code == 2
    assert invoke("analyze", in_tmp.tmp_path / "results" / "nothing").exit_code == 2


@pytest.mark.slow
def test_the_shipped_morris_study_analyses_the_regulated_pressure(in_tmp):
    path = in_tmp.configs / "morris.yaml"
    done = invoke("run", path, "--no-rrd", "--jobs", "2")
    assert done.exit_code == 0, done.output
    result = invoke("analyze", "results/morris", "-m", "regulated_pressure_pa", "-m", "oscillating", "--no-timeseries")
    assert result.exit_code == 0, result.output
    assert "not analysable: regulated_pressure_pa" not in result.output
    table = pd.read_parquet("results/morris/sensitivity.parquet")
    mu_star = table[(table["metric"] == "regulated_pressure_pa") & (table["index"] == "mu_star")]
    assert len(mu_star) >= 8 and (mu_star["n_runs"] == len(pd.read_parquet("results/morris/runs.parquet"))).all()
    # eq 2.6 at equilibrium, P_g A_s = k_s (x_s0 + x_s): a stiffer or more preloaded spring raises the
    # regulated pressure, a larger spool lowers it; the regulated pressure is a static property, so the
    # damping (a dynamic term) hardly moves it
    effect = table[(table["metric"] == "regulated_pressure_pa") & (table["index"] == "mu")].set_index("factor")["value"]
    assert effect["spool.spring_rate"] > 0 and effect["spool.precompression"] > 0 and effect["spool.diameter"] < 0
    ranked = mu_star.set_index("factor")["value"]
    assert max(ranked["spool.damping"], ranked["ring.damping"]) < 1e-3 * ranked.max()

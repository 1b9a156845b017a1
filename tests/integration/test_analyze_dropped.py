"""``vdop-doe analyze --drop-failed``: an answer despite failed runs, on real small studies (fast
solver, 10 s ramp); and ``analyze`` / ``report`` of a read-only study folder with ``--out``.

Failed runs: each study runs once, then a copy of it has some runs.parquet rows marked failed
(status, message, metrics NaN, as a failed run's row is).  The analysis reads a run's status and
metrics from runs.parquet only, and the time series of the runs it keeps, so the copy is to it a
study whose runs failed -- where the test chooses, so the expected rows are known.  The failures
are put where failures are in real studies: at one end of a factor's range.

Oracles, computed here on the rows the test keeps: SALib 1.6 (``SALib.analyze.sobol``) for the
Saltelli design; for given samples, which SALib has no PRCC for, the partial rank correlation from
the inverse of the rank correlation matrix (Marino et al. 2008, eq. 9) and its bootstrap by
ranking each resample anew.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from SALib.analyze import sobol as salib_sobol
from scipy.stats import norm, rankdata
from typer.testing import CliRunner

from model.params import get_value, load_pump
from pipeline.cli import app

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
PUMP = load_pump(CONFIGS / "pumps" / "reference.yaml")
FACTORS = {key: {"range": [lo * get_value(PUMP, key), hi * get_value(PUMP, key)]}
           for key, (lo, hi) in {"spool.spring_rate": (0.85, 1.15), "ring.spring_rate": (0.8, 1.2)}.items()}
NAMES = list(FACTORS)
METRIC = "regulated_pressure_pa"

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def _study(root: Path, name: str, design: dict) -> Path:
    """Run a study of the two spring rates once; its results folder."""
    path = root / f"{name}.yaml"
    path.write_text(yaml.safe_dump({
        "name": name, "pump": str(CONFIGS / "pumps" / "reference.yaml"),
        "scenario": {"profile": {"kind": "ramp", "start_rpm": 1000, "end_rpm": 3000, "duration_s": 10},
                     "output_rate_hz": 10},
        "factors": FACTORS, "design": design, "seed": 1, "jobs": 1, "solver": "fast"}, sort_keys=False))
    done = invoke("run", path, "--no-rrd", "--out", root / "results")
    assert done.exit_code == 0, done.output
    return root / "results" / name


@pytest.fixture(scope="module")
def lhs(tmp_path_factory) -> Path:
    return _study(tmp_path_factory.mktemp("lhs"), "lhs", {"name": "latin_hypercube", "samples": 40})


@pytest.fixture(scope="module")
def saltelli(tmp_path_factory) -> Path:
    return _study(tmp_path_factory.mktemp("salt"), "salt", {"name": "saltelli", "samples": 8})


def _with_failed(study: Path, where: Path, run_ids, status: str = "failed") -> Path:
    """A copy of ``study`` whose runs ``run_ids`` failed (runs.parquet rows as a failed run's)."""
    copy = shutil.copytree(study, where)
    runs = pd.read_parquet(copy / "runs.parquet")
    hit = runs["run_id"].isin(list(run_ids))
    assert hit.sum() == len(set(run_ids))
    runs.loc[hit, "status"] = status
    runs.loc[hit, "message"] = "marked failed by the test"
    metrics = list(runs.columns[list(runs.columns).index("message") + 1:])
    for col in metrics:
        if col in ("solver_steps", "solver_nfev", "wall_time_s"):
            continue
        if pd.api.types.is_bool_dtype(runs[col]) or pd.api.types.is_float_dtype(runs[col]):
            runs[col] = runs[col].astype("Float64" if pd.api.types.is_bool_dtype(runs[col]) else runs[col].dtype)
            runs.loc[hit, col] = pd.NA if pd.api.types.is_extension_array_dtype(runs[col]) else np.nan
    runs.to_parquet(copy / "runs.parquet", index=False)
    return copy


def _prcc(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    ranks = np.column_stack([rankdata(x, axis=0), rankdata(y)])
    c = np.linalg.inv(np.corrcoef(ranks, rowvar=False))
    k = x.shape[1]
    return np.array([-c[j, k] / np.sqrt(c[j, j] * c[k, k]) for j in range(k)])


def test_given_samples_with_3_failed_runs_of_40_are_analysed_on_the_other_37(lhs, tmp_path):
    design = pd.read_parquet(lhs / "design.parquet")
    # the 3 stiffest spool springs fail: failures sit at one end of the design, as in real studies
    rows = sorted(np.argsort(design["spool.spring_rate"].to_numpy())[-3:].tolist())
    folder = _with_failed(lhs, tmp_path / "lhs", design["run_id"].iloc[rows], status="timeout")

    refused = invoke("analyze", folder, "-m", METRIC)
    assert refused.exit_code == 2
    assert "3 of 40 runs failed" in refused.output and "--drop-failed" in refused.output
    assert not (folder / "sensitivity.parquet").exists()

    done = invoke("analyze", folder, "-m", METRIC, "--drop-failed", "--resamples", "30", "--seed", "4")
    assert done.exit_code == 0, done.output
    out = done.output
    assert "37 of 40 runs (3 dropped: --drop-failed)" in out
    assert (f"3 of 40 runs failed (3 timeout); dropped design rows {', '.join(map(str, rows))} (0-based, in "
            "design.parquet's order), 7.5% of the runs") in out
    assert "the indices describe the region of the design that ran" in out
    lo, hi = design["spool.spring_rate"].min(), design["spool.spring_rate"].max()
    first = design["spool.spring_rate"].iloc[rows].min()
    assert f"spool.spring_rate {first:.4g}..{hi:.4g} ({(first - lo) / (hi - lo):.0%}..100% of its range" in out

    table = pd.read_parquet(folder / "sensitivity.parquet").set_index("factor").loc[NAMES]
    assert table["n_dropped"].dtype == np.int64
    assert (table["n_dropped"] == 3).all() and (table["n_runs"] == 37).all()
    kept = np.setdiff1d(np.arange(40), rows)
    runs = pd.read_parquet(lhs / "runs.parquet").set_index("run_id")
    x = design[NAMES].to_numpy()[kept]
    y = runs.loc[design["run_id"].iloc[kept], METRIC].to_numpy()
    np.testing.assert_allclose(table["value"], _prcc(x, y), atol=1e-12)
    # the bootstrap over the 37 kept runs: default_rng(seed).integers(37, size=(30, 37)), each resample ranked anew
    draws = np.random.default_rng(4).integers(37, size=(30, 37))
    boot = np.array([_prcc(x[d], y[d]) for d in draws])
    np.testing.assert_allclose(table["conf_high"] - table["value"], norm.ppf(0.975) * boot.std(axis=0, ddof=1),
                               rtol=1e-9)

    too_many = invoke("analyze", folder, "-m", METRIC, "--drop-failed", "--max-drop", "0.05")
    assert too_many.exit_code == 2
    assert too_many.output.strip().splitlines()[-1] == (
        f"error: {folder}: --drop-failed: got 3 of 40 runs to drop (7.5%: 3 failed); allowed: at most 5% of the "
        "runs (--max-drop 0.05; or rerun the failed runs)")


def test_a_failed_run_drops_its_whole_saltelli_block_and_the_rest_equals_salib(saltelli, tmp_path):
    manifest = json.loads((saltelli / "manifest.json").read_text())
    problem = manifest["study"]["salib_problem"]
    design = pd.read_parquet(saltelli / "design.parquet")
    step = 2 * len(NAMES) + 2                              # A, AB_1, AB_2, BA_1, BA_2, B
    assert len(design) == 8 * step
    failed_row = 3 * step + 2                              # AB_2 of base sample 3
    block = design["run_id"].iloc[3 * step:4 * step]
    others = set(design["run_id"].drop(index=range(3 * step, 4 * step)))
    n_all = design["run_id"].nunique()
    n_dropped = n_all - len(others)                        # the block's runs no other block shares
    folder = _with_failed(saltelli, tmp_path / "salt", [design["run_id"].iloc[failed_row]])

    refused = invoke("analyze", folder, "--drop-failed", "-m", METRIC, "--no-timeseries")
    assert refused.exit_code == 2                          # 1 block of 8 is 12.5 % of the runs
    assert f"--drop-failed: got {n_dropped} of {n_all} runs to drop ({n_dropped / n_all:.1%}: 1 of 8 base " \
           "samples hold a failed run); allowed: at most 10%" in refused.output

    done = invoke("analyze", folder, "--drop-failed", "--max-drop", "0.15", "-m", METRIC, "--resamples", "40",
                  "--seed", "7")
    assert done.exit_code == 0, done.output
    assert f"dropped 1 of 8 base samples (3; 0-based), {n_dropped} runs in all, {n_dropped / n_all:.1%} of" \
        in done.output
    assert set(block) - others                             # the block really held runs of its own

    kept = np.r_[0:3 * step, 4 * step:8 * step]
    runs = pd.read_parquet(saltelli / "runs.parquet").set_index("run_id")
    y = runs.loc[design["run_id"].iloc[kept], METRIC].to_numpy()
    ref = salib_sobol.analyze(problem, y, calc_second_order=True, num_resamples=40, seed=7)
    table = pd.read_parquet(folder / "sensitivity.parquet")
    got = table[(table["metric"] == METRIC)]
    for name in ("S1", "ST"):
        rows = got[got["index"] == name].set_index("factor").loc[problem["names"]]
        np.testing.assert_allclose(rows["value"], ref[name], atol=1e-10)
        np.testing.assert_allclose(rows["conf_high"] - rows["value"], ref[f"{name}_conf"], atol=1e-10)
        assert (rows["n_dropped"] == n_dropped).all()
        assert (rows["n_runs"] == len(set(design["run_id"].iloc[kept]))).all()
    # the time-resolved indices are the kept blocks' too: gallery pressure at t = 7 s
    ts = pd.read_parquet(folder / "sensitivity_timeseries.parquet")
    series = pd.read_parquet(folder / "timeseries", columns=["run_id", "time_s", "gallery_pressure_pa"])
    at = series[np.isclose(series["time_s"], 7.0)].set_index("run_id")["gallery_pressure_pa"]
    ref_t = salib_sobol.analyze(problem, at.loc[design["run_id"].iloc[kept]].to_numpy(), calc_second_order=True,
                                num_resamples=40, seed=7)
    got_t = ts[np.isclose(ts["time_s"], 7.0) & (ts["signal"] == "gallery_pressure_pa") & (ts["index"] == "ST")]
    np.testing.assert_allclose(got_t.set_index("factor").loc[problem["names"], "value"], ref_t["ST"], atol=1e-10)


def test_a_study_without_failed_runs_has_n_dropped_0(lhs, tmp_path):
    folder = shutil.copytree(lhs, tmp_path / "lhs")
    done = invoke("analyze", folder, "-m", METRIC, "--drop-failed", "--resamples", "10")
    assert done.exit_code == 0, done.output and "dropped" not in done.output
    table = pd.read_parquet(folder / "sensitivity.parquet")
    assert (table["n_dropped"] == 0).all() and (table["n_runs"] == 40).all()


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "pipeline.cli", *map(str, args)]


def _read_only(folder: Path, command: list[str]) -> subprocess.CompletedProcess:
    """``command`` with ``folder`` mounted read-only for it alone (a private mount namespace: root
    ignores file modes, not a read-only mount)."""
    script = (f"mount --bind '{folder}' '{folder}' && mount -o remount,bind,ro '{folder}' && "
              + " ".join(f"'{c}'" for c in command))
    return subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True, timeout=300)


def _unshare_works(tmp: Path) -> bool:
    if shutil.which("unshare") is None:
        return False
    probe = tmp / "probe"
    probe.mkdir()
    done = _read_only(probe, ["touch", str(probe / "x")])
    return done.returncode != 0 and "Read-only" in done.stderr and not (probe / "x").exists()


@pytest.mark.slow
def test_analyze_and_report_of_a_read_only_folder_write_into_out(lhs, tmp_path):
    if not _unshare_works(tmp_path):
        pytest.skip("needs a private read-only bind mount (unshare -m, mount: root in a mount namespace)")
    folder = shutil.copytree(lhs, tmp_path / "lhs")
    before = sorted(p.name for p in folder.iterdir())

    no_out = _read_only(folder, _cli("analyze", folder, "-m", METRIC, "--resamples", "10"))
    assert no_out.returncode == 3, no_out.stdout + no_out.stderr
    assert no_out.stderr.strip().splitlines() == [no_out.stderr.strip()]          # one line, no traceback
    assert no_out.stderr.startswith(f"error: {folder}: Read-only file system") and "--out" in no_out.stderr
    assert no_out.stdout == ""                      # it failed before computing anything

    out = tmp_path / "analysis"
    done = _read_only(folder, _cli("analyze", folder, "-m", METRIC, "--resamples", "10", "--out", out))
    assert done.returncode == 0, done.stdout + done.stderr
    assert {"sensitivity.parquet", "convergence.parquet"} <= {p.name for p in out.iterdir()}
    assert "wrote: sensitivity.parquet, convergence.parquet" in done.stdout

    page_out = tmp_path / "page"
    no_page = _read_only(folder, _cli("report", folder))
    assert no_page.returncode == 3 and "Read-only file system" in no_page.stderr and "--out" in no_page.stderr
    page = _read_only(folder, _cli("report", folder, "--out", page_out))
    assert page.returncode == 0, page.stdout + page.stderr
    assert page.stdout.strip() == f"report: {page_out / 'report.html'}"
    html = (page_out / "report.html").read_text()
    assert 'id="fig-heatmap"' in html                # the report ran the analysis into --out
    assert (page_out / "sensitivity.parquet").is_file()
    assert sorted(p.name for p in folder.iterdir()) == before      # nothing written into the study


def test_one_at_a_time_drops_a_failed_level_but_never_the_base_run(tmp_path):
    factors = {"spool.spring_rate": {"scale": [0.8, 1, 1.2]}, "ring.spring_rate": {"scale": [0.8, 1, 1.2]}}
    root = tmp_path / "oat"
    root.mkdir()
    path = root / "oat.yaml"
    path.write_text(yaml.safe_dump({
        "name": "oat", "pump": str(CONFIGS / "pumps" / "reference.yaml"),
        "scenario": {"profile": {"kind": "ramp", "start_rpm": 1000, "end_rpm": 3000, "duration_s": 10},
                     "output_rate_hz": 10},
        "factors": factors, "design": "one_at_a_time", "seed": 1, "jobs": 1, "solver": "fast"}))
    assert invoke("run", path, "--no-rrd", "--out", root / "results").exit_code == 0
    study = root / "results" / "oat"
    runs = pd.read_parquet(study / "runs.parquet").set_index("label")
    assert len(runs) == 5
    folder = _with_failed(study, tmp_path / "level", [runs.loc["ring.spring_rate x1.2", "run_id"]])
    done = invoke("analyze", folder, "-m", METRIC, "--drop-failed", "--max-drop", "0.2")
    assert done.exit_code == 0, done.output
    table = pd.read_parquet(folder / "sensitivity.parquet")
    delta = table[table["index"] == "delta"].set_index(["factor", "scale"])["value"]
    assert sorted(delta.index) == [("ring.spring_rate", 0.8), ("spool.spring_rate", 0.8), ("spool.spring_rate", 1.2)]
    y0 = runs.loc["base", METRIC]
    assert delta[("spool.spring_rate", 1.2)] == pytest.approx(runs.loc["spool.spring_rate x1.2", METRIC] - y0,
                                                              rel=1e-12)
    assert (table["n_dropped"] == 1).all()

    base = _with_failed(study, tmp_path / "base", [runs.loc["base", "run_id"]])
    refused = invoke("analyze", base, "-m", METRIC, "--drop-failed", "--max-drop", "0.5")
    assert refused.exit_code == 2 and "--drop-failed: got a failed base run" in refused.output

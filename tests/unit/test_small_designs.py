"""Small designs are analysed, never crashed on: every method at every design size from k + 1 to
3k runs (the sizes a convergence prefix or a design with failed runs dropped comes down to).

`vdop-doe report` on a 40-sample Latin hypercube of 6 factors used to end in ``LinAlgError:
Singular matrix`` (exit 70): PRCC's bootstrap on the ~10-run convergence prefix drew resamples with
fewer distinct runs than the fit has parameters.  The studies here are synthetic folders
(manifest.json, design.parquet, runs.parquet: all that the analysis reads with the time-resolved
indices off) whose outputs are closed-form functions of the factors, so no model runs.

Oracles: the PRCC is the partial correlation of the ranks from the inverse of their correlation
matrix (Marino et al. 2008, eq. 9; another computation than the estimator's residual fits);
Sobol and Morris indices are SALib's, called directly on the same rows.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from SALib.analyze import morris as salib_morris
from SALib.analyze import sobol as salib_sobol
from SALib.sample import morris as morris_sample
from SALib.sample import sobol as sobol_sample
from scipy.stats import rankdata

from pipeline.analysis import AnalysisError, AnalysisOptions, analyze_study
from pipeline.analysis import estimators as est


def _problem(k: int) -> dict:
    return {"num_vars": k, "names": [f"f{j}" for j in range(k)], "bounds": [[1.0, 2.0]] * k}


def _outputs(x: np.ndarray) -> np.ndarray:
    """A monotone, non-additive closed form of the factors (weights 1..k)."""
    k = x.shape[1]
    return x @ np.arange(1.0, k + 1) + 0.3 * x[:, 0] * x[:, -1]


def write_study(folder: Path, design: str, x: np.ndarray, options: dict | None = None,
                failed: set[int] | None = None, y: np.ndarray | None = None) -> Path:
    """A finished study folder as the pipeline stores one: one run per design row."""
    folder.mkdir(parents=True)
    k = x.shape[1]
    names = [f"f{j}" for j in range(k)]
    run_ids = [f"{i:016x}" for i in range(len(x))]
    y = _outputs(x) if y is None else y
    manifest = {"seed": 0, "study": {
        "name": folder.name, "source": "study.yaml", "design": {"name": design, **(options or {})},
        "factors": {n: {"base": 1.5, "kind": "range"} for n in names}, "salib_problem": _problem(k)}}
    (folder / "manifest.json").write_text(json.dumps(manifest))
    design_table = pd.DataFrame(x, columns=names)
    design_table.insert(0, "run_id", run_ids)
    design_table.to_parquet(folder / "design.parquet", index=False)
    status = ["failed" if i in (failed or set()) else "ok" for i in range(len(x))]
    runs = pd.DataFrame({"run_id": run_ids, "label": run_ids, **{n: x[:, j] for j, n in enumerate(names)},
                         "status": status, "message": ""})       # metrics: the columns after message
    runs["regulated_pressure_pa"] = np.where(np.array(status) == "ok", y, np.nan)
    runs.to_parquet(folder / "runs.parquet", index=False)
    return folder


def prcc_by_inverse_correlation(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """PRCC_j = -C_jy / sqrt(C_jj C_yy), C the inverse of the rank correlation matrix."""
    ranks = np.column_stack([rankdata(x, axis=0), rankdata(y)])
    c = np.linalg.inv(np.corrcoef(ranks, rowvar=False))
    k = x.shape[1]
    return np.array([-c[j, k] / np.sqrt(c[j, j] * c[k, k]) for j in range(k)])


OPTS = AnalysisOptions(resamples=60, seed=5, time_resolved=False)


@pytest.mark.parametrize("k", [3, 6])
def test_prcc_analyses_every_size_from_k_plus_1_to_3k_runs(tmp_path, k):
    rng = np.random.default_rng(k)
    for n in range(k + 1, 3 * k + 1):
        x = 1.0 + rng.random((n, k))
        folder = write_study(tmp_path / f"lhs{n}", "latin_hypercube", x, {"samples": n})
        result = analyze_study(folder, OPTS)            # the old code: LinAlgError from k + 3 runs on
        table = result.indices
        if n < k + 3:       # too few runs for k partial correlations: named, not analysed
            assert table.empty
            assert result.not_analysable["regulated_pressure_pa"] == (
                f"only {n} runs; prcc of {k} factors needs at least {k + 3}")
            continue
        got = table.set_index("factor").loc[[f"f{j}" for j in range(k)]]
        np.testing.assert_allclose(got["value"], prcc_by_inverse_correlation(x, _outputs(x)), atol=1e-9)
        half = got["conf_high"] - got["value"]
        assert np.isfinite(half).all() and (half >= 0).all(), (n, half)
        assert (got["n_runs"] == n).all() and (got["n_dropped"] == 0).all()
        # the convergence prefixes below k + 3 runs are left out and named; the whole design is in
        conv = result.convergence
        assert n in set(conv["size"])
        small = sorted({max(1, int(n * f)) for f in (1 / 8, 1 / 4, 1 / 2)} - {n})
        small = [s for s in small if s < k + 3]
        if small:
            assert any(note.startswith(f"convergence: the prefixes of {', '.join(map(str, small))} samples "
                                       "are left out") for note in result.notes), result.notes
        assert not set(conv["size"]) & set(small)


def test_the_issues_40_sample_latin_hypercube_of_6_factors_is_analysed(tmp_path):
    """The reported case: 40 samples, 6 factors; its 1/4 prefix (10 runs) crashed the bootstrap."""
    x = 1.0 + np.random.default_rng(40).random((40, 6))
    result = analyze_study(write_study(tmp_path / "lhs", "latin_hypercube", x, {"samples": 40}), OPTS)
    conv = result.convergence
    assert sorted(conv["size"].unique()) == [10, 20, 40]
    ten = conv[conv["size"] == 10].set_index("factor").loc[[f"f{j}" for j in range(6)]]
    np.testing.assert_allclose(ten["value"], prcc_by_inverse_correlation(x[:10], _outputs(x[:10])), atol=1e-9)
    assert np.isfinite(ten["conf_low"]).all()
    assert any("convergence: the prefixes of 5 samples are left out" in n for n in result.notes)
    assert any("were drawn again" in n for n in result.notes)       # the 10-run prefix's degenerate draws


def test_prcc_bootstrap_redraws_resamples_with_too_few_distinct_runs():
    """9 runs of 6 factors: a resample of 9 draws rarely holds the 8 distinct runs PRCC needs;
    those are drawn again (or, past the redraws, left out and counted), never a singular solve."""
    rng = np.random.default_rng(9)
    x = rng.random((9, 6))
    out = est.prcc(x, _outputs(x), resamples=50, seed=2)["prcc"]
    assert out.redrawn > 0 and 0 <= out.left_out <= out.redrawn
    np.testing.assert_allclose(out.value[:, 0], prcc_by_inverse_correlation(x, _outputs(x)), atol=1e-9)
    if out.left_out <= 48:
        assert np.isfinite(out.conf).all()
    # a design where no resample is degenerate draws nothing again
    big = rng.random((200, 3))
    assert est.prcc(big, _outputs(big), resamples=20, seed=2)["prcc"].redrawn == 0


def _salib_sobol_rows(k: int, samples: int, second_order: bool) -> np.ndarray:
    return sobol_sample.sample(_problem(k), samples, calc_second_order=second_order, seed=3)


@pytest.mark.parametrize("second_order", [True, False])
@pytest.mark.parametrize("k", [2, 3])
def test_sobol_analyses_the_saltelli_designs_of_k_plus_1_to_3k_runs(tmp_path, k, second_order):
    step = 2 * k + 2 if second_order else k + 2
    full = _salib_sobol_rows(k, 4, second_order)
    sizes = [n for n in range(k + 1, 3 * k + 1) if n % step == 0]
    assert sizes                                         # at least one whole base sample fits
    for n in sizes:
        x = full[:n]
        folder = write_study(tmp_path / f"salt{n}", "saltelli", x, {"samples": n // step,
                                                                     "second_order": second_order})
        result = analyze_study(folder, OPTS)
        y = _outputs(x)
        ref = salib_sobol.analyze(_problem(k), y, calc_second_order=second_order, num_resamples=60, seed=5)
        got = result.indices
        for name in ("S1", "ST"):
            rows = got[got["index"] == name].set_index("factor").loc[_problem(k)["names"]]
            np.testing.assert_allclose(rows["value"], ref[name], atol=1e-9, equal_nan=True)
        assert result.convergence is not None


@pytest.mark.parametrize("k", [2, 3, 6])
def test_morris_analyses_one_and_two_trajectories(tmp_path, k):
    x_all = morris_sample.sample(_problem(k), 2, num_levels=4, seed=1)
    for n in range(k + 1, 3 * k + 1):
        if n % (k + 1):
            continue
        x = x_all[:n]
        folder = write_study(tmp_path / f"mor{n}", "morris", x, {"trajectories": n // (k + 1), "num_levels": 4})
        result = analyze_study(folder, OPTS)
        ref = salib_morris.analyze(_problem(k), x, _outputs(x), num_levels=4, num_resamples=60, seed=5)
        got = result.indices[result.indices["index"] == "mu_star"].set_index("factor").loc[_problem(k)["names"]]
        np.testing.assert_allclose(got["value"], ref["mu_star"], rtol=1e-12)
        assert result.convergence is not None and set(result.convergence["size"]) == {n // (k + 1)}


def test_a_design_with_fewer_rows_than_a_base_sample_is_named_not_analysable(tmp_path):
    """A Saltelli folder whose design holds no whole block (k + 1 rows of k = 3 factors)."""
    x = _salib_sobol_rows(3, 1, True)[:4]
    result = analyze_study(write_study(tmp_path / "salt", "saltelli", x, {"samples": 1}), OPTS)
    assert result.indices.empty
    assert result.not_analysable["regulated_pressure_pa"] == "no whole sample in the design"


def test_drop_failed_drops_the_morris_trajectory_that_holds_a_failed_run(tmp_path):
    """6 trajectories of 3 factors; run 9 (trajectory 2) failed: trajectories 0, 1, 3, 4, 5 are
    analysed, equal to SALib on those rows; 4 of 24 runs dropped is above the default 10 %."""
    k = 3
    x = morris_sample.sample(_problem(k), 6, num_levels=4, seed=2)
    y = _outputs(x)
    folder = write_study(tmp_path / "mor", "morris", x, {"trajectories": 6, "num_levels": 4}, failed={9}, y=y)
    with pytest.raises(AnalysisError, match=r"--drop-failed: got 4 of 24 runs to drop \(16.7%: 1 of 6 trajectories "
                                            r"hold a failed run\); allowed: at most 10%"):
        analyze_study(folder, AnalysisOptions(drop_failed=True, time_resolved=False))
    result = analyze_study(folder, AnalysisOptions(drop_failed=True, max_drop=0.2, resamples=60, seed=5,
                                                   time_resolved=False))
    kept = np.r_[0:8, 12:24]
    ref = salib_morris.analyze(_problem(k), x[kept], y[kept], num_levels=4, num_resamples=60, seed=5)
    got = result.indices[result.indices["index"] == "mu_star"].set_index("factor").loc[_problem(k)["names"]]
    np.testing.assert_allclose(got["value"], ref["mu_star"], rtol=1e-12)
    np.testing.assert_allclose(got["conf_high"] - got["value"], ref["mu_star_conf"], rtol=1e-12, atol=1e-12)
    assert (got["n_runs"] == 20).all() and (got["n_dropped"] == 4).all()
    assert result.dropped.units == [2] and result.dropped.failed == [f"{9:016x}"]
    assert "dropped 1 of 6 trajectories (2; 0-based), 4 runs in all, 16.7% of the runs" in result.notes[0]


def test_drop_failed_refuses_a_full_factorial_and_an_out_that_is_a_file(tmp_path):
    x = np.array([[a, b] for a in (1.0, 1.5, 2.0) for b in (1.0, 2.0)])
    folder = write_study(tmp_path / "ff", "full_factorial", x, failed={4})
    with pytest.raises(AnalysisError, match="--drop-failed: got a full_factorial design with 1 failed runs; "
                                            "allowed: sampled designs and one_at_a_time"):
        analyze_study(folder, AnalysisOptions(drop_failed=True))
    with pytest.raises(AnalysisError, match=r"--max-drop: got 1.5; allowed: a share of the runs in \[0, 1\)"):
        analyze_study(folder, AnalysisOptions(drop_failed=True, max_drop=1.5))
    lhs = write_study(tmp_path / "lhs", "latin_hypercube", 1.0 + np.random.default_rng(1).random((12, 2)))
    (tmp_path / "afile").write_text("")
    with pytest.raises(AnalysisError, match=f"--out: got {tmp_path / 'afile'}; allowed: a folder"):
        analyze_study(lhs, AnalysisOptions(out=tmp_path / "afile", time_resolved=False))

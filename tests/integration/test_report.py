"""``vdop-doe report`` on real small studies: a self-contained page whose figures follow the
stored data.

What is checked: the page parses as HTML (the standard library's parser, every tag closed in
order), every section and the figures each kind of study must have are there, nothing points to
an external resource (no ``http`` in a ``src`` or ``href``), failed runs appear in the runs table
and in the design-space map's counts, and a figure's ``data-sha256`` (the digest of the numbers it
drew) changes when one stored value changes.
"""
from __future__ import annotations

from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from model.params import get_value, load_pump
from pipeline.cli import app
from pipeline.report.page import SECTIONS

runner = CliRunner()
PUMP = Path(__file__).resolve().parents[2] / "configs" / "pumps" / "reference.yaml"
VOID = {"img", "meta", "br", "hr", "link", "input"}


class _Page(HTMLParser):
    """Collects ids, figures and every src/href; checks that tags close in order."""

    def __init__(self):
        super().__init__()
        self.stack, self.ids, self.figures, self.links, self.errors = [], set(), {}, [], []
        self.sections = []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag not in VOID:
            self.stack.append(tag)
        if "id" in attrs:
            self.ids.add(attrs["id"])
        if tag == "section":
            self.sections.append(attrs.get("id"))
        if tag == "figure":
            self.figures[attrs["id"]] = attrs.get("data-sha256")
        self.links += [attrs[k] for k in ("src", "href") if k in attrs]

    def handle_endtag(self, tag):
        if tag in VOID:
            return
        if not self.stack or self.stack.pop() != tag:
            self.errors.append(tag)


def parse(path: Path) -> _Page:
    page = _Page()
    text = path.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>")
    page.feed(text)
    page.close()
    assert not page.errors and not page.stack, (page.errors, page.stack)
    assert page.sections == list(SECTIONS)
    assert all(link.startswith("data:image/png;base64,") for link in page.links), page.links[:3]
    assert not any("://" in link.split(",", 1)[0] for link in page.links)   # no external link (base64 may spell "http")
    page.text = text
    return page


def _range(key, lo, hi):
    base = get_value(load_pump(PUMP), key)
    return {"range": [lo * base, hi * base]}


@pytest.fixture
def in_tmp(doe, monkeypatch):
    monkeypatch.chdir(doe.tmp_path)
    return doe


def _study(doe, name, rc=0, **overrides):
    path = doe.write_study(f"{name}.yaml", name=name, solver="fast", jobs=1, **overrides)
    done = runner.invoke(app, ["run", str(path), "--no-rrd"])
    assert done.exit_code == rc, done.output
    report = runner.invoke(app, ["report", f"results/{name}"])
    assert report.exit_code == 0, report.output
    return doe.tmp_path / "results" / name


def test_one_at_a_time_report_has_one_overlay_per_factor(in_tmp):
    folder = _study(in_tmp, "oat", factors={"spool.spring_rate": {"scale": [0.8, 1, 1.2]},
                                            "ring.spring_rate": {"scale": [0.5, 1, 2]}})
    page = parse(folder / "report.html")
    assert {"fig-overlay-spool.spring_rate", "fig-overlay-ring.spring_rate", "fig-indices", "fig-heatmap",
            "fig-map", "fig-steady"} <= set(page.figures)
    assert "fig-convergence" not in page.figures              # nothing is sampled in a level design
    assert (folder / "sensitivity.parquet").is_file()         # the analysis ran for the report


def test_saltelli_report_has_bands_indices_convergence_and_time_resolved_indices(in_tmp, monkeypatch):
    factors = {"spool.spring_rate": _range("spool.spring_rate", 0.85, 1.15),
               "ring.spring_rate": _range("ring.spring_rate", 0.8, 1.2)}
    folder = _study(in_tmp, "salt", factors=factors, design={"name": "saltelli", "samples": 8})
    page = parse(folder / "report.html")
    assert {"fig-bands", "fig-indices", "fig-heatmap", "fig-convergence", "fig-timeresolved", "fig-map",
            "fig-steady"} <= set(page.figures)
    # the report reads the study's index (every batch file's footer and records) once, and the
    # bands are the same as when each read looks it up for itself
    from pipeline import store
    from pipeline.report import data as report_data

    calls, read_index = [], store.read_index
    monkeypatch.setattr(store, "read_index", lambda *a, **k: calls.append(a) or read_index(*a, **k))
    loaded = report_data.load(folder)
    assert loaded.large and len(calls) == 1
    monkeypatch.setattr(store, "read_index", read_index)
    ids = list(loaded.ok_runs["run_id"])
    x, bands = report_data._band_matrix(store.StudyLayout(folder), ids)
    assert set(bands) == set(loaded.bands) and all(np.array_equal(bands[s], loaded.bands[s]) for s in bands)
    assert all(np.array_equal(x[a], loaded.band_x[a]) for a in x)


@pytest.mark.slow
def test_latin_hypercube_report_and_figures_follow_the_stored_data(in_tmp, monkeypatch):
    factors = {"spool.precompression": _range("spool.precompression", 0.9, 1.1),
               "orifice.diameter": _range("orifice.diameter", 0.8, 1.2)}
    folder = _study(in_tmp, "lhs", factors=factors, design={"name": "latin_hypercube", "samples": 12})
    page = parse(folder / "report.html")
    from pipeline import store as _store
    from pipeline.report import data as report_data

    calls, read_index = [], _store.read_index
    monkeypatch.setattr(_store, "read_index", lambda *a, **k: calls.append(a) or read_index(*a, **k))
    assert not report_data.load(folder).large
    monkeypatch.setattr(_store, "read_index", read_index)    # (undo() would also undo in_tmp's chdir)
    assert len(calls) == 1                      # one look at the index for every run's trace
    assert {"fig-overlay", "fig-indices", "fig-heatmap", "fig-convergence", "fig-map", "fig-steady"} <= set(page.figures)
    # one stored value changes: the map (runs.parquet) and the overlay (a time series) follow it
    runs = pd.read_parquet(folder / "runs.parquet")
    runs.loc[3, "regulated_pressure_pa"] *= 1.01
    runs.to_parquet(folder / "runs.parquet", index=False)
    from pipeline import batches, store

    index = store.read_index(store.StudyLayout(folder))
    victim = index[runs.loc[5, "run_id"]]
    pf = pq.ParquetFile(victim.path)
    _, records = batches.read_batch_records(victim.path)
    entries = []
    for r in records:                 # the batch file again, one value of the victim's changed
        frame = pf.read_row_group(r["row_group"]).to_pandas() if r["row_group"] is not None else None
        if r["run_id"] == victim.record["run_id"]:
            frame.loc[len(frame) // 2, "gallery_pressure_pa"] += 1000.0
        entries.append(batches.BatchEntry({k: v for k, v in r.items() if k not in ("row_group", "timeseries_rows")},
                                          frame))
    victim.path.write_bytes(batches.encode_batch(entries)[0])
    assert runner.invoke(app, ["report", "results/lhs", "--no-analyze"]).exit_code == 0
    again = parse(folder / "report.html")
    assert again.figures["fig-map"] != page.figures["fig-map"]
    assert again.figures["fig-overlay"] != page.figures["fig-overlay"]
    assert again.figures["fig-steady"] == page.figures["fig-steady"]      # the base pump did not change


def test_failed_runs_appear_in_the_table_and_the_map(in_tmp):
    folder = _study(in_tmp, "broken", rc=1, factors=None, design={"name": "list", "cases": [
        {"label": "a", "spool.spring_rate": 0.9 * get_value(load_pump(PUMP), "spool.spring_rate")},
        {"label": "impossible", "geometry.max_eccentricity": 0.0045},    # rotor + e_max beyond the ring
        {"label": "b", "spool.spring_rate": 1.1 * get_value(load_pump(PUMP), "spool.spring_rate")}]})
    page = parse(folder / "report.html")
    message = pd.read_parquet(folder / "runs.parquet").set_index("label").loc["impossible", "message"]
    assert '<tr class="failed">' in page.text and "impossible" in page.text
    assert message.split(":")[0] in page.text
    assert "failed 1." in page.text                       # the map's counts
    assert "Not available" in page.text                   # no sensitivity with a failed run, said why
    assert np.all([f in page.figures for f in ("fig-map", "fig-steady")])


def _timelines(path: Path) -> dict[str, dict[str, np.ndarray]]:
    """entity -> {timeline: values} of the temporal scalar chunks of an .rrd."""
    from rerun.chunk import RrdReader

    out: dict[str, dict[str, np.ndarray]] = {}
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        if chunk.is_static or "Scalars:scalars" not in batch.schema.names:
            continue
        out[chunk.entity_path] = {name: batch.column(name).cast("int64").to_numpy()
                                  for name in ("sim_time", "engine_speed_rpm") if name in batch.schema.names}
    return out


def test_a_ramp_recording_has_an_engine_speed_timeline_and_a_cycle_has_not(in_tmp):
    from pipeline.recording import entity_part

    path = in_tmp.write_study("ramp.yaml", name="ramp", solver="fast", jobs=1)
    assert runner.invoke(app, ["run", str(path)]).exit_code == 0
    folder = in_tmp.tmp_path / "results" / "ramp"
    series = pd.read_parquet(folder / "timeseries")
    rid = series["run_id"].iloc[0]
    lines = _timelines(folder / "study.rrd")[f"/gallery_pressure/{entity_part(rid)}"]
    speed = series[series["run_id"] == rid].sort_values("time_s")["engine_speed_rpm"].to_numpy()
    np.testing.assert_array_equal(lines["engine_speed_rpm"], np.rint(speed).astype(np.int64))
    cycle = in_tmp.write_study("cycle.yaml", name="cycle", solver="fast", jobs=1, scenario={
        "profile": {"kind": "steps", "times_s": [0, 1, 2], "speeds_rpm": [1500, 2500, 1500], "duration_s": 3},
        "output_rate_hz": 10})
    assert runner.invoke(app, ["run", str(cycle)]).exit_code == 0
    lines = _timelines(in_tmp.tmp_path / "results" / "cycle" / "study.rrd")
    assert lines and all("engine_speed_rpm" not in v for v in lines.values())   # speed falls: no such axis


def test_a_steady_study_map_marks_unstable_runs_as_oscillating(in_tmp):
    """A steady run has no simulated oscillation: its map colours a run unstable at some speed
    (``stable`` false) as oscillating and maps the least-damped damping ratio."""
    folder = _study(in_tmp, "steadymap", scenario={"profile": {"kind": "steady", "speeds_rpm": [2000, 3500]}},
                    factors={"spool.damping": {"values": [0.5, 4.0, 30.0]}, "ring.damping": {"values": [15.0, 3700.0]}},
                    design="full_factorial")
    runs = pd.read_parquet(folder / "runs.parquet")
    unstable = int((~runs["stable"]).sum())
    assert 0 < unstable < len(runs)
    page = parse(folder / "report.html")
    assert f"oscillating {unstable}," in page.text
    assert "<th>stable</th>" in page.text and "<th>unstable from [rpm]</th>" in page.text

"""docs/parameters.md, docs/outputs.md and `vdop-doe params`: generated from the code, checked
against the shipped files read independently (plain yaml, pyarrow, pandas)."""
from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
REFERENCE = REPO / "configs" / "pumps" / "reference.yaml"


def _load_yaml(path: Path):
    """yaml.safe_load, with the YAML 1.2 floats (4.566e8) that YAML 1.1 leaves as strings."""
    def number(v):
        if isinstance(v, str):
            try:
                return float(v)
            except ValueError:
                return v
        return v

    def walk(node):
        if isinstance(node, dict):
            return {k: walk(v) for k, v in node.items()}
        if isinstance(node, list):
            return [walk(v) for v in node]
        return number(node)

    return walk(yaml.safe_load(path.read_text()))


def _flat_keys(data: dict) -> dict[str, object]:
    out = {}
    for key, value in data.items():
        if isinstance(value, dict):
            out.update({f"{key}.{k}": v for k, v in value.items()})
        else:
            out[key] = value
    return out


def _make_reference():
    spec = importlib.util.spec_from_file_location("make_reference", REPO / "docs" / "make_reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _table_rows(markdown: str) -> dict[str, list[str]]:
    """First cell (a `key`) -> the row's cells, of every table row of a markdown text."""
    rows = {}
    for line in markdown.splitlines():
        m = re.match(r"^\| `([^`]+)` \|(.*)\|$", line)
        if m:
            rows.setdefault(m.group(1), [c.strip() for c in m.group(2).split(" | ")])
    return rows


def test_the_committed_reference_docs_are_what_the_code_generates():
    """docs/parameters.md and docs/outputs.md are docs/make_reference.py's output: a key, a unit,
    a range or a column changed in the code without regenerating them fails here."""
    for path, text in _make_reference().documents().items():
        assert path.is_file(), f"{path} missing: run python docs/make_reference.py"
        assert path.read_text(encoding="utf-8") == text, f"{path.name} is out of date: run python docs/make_reference.py"


def _params_row(doe, *args):
    result = doe.invoke("params", *args, rc=0)
    lines = result.output.strip().splitlines()
    header = lines[0].split()
    assert header[:3] == ["key", "unit", "value"], result.output
    return lines


def test_params_key_prints_the_row_with_unit_and_the_reference_value(doe):
    lines = _params_row(doe, "--key", "spool.spring_rate")
    assert len(lines) == 2, lines                                 # the header and the one row
    cells = re.split(r"\s{2,}", lines[1].strip())
    expected = _load_yaml(REFERENCE)["spool"]["spring_rate"]
    assert cells[0] == "spool.spring_rate" and cells[1] == "N/m"
    assert float(cells[2]) == pytest.approx(expected, rel=1e-12)
    assert "eq 2.6" in cells                                       # m_s x'' = ... - k_s (x_s0 + x_s) ...


def test_params_of_another_pump_shows_its_values(doe, tmp_path):
    pump = _load_yaml(REFERENCE)
    pump["ring"]["spring_rate"] = 1234.5
    path = tmp_path / "other.yaml"
    path.write_text(yaml.safe_dump(pump))
    cells = re.split(r"\s{2,}", _params_row(doe, str(path), "--key", "ring.spring_rate")[1].strip())
    assert cells[:3] == ["ring.spring_rate", "N/m", "1234.5"]


def test_an_unknown_key_is_one_line_with_close_matches_and_exit_2(doe):
    result = doe.invoke("params", "--key", "spool.sprng_rate", rc=2)
    lines = result.output.strip().splitlines()
    assert len(lines) == 1, result.output
    assert lines[0].startswith("error: --key: got 'spool.sprng_rate'; allowed: ")
    assert "spool.spring_rate" in lines[0] and "Traceback" not in result.output


def test_every_key_of_the_reference_pump_file_is_in_the_table_with_its_value(doe):
    """Every key of configs/pumps/reference.yaml (read with plain yaml) is a row of `vdop-doe
    params` and of docs/parameters.md, with the file's value."""
    keys = _flat_keys(_load_yaml(REFERENCE))
    printed = {re.split(r"\s{2,}", line.strip())[0]: re.split(r"\s{2,}", line.strip())
               for line in _params_row(doe)[1:]}
    doc = _table_rows((REPO / "docs" / "parameters.md").read_text())
    for key, value in keys.items():
        assert key in printed, key
        assert key in doc, key
        if isinstance(value, float) or isinstance(value, int) and not isinstance(value, bool):
            assert float(doc[key][2]) == pytest.approx(value, rel=1e-12), key      # cells: meaning, unit, value
        elif isinstance(value, list):
            assert [float(v) for v in doc[key][2].strip("[]").split(", ")] == pytest.approx(value, rel=1e-12), key
        elif isinstance(value, bool):
            assert doc[key][2] == str(value).lower(), key


def test_every_study_key_of_the_shipped_studies_is_documented():
    """Every top-level, scenario and profile key the shipped studies use (plain yaml) has a row."""
    doc = _table_rows((REPO / "docs" / "parameters.md").read_text())
    for path in sorted((REPO / "configs").glob("*.yaml")):
        study = yaml.safe_load(path.read_text())
        for key in study:
            assert key in doc, (path.name, key)
        for key in study["scenario"]:
            assert f"scenario.{key}" in doc, (path.name, key)
        profile = study["scenario"]["profile"]
        for key in profile:
            assert (f"{profile['kind']}.{key}" if key != "kind" else "scenario.profile.kind") in doc, (path.name, key)
        if isinstance(study["design"], dict):
            for key in study["design"]:
                assert key == "name" or f"design.{key}" in doc, (path.name, key)


def test_the_shipped_pump_files_carry_a_unit_comment_on_every_number():
    """Each `key: number` line of configs/pumps/*.yaml ends in a comment naming its unit in
    brackets, the unit of the docs' table for that key ([-] for a pure number)."""
    doc = _table_rows((REPO / "docs" / "parameters.md").read_text())
    for path in sorted((REPO / "configs" / "pumps").glob("*.yaml")):
        section = None
        for line in path.read_text().splitlines():
            top = re.match(r"^([a-z_]+):", line)
            if top:
                section = top.group(1)
                continue
            m = re.match(r"^  ([a-z_]+):\s*([-+0-9.eE]+|null)\s*(#.*)?$", line)
            if m is None or section is None:
                continue
            key = f"{section}.{m.group(1)}"
            assert m.group(3), (path.name, key, "no comment")
            assert f"[{doc[key][1]}]" in m.group(3), (path.name, key, m.group(3), doc[key][1])


def test_outputs_doc_names_every_column_of_a_real_study_with_the_stored_units(doe):
    """Run a 3-run study; every column of its runs.parquet (factor columns aside) and of its
    stored time series is a row of docs/outputs.md, a series with the unit its Arrow field
    metadata carries."""
    folder = doe.tmp_path / "results"
    doe.invoke("run", str(doe.write_study(solver="fast")), "--out", str(folder), "--no-rrd", rc=0)
    study = folder / "small"
    doc = _table_rows((REPO / "docs" / "outputs.md").read_text())
    runs = pd.read_parquet(study / "runs.parquet")
    for col in runs.columns:
        if col == "spool.spring_rate":
            assert "<factor key>" in doc
            continue
        assert col in doc, col
    for col in ("n_warnings", "warnings"):
        assert col in runs.columns and col in doc
    batch = next((study / "timeseries").glob("*.parquet"))
    schema = pq.read_schema(batch)
    for field in schema:
        assert field.name in doc, field.name
        if field.metadata and b"unit" in field.metadata:
            assert doc[field.name][0] == field.metadata[b"unit"].decode(), field.name


def test_sensitivity_columns_are_documented(doe):
    """sensitivity.parquet's columns (n_dropped among them) each have a row in docs/outputs.md."""
    from pipeline.analysis.study import INDEX_COLUMNS

    doc = _table_rows((REPO / "docs" / "outputs.md").read_text())
    assert "n_dropped" in INDEX_COLUMNS
    for col in INDEX_COLUMNS:
        assert col in doc, col

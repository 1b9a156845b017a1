"""The thesis comparison (docs/thesis-comparison.md) computed from runs, and its agreements.

The four shipped studies (configs/thesis_ramp.yaml, dyno.yaml, springs.yaml, orifices.yaml; 16
runs) are run here with the fast solver (its accuracy against the reference solver is tested in
test_fast_accuracy.py), and :func:`pipeline.comparison.statements` is computed from their stored
metrics and time series -- not from stored numbers.  Expected verdicts are the thesis' own
statements (Celebi 2013, chapter 3): all of §3.4 except the stiff spool spring at x1.5, which the
model cannot reproduce by its structure (the statement's ``why`` says so), and the §3.2/§3.3
base-case statements the calibration (configs/calibration/thesis.yaml) targets.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.comparison import markdown, run_shipped, statements

pytestmark = pytest.mark.slow   # every test here is over ~20 s (a cluster, a calibration, the thesis study)

CONFIGS = Path(__file__).resolve().parents[2] / "configs"

# §3.4 (Figs 3.11-3.14) as the issue asks, and the base case of §§3.2-3.3
MUST_AGREE = (
    "3.11-half-early", "3.11-half-low", "3.11-x2", "3.12-base", "3.12-half", "3.12-stiff",
    "3.13-half", "3.13-wider", "3.13-x2", "3.14-opposite",
    "3.2-onset", "3.2-plateau", "3.2-1pu", "3.3-flow", "3.5-ecc", "3.7-1pu", "3.7-low", "3.8-flow", "3.9-0.2",
    "3.10-ecc",
)
# cannot agree by the model's structure (see each statement's why)
STRUCTURAL = ("3.5-0.3", "3.11-x1.5")


@pytest.fixture(scope="module")
def items(tmp_path_factory):
    runs = run_shipped(CONFIGS, tmp_path_factory.mktemp("comparison") / "results", solver="fast", jobs=1)
    return {s.id: s for s in statements(runs)}


def test_every_figure_of_the_results_chapter_has_a_statement(items):
    figures = {f.strip() for s in items.values() for f in s.figure.split(",")}
    assert {f"3.{i}" for i in range(2, 15)} <= figures


@pytest.mark.parametrize("sid", MUST_AGREE)
def test_statement_agrees(items, sid):
    s = items[sid]
    assert s.verdict == "agrees", f"{s.id}: {s.thesis}: model {s.model} ({s.criterion})"


@pytest.mark.parametrize("sid", STRUCTURAL)
def test_structural_disagreements_say_why(items, sid):
    s = items[sid]
    assert s.verdict == "differs" and s.why.startswith("cannot by structure")


def test_every_non_agreement_has_a_reason_and_the_table_lists_all(items):
    assert all(s.why for s in items.values() if not s.agrees)
    text = markdown(list(items.values()), {"solver": "fast"})
    assert text.count("\n| 3.") == len(items)
    assert f"{sum(s.agrees for s in items.values())} of {len(items)} agree" in text

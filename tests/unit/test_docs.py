"""The documentation as a user meets it: the README's code blocks run as written, the profile and
design examples of the README and the guide are accepted by the study loader, and every relative
link and ``#anchor`` of README.md, CHANGELOG.md and docs/*.md points at a file and a heading that
exist (GitHub's heading slugs)."""
from __future__ import annotations

import re
import shutil
import subprocess
import sys
import unicodedata
from pathlib import Path

import pytest
import yaml

from pipeline.study import load_study

REPO = Path(__file__).resolve().parents[2]
README = REPO / "README.md"
GUIDE = REPO / "docs" / "guide.md"
DOCS = [README, REPO / "CHANGELOG.md", *sorted((REPO / "docs").glob("*.md"))]

FENCE = re.compile(r"^```([\w-]*)[^\n]*\n(.*?)^```[ \t]*$", re.S | re.M)
LINK = re.compile(r"!?\[(?:[^\]\[]|\[[^\]]*\])*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def code_blocks(path: Path, language: str) -> list[str]:
    return [body for lang, body in FENCE.findall(path.read_text(encoding="utf-8")) if lang == language]


def one_block(path: Path, language: str, needle: str) -> str:
    found = [b for b in code_blocks(path, language) if needle in b]
    assert len(found) == 1, f"{path.name}: {len(found)} {language} blocks contain {needle!r}"
    return found[0]


# ----------------------------------------------------------------------------- GitHub's slugs
def github_slug(heading: str) -> str:
    """The anchor GitHub gives a heading: lower case, punctuation dropped (word characters,
    hyphens and spaces kept), each space a hyphen."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading.strip())   # a link's text stays
    text = text.lower()
    kept = "".join(c for c in text if c in "-_ " or unicodedata.category(c)[0] in "LN" or c == "_")
    return kept.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    text = FENCE.sub("", path.read_text(encoding="utf-8"))
    seen: dict[str, int] = {}
    out = set()
    for line in text.splitlines():
        m = re.match(r"^(#{1,6})\s+(.*?)\s*#*\s*$", line)
        if not m:
            continue
        slug = github_slug(m.group(2))
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def test_github_slug_rules():
    # the cases that occur in these docs, as GitHub renders them
    assert github_slug("Leakage, relief valve, oil temperature") == "leakage-relief-valve-oil-temperature"
    assert github_slug("Large studies: analyze, report, study.rrd") == "large-studies-analyze-report-studyrrd"
    assert github_slug("### `vdop-doe calibrate`".lstrip("# ")) == "vdop-doe-calibrate"
    assert github_slug("Stops, the start of a profile and the speed range") == \
        "stops-the-start-of-a-profile-and-the-speed-range"
    assert github_slug("Tutorial (ten minutes)") == "tutorial-ten-minutes"


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(REPO)))
def test_relative_links_resolve(doc):
    text = FENCE.sub("", doc.read_text(encoding="utf-8"))
    text = re.sub(r"`[^`\n]*`", "", text)   # inline code is not a link
    broken = []
    for target in LINK.findall(text):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):   # http:, https:, mailto:
            continue
        path_part, _, anchor = target.partition("#")
        dest = doc if not path_part else (doc.parent / path_part).resolve()
        if not dest.exists():
            broken.append(f"{target}: no file {dest}")
            continue
        if anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            broken.append(f"{target}: no heading with anchor #{anchor} in {dest.name}")
    assert not broken, "\n".join(broken)


def test_no_doc_or_code_points_outside_the_repository():
    needle = "../" + "shared"   # users never see the session's shared folder
    files = [*DOCS, *REPO.glob("model/**/*.py"), *REPO.glob("pipeline/**/*.py"), *REPO.glob("benchmarks/*.py"),
             *REPO.glob("configs/**/*.yaml"), REPO / ".ci" / "run"]
    assert [str(f) for f in files if f.is_file() and needle in f.read_text(encoding="utf-8", errors="replace")] == []


def test_benchmarks_named_in_the_docs_exist():
    named = set()
    for doc in DOCS:
        named |= set(re.findall(r"benchmarks/(\w+\.py)", doc.read_text(encoding="utf-8")))
    assert named, "performance.md names the benchmarks that make its tables"
    assert sorted(n for n in named if not (REPO / "benchmarks" / n).is_file()) == []


# ----------------------------------------------------------------------------- the README
def test_readme_starts_with_the_two_commands_and_stays_short():
    first = code_blocks(README, "bash")[0].splitlines()
    assert first[0].startswith("pip install -e . && vdop-doe run configs/springs.yaml")
    assert first[1].startswith("pip install -e '.[test]' && pytest")
    assert len(README.read_text(encoding="utf-8").splitlines()) <= 270


def test_python_api_example_runs(monkeypatch):
    code = one_block(README, "python", "simulate(pump, scenario")
    monkeypatch.chdir(REPO)   # the example's pump path is relative to the repository
    namespace: dict = {}
    exec(compile(code, "README.md (Python API)", "exec"), namespace)
    result, ts = namespace["result"], namespace["ts"]
    assert result.status == "ok"
    # the stiffer spool's series: SI columns over the scenario's 0..50 s grid at 10 Hz
    assert len(ts) == 501 and ts["time_s"].iloc[-1] == pytest.approx(50.0)
    assert {"gallery_pressure_pa", "engine_speed_rpm"} <= set(ts.columns)


def _tiny_study(doe, name: str, **overrides) -> Path:
    """A short study named like the README's, run into doe.tmp_path/results."""
    path = doe.write_study(f"{name}.yaml", name=name, solver="fast", **overrides)
    doe.cli("run", path, "--no-rrd", "--out", doe.tmp_path / "results", rc=0, timeout=300)
    return doe.tmp_path / "results" / name


def _run_snippet(code: str, results: Path, title: str) -> dict:
    code = code.replace('"results/', f'"{results.as_posix()}/')
    namespace: dict = {}
    exec(compile(code, title, "exec"), namespace)
    return namespace


def test_readme_pandas_snippet_of_a_one_at_a_time_study(doe):
    folder = _tiny_study(doe, "springs", factors={"spool.spring_rate": {"scale": [0.5, 1, 2]},
                                                  "ring.spring_rate": {"scale": [0.5, 1, 2]}})
    for doc in (README, GUIDE):
        code = one_block(doc, "python", "results/springs/runs.parquet")
        ns = _run_snippet(code, folder.parent, f"{doc.name} (springs)")
        runs, ts, one = ns["runs"], ns["ts"], ns["one"]
        assert len(runs) == 5 and set(runs.status) == {"ok"}
        # long format: every run's 101 output samples (10 s at 10 Hz)
        assert len(ts) == 5 * 101 and ts.run_id.nunique() == 5
        assert {"time_s", "gallery_pressure_pu"} <= set(one.columns)
        assert len(one) == 101


@pytest.mark.slow
def test_readme_sensitivity_snippet(doe):
    factors = {"spool.spring_rate": {"scale_range": [0.9, 1.1]}, "ring.spring_rate": {"scale_range": [0.9, 1.1]}}
    folder = _tiny_study(doe, "sobol", factors=factors, design={"name": "saltelli", "samples": 16})
    doe.cli("analyze", folder, "--resamples", "20", rc=0, timeout=300)
    for doc in (README, GUIDE):
        code = one_block(doc, "python", "results/sobol/sensitivity.parquet")
        ns = _run_snippet(code, folder.parent, f"{doc.name} (sobol)")
        st = ns["st"]
        assert sorted(st.factor) == sorted(factors)   # one ST row per factor
        assert ((st.conf_low <= st.value) & (st.value <= st.conf_high)).all()
        assert len(ns["conv"]) > 0
    assert {"time_s", "signal", "factor", "index"} <= set(ns["over_time"].columns)   # the guide's time-resolved table


def test_readme_params_command():
    command = one_block(README, "bash", "vdop-doe params").strip().splitlines()[0].split("#")[0].split()
    from pipeline.cli import app
    import typer.main

    if "params" not in typer.main.get_command(app).commands:
        pytest.skip("vdop-doe params does not exist yet")
    done = subprocess.run([sys.executable, "-m", "pipeline.cli", *command[1:]], cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "spool.spring_rate" in done.stdout and "N/m" in done.stdout


# ----------------------------------------------------------------------------- profile and design examples
def _example_lines(doc: Path, key: str) -> list[str]:
    """The one-line examples ``<key>: ...`` of a document's yaml blocks."""
    lines = [line for block in code_blocks(doc, "yaml") for line in block.splitlines()
             if line.startswith(f"{key}:")]
    return [line for line in lines if not (key == "design" and line.strip() == "design:")]


def _study_folder(tmp_path: Path) -> Path:
    shutil.copytree(REPO / "configs" / "pumps", tmp_path / "pumps")
    shutil.copytree(REPO / "configs" / "profiles", tmp_path / "profiles")
    csv_block = one_block(GUIDE, "text", "label,spool.spring_rate")   # the guide's cases.csv
    (tmp_path / "cases.csv").write_text(csv_block)
    return tmp_path


LEVELS = {"spool.spring_rate": {"scale": [0.5, 1, 2]}, "ring.spring_rate": {"values": [2500, 5000]}}
RANGES = {"spool.spring_rate": {"scale_range": [0.8, 1.2]}, "ring.spring_rate": {"range": [4000, 6000]}}


@pytest.mark.parametrize("doc", [README, GUIDE], ids=["README", "guide"])
def test_profile_examples_are_valid_studies(doc, tmp_path):
    folder = _study_folder(tmp_path)
    examples = _example_lines(doc, "profile")
    kinds = set()
    for i, line in enumerate(examples):
        profile = yaml.safe_load(line)["profile"]
        kinds.add(profile["kind"])
        path = folder / f"profile{i}.yaml"
        path.write_text(yaml.safe_dump({"name": f"p{i}", "pump": "pumps/reference.yaml",
                                        "scenario": {"profile": profile}, "factors": LEVELS,
                                        "design": "one_at_a_time"}))
        study = load_study(path)
        assert study.profile.kind == profile["kind"], line
    assert kinds == {"ramp", "steps", "table", "steady"}


@pytest.mark.parametrize("doc", [README, GUIDE], ids=["README", "guide"])
def test_design_examples_are_valid_studies(doc, tmp_path):
    folder = _study_folder(tmp_path)
    examples = _example_lines(doc, "design")
    names = set()
    for i, line in enumerate(examples):
        design = yaml.safe_load(line)["design"]
        name = design if isinstance(design, str) else design["name"]
        names.add(name)
        data = {"name": f"d{i}", "pump": "pumps/reference.yaml",
                "scenario": {"profile": {"kind": "ramp", "start_rpm": 0, "end_rpm": 3000, "duration_s": 50}},
                "design": design}
        if name in ("one_at_a_time", "full_factorial"):
            data["factors"] = LEVELS
        elif name not in ("list", "csv"):
            data["factors"] = RANGES
        path = folder / f"design{i}.yaml"
        path.write_text(yaml.safe_dump(data))
        study = load_study(path)
        assert study.design == name and study.size >= 2, line
    assert names == {"one_at_a_time", "full_factorial", "latin_hypercube", "sobol", "halton", "morris",
                     "saltelli", "list", "csv"}


def test_performance_tables_name_their_benchmark():
    """Each measured section of docs/performance.md says which benchmark makes it, and the page
    reads as a reference, not a lab notebook: no commit hashes, no days."""
    text = (REPO / "docs" / "performance.md").read_text(encoding="utf-8")
    sections = re.split(r"^## ", FENCE.sub("", text), flags=re.M)[1:]
    measured = [s for s in sections if "|---" in s and not s.startswith("Accuracy")]
    assert measured
    assert [s.splitlines()[0] for s in measured if not re.search(r"benchmarks/\w+\.py", s)] == []
    assert re.findall(r"\b(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,40}\b", text) == []
    assert re.findall(r"(?i)\b(?:afternoon|evening|yesterday|today|this session|slow day)\b", text) == []

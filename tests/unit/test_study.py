"""Study files: the shipped studies, whole-file validation and overrides (pipeline/study.py).

Expected values come from the issue and the thesis (§3.4: base, 0.5, 1.5 and 2 times the base
value on a 0 -> 3000 rpm ramp in 50 s) and from the reference pump file.
"""
from __future__ import annotations

import pytest
import yaml

from pipeline.study import StudyError, load_study, parse_overrides

SHIPPED = ("springs", "orifices", "thesis_ramp", "dyno", "lhs", "sobol", "morris")
THESIS_SCALES = [0.5, 1.0, 1.5, 2.0]
THESIS_RAMP = {"kind": "ramp", "start_rpm": 0, "end_rpm": 3000, "duration_s": 50}


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_studies_validate(doe, name):
    study = load_study(doe.configs / f"{name}.yaml")
    assert study.name == name
    assert study.pump_path == doe.pump_file.resolve()        # pumps/reference.yaml, relative to configs/
    assert len(study.run_cases()) >= 1


@pytest.mark.parametrize("name, keys", [("springs", ["spool.spring_rate", "ring.spring_rate"]),
                                        ("orifices", ["orifice.diameter", "valve.hole_diameter"])])
def test_sensitivity_studies_are_the_thesis_ones(doe, name, keys):
    study = load_study(doe.configs / f"{name}.yaml")
    assert [f.key for f in study.factors] == keys
    assert all(list(f.scales) == THESIS_SCALES for f in study.factors)
    assert study.scenario["profile"] == THESIS_RAMP
    assert study.design == "one_at_a_time" and len(study.run_cases()) == 1 + 3 + 3


def test_thesis_ramp_and_dyno_are_single_runs(doe):
    ramp = load_study(doe.configs / "thesis_ramp.yaml")
    assert ramp.scenario["profile"] == {"kind": "ramp", "start_rpm": 700, "end_rpm": 4000, "duration_s": 600}
    dyno = load_study(doe.configs / "dyno.yaml")
    assert dyno.profile.duration_s == 600 and dyno.profile.speeds_rpm.min() >= 800
    assert "not measured" in (doe.configs / "dyno.yaml").read_text().lower()
    assert len(ramp.run_cases()) == len(dyno.run_cases()) == 1


def test_lhs_study_is_large_enough(doe):
    study = load_study(doe.configs / "lhs.yaml")
    assert study.design == "latin_hypercube" and len(study.factors) >= 6
    assert len(study.run_cases()) >= 200
    assert not [rc for rc in study.run_cases() if rc.invalid]


def test_exponent_floats_load_as_numbers(doe):
    path = doe.write_study(factors={"ring.spring_rate": {"values": ["1.5e4", "2.5e4"]}})
    path.write_text(path.read_text().replace("'1.5e4'", "1.5e4").replace("'2.5e4'", "2.5e4"))
    assert load_study(path).factors[0].levels == (1.5e4, 2.5e4)


# -------------------------------------------------------------------------------- errors


def error_of(path, overrides=None) -> StudyError:
    with pytest.raises(StudyError) as err:
        load_study(path, overrides)
    return err.value


@pytest.mark.parametrize("overrides, key, words", [
    ({"factors": {"spool.sprng_rate": {"scale": [1, 2]}}}, "factors.spool.sprng_rate",
     "did you mean 'spool.spring_rate'"),
    ({"factors": {"valve.flow_law": {"values": [1]}}}, "factors.valve.flow_law", "numeric pump parameter"),
    ({"factors": {"spool.spring_rate": {"scale": [0.5, "big"]}}}, "factors.spool.spring_rate.scale[1]",
     "finite number"),
    ({"factors": {"spool.spring_rate": {"scale": []}}}, "factors.spool.spring_rate.scale", "non-empty"),
    ({"factors": {"spool.spring_rate": {"scale": [1, 1]}}}, "factors.spool.spring_rate.scale", "distinct"),
    ({"factors": {"spool.spring_rate": {"scale": [-1]}}}, "factors.spool.spring_rate.scale", "allowed: a number >"),
    ({"factors": {"spool.spring_rate": {"range": [3000, 5000]}}}, "factors.spool.spring_rate", "needs levels"),
    ({"factors": {"spool.spring_rate": {"scale": [1], "values": [2]}}}, "factors.spool.spring_rate", "exactly one"),
    ({"design": {"name": "latin_hypercube"}, "factors": {"spool.spring_rate": {"range": [3000, 5000]}}},
     "design.samples", "missing"),
    ({"design": "latin_hypercub"}, "design", "did you mean 'latin_hypercube'"),
    ({"scenario": {"profile": {"kind": "table", "path": "nowhere.csv"}}}, "scenario", "does not exist"),
    ({"scenario": {"profile": {"kind": "ramp", "start_rpm": 0}}}, "scenario.profile.end_rpm", "missing"),
    ({"scenario": {"profile": dict(THESIS_RAMP), "rate": 3}}, "scenario.rate", "unknown key"),
    ({"name": "../escape"}, "name", "one folder name"),
    ({"name": "a/b"}, "name", "one folder name"),
    ({"pump": "pumps/nope.yaml"}, "pump", "does not exist"),
    ({"jobs": 0}, "jobs", "integer >= 1"),
    ({"timeout_s": -1}, "timeout_s", "> 0"),
    ({"solver": "rk4"}, "solver", "allowed: reference, fast"),
    ({"solver_options": {"rtoll": 1e-6}}, "solver_options.rtoll", "did you mean 'rtol'"),
    ({"seeds": 3}, "seeds", "did you mean 'seed'"),
    ({"measured": "trace.csv"}, "measured", "does not exist"),
])
def test_bad_study_names_the_key(doe, overrides, key, words):
    err = error_of(doe.write_study(), overrides)
    assert err.key == key and words in str(err)
    assert str(err).startswith(str(doe.tmp_path / "study.yaml"))
    assert "\n" not in str(err)


def test_malformed_yaml_gives_the_line(doe):
    err = error_of(doe.write_study(text="name: x\nfactors: {a: [1, 2}\n"))
    assert err.key == "<yaml>" and "line 2" in str(err)


def test_yaml_is_loaded_safely(doe, tmp_path):
    marker = tmp_path / "pwned"
    text = f"name: !!python/object/apply:os.system ['touch {marker}']\n"
    err = error_of(doe.write_study(text=text))
    assert err.key == "<yaml>" and not marker.exists()


def test_measured_trace_needs_its_columns(doe, tmp_path):
    (tmp_path / "trace.csv").write_text("time_s,pressure\n0,1\n1,2\n")
    err = error_of(doe.write_study(measured="trace.csv"))
    assert err.key == "measured" and "gallery_pressure_pa" in str(err)
    (tmp_path / "trace.csv").write_text("time_s,gallery_pressure_bar\n0,1\n1,2.5\n")
    study = load_study(doe.write_study(measured="trace.csv"))
    assert list(study.measured["gallery_pressure_pa"]) == [1e5, 2.5e5]           # bar -> Pa at the edge


def test_csv_design_reads_cases(doe, tmp_path):
    (tmp_path / "cases.csv").write_text("label,spool.spring_rate,ring.spring_rate\nsoft,3000,2e4\nstiff,5000,3e4\n")
    study = load_study(doe.write_study(factors=None, design={"name": "csv", "path": "cases.csv"}))
    assert [(c.label, c.values) for c in study.cases()] == [
        ("soft", {"spool.spring_rate": 3000.0, "ring.spring_rate": 2e4}),
        ("stiff", {"spool.spring_rate": 5000.0, "ring.spring_rate": 3e4})]
    (tmp_path / "cases.csv").write_text("spool.sprig_rate\n3000\n")
    assert "did you mean 'spool.spring_rate'" in str(error_of(doe.write_study(factors=None, design={"name": "csv", "path": "cases.csv"})))


# ----------------------------------------------------------------------------- overrides


def test_overrides_reach_nested_and_dotted_keys(doe):
    path = doe.write_study()
    overrides = parse_overrides(["name=quick", "scenario.profile={kind: steady, speeds_rpm: [2000, 3000]}",
                                 "factors.spool.spring_rate.scale=[0.5, 1]"])
    study = load_study(path, overrides)
    assert study.name == "quick"
    assert study.profile.speeds_rpm == (2000.0, 3000.0)
    assert study.factors[0].scales == (0.5, 1.0)
    assert yaml.safe_load(path.read_text())["name"] == "small"        # the file is untouched


def test_bad_override_is_a_study_error():
    with pytest.raises(StudyError, match="KEY=VALUE"):
        parse_overrides(["scenario"])


def test_scale_range_is_a_range_in_multiples_of_the_base_value(doe):
    """scale_range: [lo, hi] is range: [lo x base, hi x base]: same bounds, same run ids."""
    from model.params import get_value, load_pump

    base = get_value(load_pump(doe.pump_file), "ring.spring_rate")
    design = {"name": "latin_hypercube", "samples": 4}
    by_scale = load_study(doe.write_study("a.yaml", factors={"ring.spring_rate": {"scale_range": [0.8, 1.2]}},
                                          design=design))
    by_value = load_study(doe.write_study("b.yaml", factors={"ring.spring_rate": {"range": [0.8 * base, 1.2 * base]}},
                                          design=design))
    assert by_scale.factors[0].bounds == pytest.approx((0.8 * base, 1.2 * base), rel=1e-15)
    assert [rc.run_id for rc in by_scale.run_cases()] == [rc.run_id for rc in by_value.run_cases()]
    with pytest.raises(StudyError, match=r"factors.ring.spring_rate.scale_range: got \[1.2, 0.8\]"):
        load_study(doe.write_study("c.yaml", factors={"ring.spring_rate": {"scale_range": [1.2, 0.8]}}, design=design))

"""Bad input in study and pump files, one line each: a key repeated inside a flow mapping, a text
where a number belongs (in the file or through --set), an integral float where an integer belongs.

The expected lines and columns are where the test put the keys; the accepted integral floats are
checked against the same study written with the integer (the same design size, the same run ids).
"""
from __future__ import annotations

import pytest
import yaml

from model.params import ParameterError, load_pump, load_yaml
from model.profiles import ProfileError, profile_from_dict
from pipeline.study import StudyError, load_study, parse_overrides


# ------------------------------------------------------------------ duplicate keys in flow mappings

def test_a_key_repeated_in_a_flow_mapping_is_refused_with_both_columns(tmp_path):
    path = tmp_path / "flow.yaml"
    path.write_text("spool: {spring_rate: 4000, preload: 1, spring_rate: 8000}\n")
    # columns (1-based) of the two 'spring_rate' keys on line 1
    first, second = 1 + "spool: {".__len__(), 1 + "spool: {spring_rate: 4000, preload: 1, ".__len__()
    with pytest.raises(yaml.YAMLError, match=rf"duplicate key 'spring_rate' at line 1, columns {first} and {second}"):
        load_yaml(path)


def test_a_flow_mapping_spanning_lines_names_both_lines(tmp_path):
    path = tmp_path / "flow.yaml"
    path.write_text("a: {b: 1,\n    b: 2}\n")
    with pytest.raises(yaml.YAMLError, match=r"duplicate key 'b' at lines 1 and 2"):
        load_yaml(path)


def test_a_flow_mapping_without_repeats_still_loads(tmp_path):
    path = tmp_path / "ok.yaml"
    path.write_text("a: [{b: 1, c: 2}, {b: 3}]\nd: {e: 1}\n")
    assert load_yaml(path) == {"a": [{"b": 1, "c": 2}, {"b": 3}], "d": {"e": 1}}


def test_a_pump_file_with_a_repeated_flow_key_is_a_parameter_error(tmp_path, reference_path):
    text = reference_path.read_text()
    # the shipped file writes one key a line (with its unit): its orifice section as a flow mapping
    lines = text.splitlines()
    start = lines.index("orifice:")
    end = next(i for i in range(start + 1, len(lines)) if not lines[i].startswith("  "))
    flow = "orifice: {" + ", ".join(ln.split("#")[0].strip() for ln in lines[start + 1:end]) + "}"
    assert "discharge_coefficient" in flow
    path = tmp_path / "pump.yaml"
    path.write_text("\n".join(lines[:start] + [flow.replace("}", ", diameter: 0.003}")] + lines[end:]) + "\n")
    with pytest.raises(ParameterError, match=r"duplicate key 'diameter' at line \d+, columns \d+ and \d+"):
        load_pump(path)


def test_a_study_with_a_repeated_flow_key_exits_2_in_one_line(doe):
    profile = "{kind: ramp, start_rpm: 1000, end_rpm: 3000, end_rpm: 2000, duration_s: 10}"
    text = doe.write_study().read_text()
    start = text.index("  profile:")
    end = text.index("\n  output_rate_hz")
    path = doe.write_study("dup.yaml", text=text[:start] + f"  profile: {profile}" + text[end:])
    done = doe.invoke("validate", path, rc=2)
    assert done.output.count("\n") == 1 and done.output.startswith(f"error: {path}: <yaml>: ")
    assert "duplicate key 'end_rpm' at line" in done.output and "columns" in done.output


def test_a_repeated_flow_key_in_set_is_refused():
    with pytest.raises(StudyError, match=r"--set: scenario.profile: .*duplicate key 'kind'"):
        parse_overrides(["scenario.profile={kind: ramp, kind: steps}"])


# ------------------------------------------------------------------ a text where a number belongs

@pytest.mark.parametrize("override, key, got", [
    ("scenario.profile.end_rpm=abc", "scenario.profile.end_rpm", "'abc'"),
    ("scenario.profile.start_rpm=true", "scenario.profile.start_rpm", "True"),
    ("scenario.profile.duration_s=[1]", "scenario.profile.duration_s", "[1]"),
    ("scenario.profile.hold_s=x", "scenario.profile.hold_s", "'x'"),
    ("scenario.profile={kind: steps, times_s: [0, a], speeds_rpm: [1, 2], duration_s: 3}",
     "scenario.profile.times_s[1]", "'a'"),
    ("scenario.profile={kind: steps, times_s: [0, 1], speeds_rpm: [1, 2], duration_s: 3, transition_s: q}",
     "scenario.profile.transition_s", "'q'"),
    ("scenario.profile={kind: steady, speeds_rpm: [1000, fast]}", "scenario.profile.speeds_rpm[1]", "'fast'"),
    ("scenario.profile={kind: steady, speeds_rpm: 3000}", "scenario.profile.speeds_rpm", "3000"),
    ("scenario.profile={kind: table, times_s: [0, 1], speeds_rpm: [1, b]}", "scenario.profile.speeds_rpm[1]", "'b'"),
])
def test_a_text_where_a_number_belongs_is_named_by_its_key(doe, override, key, got):
    """Before, Python's own message leaked: "Unknown format code 'g' for object of type 'str'"."""
    with pytest.raises(StudyError) as err:
        load_study(doe.write_study(), parse_overrides([override]), expand=False)
    assert err.value.key == key
    assert err.value.detail.startswith(f"got {got}; allowed: a ")
    assert "format code" not in str(err.value) and "not supported" not in str(err.value)


def test_a_text_in_the_study_file_exits_2_in_one_line(doe):
    path = doe.write_study(scenario={"profile": {**doe.short_ramp, "end_rpm": "abc"}, "output_rate_hz": 10})
    done = doe.invoke("validate", path, rc=2)
    assert done.output == f"error: {path}: scenario.profile.end_rpm: got 'abc'; allowed: a number [rpm]\n"


def test_a_text_via_set_on_run_exits_2_in_one_line(doe):
    done = doe.invoke("run", doe.write_study(), "--set", "scenario.profile.end_rpm=abc", rc=2)
    assert done.output.count("\n") == 1
    assert "scenario.profile.end_rpm: got 'abc'; allowed: a number [rpm]" in done.output
    assert not (doe.tmp_path / "results").exists()


def test_profile_numbers_are_still_checked_by_value():
    """The type check leaves ranges to the builders (a negative duration keeps its message)."""
    with pytest.raises(ProfileError, match=r"ramp.duration_s: got -1; allowed: > 0 s"):
        profile_from_dict({"kind": "ramp", "start_rpm": 0, "end_rpm": 10, "duration_s": -1})
    assert profile_from_dict({"kind": "ramp", "start_rpm": 0, "end_rpm": 3000.0, "duration_s": 5}).duration_s == 5


def test_a_text_in_a_pump_file_is_one_line(tmp_path, reference_path):
    text = reference_path.read_text().replace("spring_rate: 18279.6", "spring_rate: abc", 1)
    path = tmp_path / "pump.yaml"
    path.write_text(text)
    with pytest.raises(ParameterError, match=r"spool.spring_rate: got 'abc', not a number; allowed: a number"):
        load_pump(path)


# ------------------------------------------------------------------ integral floats are integers

def test_samples_1e3_is_the_design_of_samples_1000(doe):
    factors = {"spool.spring_rate": {"range": [10000.0, 20000.0]}}
    as_float = doe.write_study("f.yaml", design={"name": "latin_hypercube", "samples": 1e3}, factors=factors)
    assert "samples: 1000.0" in as_float.read_text()        # yaml writes it as a float
    as_int = doe.write_study("i.yaml", design={"name": "latin_hypercube", "samples": 1000}, factors=factors)
    a, b = load_study(as_float, expand=False), load_study(as_int, expand=False)
    assert a.size == b.size == 1000
    assert a.design_options == b.design_options and type(a.design_options["samples"]) is int


def test_samples_written_1e3_in_the_file_is_accepted(doe):
    text = doe.write_study(design={"name": "sobol", "samples": 8},
                           factors={"spool.spring_rate": {"range": [1e4, 2e4]}}).read_text()
    path = doe.write_study("e.yaml", text=text.replace("samples: 8", "samples: 8e0"))
    assert load_study(path, expand=False).size == 8


@pytest.mark.parametrize("key, value", [("seed", 1e3), ("jobs", 2.0)])
def test_integral_float_scalars_are_integers(doe, key, value):
    study = load_study(doe.write_study(**{key: value}), expand=False)
    assert getattr(study, key) == int(value) and type(getattr(study, key)) is int


def test_integral_float_solver_option_is_the_same_run(doe):
    a = load_study(doe.write_study("a.yaml", solver_options={"max_events": 1e3}), expand=False)
    b = load_study(doe.write_study("b.yaml", solver_options={"max_events": 1000}), expand=False)
    assert type(a.solver_options["max_events"]) is int
    assert [c.run_id for c in a.run_cases()] == [c.run_id for c in b.run_cases()]


@pytest.mark.parametrize("key, value, allowed", [
    ("seed", 1.5, "an integer >= 0"), ("jobs", 2.5, "an integer >= 1"),
    ("seed", float("inf"), "an integer >= 0"), ("jobs", True, "an integer >= 1"),
])
def test_fractional_integers_are_still_refused(doe, key, value, allowed):
    with pytest.raises(StudyError, match=rf"{key}: got {value!r}; allowed: {allowed}"):
        load_study(doe.write_study(**{key: value}), expand=False)


def test_fractional_samples_are_still_refused(doe):
    path = doe.write_study(design={"name": "latin_hypercube", "samples": 10.5},
                           factors={"spool.spring_rate": {"range": [1e4, 2e4]}})
    with pytest.raises(StudyError, match=r"design.samples: got 10.5; allowed: an integer >= 1"):
        load_study(path, expand=False)

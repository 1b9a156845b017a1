"""Parameter files: the reference set loads; each bad file gives one clear error naming file and key."""
import re

import pytest
import yaml

from model.params import ParameterError, get_value, load_pump, to_dict, pump_from_dict, with_overrides

from pathlib import Path

REFERENCE = Path(__file__).resolve().parents[2] / "configs" / "pumps" / "reference.yaml"


def test_reference_set_loads_with_yaml_1_2_floats(reference_pump):
    """`4.566e8` and `1e9` are strings to PyYAML's YAML 1.1 resolver; they must load as numbers."""
    assert yaml.safe_load("x: 4.566e8")["x"] == "4.566e8"  # the trap the loader avoids
    assert reference_pump.circuit.gallery_coefficients == (-3.04e4, 4.566e8)
    assert reference_pump.oil.bulk_modulus == 1.0e9
    assert reference_pump.geometry.vanes == 7 and isinstance(reference_pump.geometry.vanes, int)
    assert reference_pump.spool.damping == 30.0 and reference_pump.ring.damping == 3700.0


def test_round_trip_and_overrides(reference_pump):
    again = pump_from_dict(to_dict(reference_pump))
    assert again == reference_pump
    before = reference_pump.spool.spring_rate
    stiffer = with_overrides(reference_pump, {"spool.spring_rate": 2 * before})
    assert get_value(stiffer, "spool.spring_rate") == 2 * before
    assert reference_pump.spool.spring_rate == before  # never mutated


def _write(tmp_path, edit):
    data = yaml.safe_load(REFERENCE.read_text())
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    data["circuit"]["gallery_coefficients"] = [-3.04e4, 4.566e8]
    data["circuit"]["ofca_coefficients"] = [0.0, 3.6e7, 8.1e10]
    data["oil"]["bulk_modulus"] = 1.0e9
    edit(data)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _set(section, key, value):
    def edit(d):
        d[section][key] = value
    return edit


def _drop(section, key):
    def edit(d):
        del d[section][key]
    return edit


BAD_CASES = [
    ("unknown key", _set("spool", "sprng_rate", 1.0), "spool.sprng_rate", r"did you mean 'spring_rate'"),
    ("unknown section", lambda d: d.update(rign=d["ring"]), "rign", r"did you mean 'ring'"),
    ("missing value", _drop("ring", "mass"), "ring.mass", r"missing; allowed: a number > 0"),
    ("missing section", lambda d: d.pop("valve"), "valve", r"missing section"),
    ("non-numeric", _set("ring", "spring_rate", "stiff"), "ring.spring_rate", r"'stiff', not a number"),
    ("negative mass", _set("spool", "mass", -0.01), "spool.mass", r"got -0.01; allowed: a number > 0 and <= 100 \[kg\]"),
    ("negative area", _set("ring", "pilot_area", -6e-4), "ring.pilot_area", r"got -0.0006; allowed: a number > 0"),
    ("rotor + e_max >= R", _set("geometry", "max_eccentricity", 0.004), "geometry.max_eccentricity",
     r"rotor_radius \+ max_eccentricity must be < ring_radius"),
    ("hole diameter <= 0", _set("valve", "hole_diameter", 0.0), "valve.hole_diameter", r"got 0; allowed: a number > 0"),
    ("vanes not integer", _set("geometry", "vanes", 6.5), "geometry.vanes", r"an integer >= 2"),
    ("bad flow law", _set("valve", "flow_law", "poiseuile"), "valve.flow_law", r"did you mean 'poiseuille'"),
    ("bad Cd", _set("orifice", "discharge_coefficient", 1.5), "orifice.discharge_coefficient", r"<= 1"),
    ("short polynomial", _set("circuit", "gallery_coefficients", [1.0]), "circuit.gallery_coefficients",
     r"a list of 2 to 4 numbers"),
    ("boolean as number", _set("spool", "mass", True), "spool.mass", r"got True"),
]


@pytest.mark.parametrize("name,edit,key,pattern", BAD_CASES, ids=[c[0] for c in BAD_CASES])
def test_bad_parameter_file_gives_one_clear_error(tmp_path, name, edit, key, pattern):
    path = _write(tmp_path, edit)
    with pytest.raises(ParameterError) as info:
        load_pump(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: {key}:"), msg     # names the file and the key
    assert re.search(pattern, msg), msg                # and the value / allowed range
    assert "\n" not in msg                             # one line


def test_malformed_yaml_and_missing_file(tmp_path):
    bad = tmp_path / "broken.yaml"
    bad.write_text("geometry: {ring_radius: 0.028\n")
    with pytest.raises(ParameterError, match=r"broken.yaml: <yaml>: malformed YAML"):
        load_pump(bad)
    with pytest.raises(ParameterError, match=r"nothere.yaml: <file>: cannot read"):
        load_pump(tmp_path / "nothere.yaml")


def test_yaml_is_loaded_safely(tmp_path):
    evil = tmp_path / "evil.yaml"
    evil.write_text("name: !!python/object/apply:os.system ['echo pwned']\n")
    with pytest.raises(ParameterError, match="malformed YAML"):
        load_pump(evil)


def test_override_validates(reference_pump):
    with pytest.raises(ParameterError, match=r"spool.mass: got -1"):
        with_overrides(reference_pump, {"spool.mass": -1.0})
    with pytest.raises(ParameterError, match=r"did you mean 'spool.spring_rate'"):
        with_overrides(reference_pump, {"spool.spring_rat": 1.0})


def test_a_polynomial_the_kernels_cannot_evaluate_is_refused_when_loaded(reference_pump, tmp_path, doe):
    """Five gallery coefficients passed validation and then failed in every worker ("kernels carry
    polynomials up to degree 3"); now the pump file is refused, naming the key, and validate exits 2."""
    from model.constants import constants

    data = to_dict(reference_pump)
    data["circuit"]["gallery_coefficients"] = [-3.04e4, 4.566e8, 0.0, 0.0, 1.0]
    with pytest.raises(ParameterError, match=r"circuit.gallery_coefficients: .*2 to 4 numbers"):
        pump_from_dict(data)
    data["circuit"]["gallery_coefficients"] = [-3.04e4, 4.566e8, 0.0, 1.0]     # degree 3: the kernels take it
    cubic = pump_from_dict(data)
    assert constants(cubic, 64).g3 == 1.0
    pump_file = tmp_path / "five.yaml"
    text = doe.pump_file.read_text().replace("gallery_coefficients: [-3.04e4, 4.566e8]",
                                             "gallery_coefficients: [-3.04e4, 4.566e8, 0, 0, 1]")
    assert "0, 0, 1]" in text
    pump_file.write_text(text)
    done = doe.cli("validate", doe.write_study(pump=str(pump_file)), rc=2)
    assert "gallery_coefficients" in done.stderr

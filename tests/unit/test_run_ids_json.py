"""Run ids of tricky values are those the code before the standard JSON encoder gave.

The oracle is the old implementation's output: the expected ids below were computed on commit
8f9cf5a (``run_id_for`` and ``resolve_cases`` with the hand-written ``_numbers_json`` / ``_RunIds``
encoder) before run ids went through ``json.dumps`` alone.  A finished run is found again by its id,
so any id that changes here would make every resumed study of such values run again.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from model.params import load_pump
from pipeline.designs import Case, resolve_cases, run_id_for

PUMPS = Path(__file__).resolve().parents[2] / "configs" / "pumps"

CONTEXT = {"scenario": {"profile": {"kind": "ramp", "start_rpm": 0, "end_rpm": 3000, "duration_s": 50},
                        "output_rate_hz": 10.0}, "solver": "reference", "solver_options": {}, "measured_sha256": None}

# inputs of run_id_for: every kind of value a run's inputs may hold
INPUTS = {
    "tiny": {"pump": {"a": 1e-300}, **CONTEXT},
    "subnormal": {"pump": {"a": 5e-324}, **CONTEXT},
    "huge": {"pump": {"a": 1e22, "b": 1e16, "c": 1.7976931348623157e308}, **CONTEXT},
    "negative_zero": {"pump": {"a": -0.0}, **CONTEXT},
    "zero": {"pump": {"a": 0.0}, **CONTEXT},
    "sum": {"pump": {"a": 0.1 + 0.2}, **CONTEXT},
    "int": {"pump": {"a": 3000, "b": 7}, **CONTEXT},
    "float": {"pump": {"a": 3000.0, "b": 7.0}, **CONTEXT},
    "big_int": {"pump": {"a": 2 ** 53 + 1}, **CONTEXT},
    "numpy": {"pump": {"a": np.float64(0.1), "b": np.int64(3), "c": np.array([1.5, 2])}, **CONTEXT},
    "bools": {"pump": {"on": True, "off": False, "none": None}, **CONTEXT},
    "nested": {"pump": {"s": {"t": {"u": [1, 2.5, [3, {"v": -0.0}]], "w": (1, 2)}}}, **CONTEXT},
    "unicode": {"pump": {"ölé": 1.0, "名前": "値", "é": 'a "quoted" \\ é\n'}, **CONTEXT},
    "key_order": {"solver": "fast", "pump": {"b": 1.0, "a": 2.0, "B": 3.0, "_": 4.0, "a b": 5.0}, "scenario": {}},
    "empty": {},
    "lists": {"pump": {"coefficients": [-3.04e4, 4.566e8], "empty": [], "mixed": [1, "x", None, True]}},
}

EXPECTED = {
    'big_int': '971e0459c0b4a18b',
    'bools': '49394425a53cf08f',
    'empty': '075b056c4199140e',
    'float': '29eba5d863ed1190',
    'huge': '009088c74d265df6',
    'int': '29eba5d863ed1190',
    'key_order': 'fc37c7e8c970f68c',
    'lists': '62cfc4a83ddf80d7',
    'negative_zero': '25318e95b27bb7ca',
    'nested': '247cc1ebd870f3fe',
    'numpy': '856d5b0f0bcea216',
    'subnormal': '4254c22115142ffa',
    'sum': '907137c0fc692160',
    'tiny': '6314ba74e80e03bc',
    'unicode': 'e559d2977be5cc67',
    'zero': 'c861e840a415bd2f',
}

# cases resolved on a pump file: overrides of every kind, and a context with the same tricky values
TRICKY_CONTEXT = {"scenario": {"profile": {"kind": "steps", "speeds_rpm": [1000, 2000.5, 1e-300],
                                           "ölé": True, "nested": {"z": -0.0, "a": None}},
                               "output_rate_hz": 10},
                  "solver": "fast", "solver_options": {"rtol": 1e-8, "max_step_s": 5e-324, "dense": False},
                  "measured_sha256": None}
OVERRIDES = [
    {},
    {"spool.spring_rate": 4000},
    {"spool.spring_rate": 4000.0},
    {"spool.spring_rate": 0.1 + 0.2},
    {"spool.spring_rate": 1e22},                      # rejected: an invalid case (the general path)
    {"spool.spring_rate": np.float64(18279.6), "orifice.diameter": np.float64(1.2e-3)},
    {"ring.precompression": 1e-300, "spool.overlap": -0.0},
    {"circuit.control_flow_to_engine": False},
    {"circuit.gallery_coefficients": [-3.04e4, 4.566e8 + 1]},
    {"valve.flow_law": "poiseuille"},
    {"geometry.vanes": 9},
    {"leakage.slip_coefficient": 5e-324},
    {"leakage.slip_coefficient": 1e-9, "relief.cracking_pressure": 5e5},
    {"geometry.rotor_radius": 0.0245, "geometry.max_eccentricity": 0.0045},   # rejected: an invalid case
]
CONTEXTS = {"plain": CONTEXT, "tricky": TRICKY_CONTEXT}
PUMP_FILES = ("reference.yaml", "reference_gallery.yaml", "reference_temperature.yaml")

EXPECTED_CASES = {
    'reference.yaml plain': [
        'd78cfc59c85ec1de', 'd7f298da4b696ef3', 'd7f298da4b696ef3', '220d5aa0d8aca9a7', '6baba2063b311679',
        '02852d63ef896875', 'f0b961bad0d87ea2', '7130a46cc1b880f4', 'c95e371656df4581', '9c3523def5461597',
        '4064a0659303164f', '04baebcf0e26b6cc', '2d3c350a66c47fb1', 'fc7afe80876dfbd6',
    ],
    'reference.yaml tricky': [
        '7feeb38696d93424', '1af710762fd48a9f', '1af710762fd48a9f', 'ad8f90b7fdc19289', '3225d700ee5adbf3',
        'f6bff452db856c87', '160dd2b93d6333c4', '231f9f27879fd48f', 'f980f59a7b1813ba', 'eea9a8746c3e5b3d',
        '4e92c9851153893d', '841eb96a7cd10225', 'b7bb64053d6fac70', 'f13cc4964ea153f5',
    ],
    'reference_gallery.yaml plain': [
        'e669edc30b49293a', '2165eb65a5178b11', '2165eb65a5178b11', '3cda5e958f5c4575', 'fbbf19c8ec37eecb',
        'd10b9c5bde183626', '1b0ae27996333308', '169d8094b1b03b41', '9a319fb1e6e156e2', 'bf52018ad1257e46',
        'ab181767c0ab447f', '0ecc033796474962', 'a332212b29b63010', 'c2e527505786b114',
    ],
    'reference_gallery.yaml tricky': [
        'b9304a8bb0c2226c', 'acb572d5297a7c28', 'acb572d5297a7c28', '6c96ae861527d126', 'd25867e648471cfa',
        'd7ed1354c2f6554c', '9d3ff57efdb79081', '968e4db1f0dedc6e', '89b5b8032ad67d1e', 'e9226ad5ab10aeed',
        '4a3429da31d77c5e', '89dc9faf4354c133', 'b1a7e44c66600154', 'dc798901666cac8c',
    ],
    'reference_temperature.yaml plain': [
        '2895d879887a3d1b', 'e5cbdb224d3d5e1f', 'e5cbdb224d3d5e1f', '487628a3298431e4', 'c4c955eb53b1292f',
        'e26d91a9b011d1e2', 'fa42c21e870506d7', '94304e58251308af', '5730c9509df4613c', 'd945cc85c2fefdb5',
        'a2a10b6a2468ffaf', 'c1ab1b70b8da1102', '825e598096d23ef1', '8d5ca325b432abe8',
    ],
    'reference_temperature.yaml tricky': [
        '24c055e3ccca30b5', '179627f14cbede31', '179627f14cbede31', 'd87826286fdaf8e0', '7836aac0a0f83fee',
        '71af7c03a97881c6', '4f3037d9de76b0c2', '5d8319c71c64bbb4', 'c26379a0b0cda675', 'b7395285d887684d',
        '9057e88b914d4cd4', '9b4a83c9dbdb9074', '134723737fa9fcf6', '0acca585ff495221',
    ],
}


@pytest.mark.parametrize("name", sorted(INPUTS))
def test_run_id_for_is_the_old_codes(name):
    assert run_id_for(INPUTS[name]) == EXPECTED[name]


@pytest.mark.parametrize("pump_file", PUMP_FILES)
@pytest.mark.parametrize("context", sorted(CONTEXTS))
def test_resolved_cases_have_the_old_codes_ids(pump_file, context):
    pump = load_pump(PUMPS / pump_file)
    cases = [Case(i, f"case {i}", values) for i, values in enumerate(OVERRIDES)]
    resolved = resolve_cases(cases, pump, CONTEXTS[context])
    assert [i for i, rc in enumerate(resolved) if rc.invalid] == [4, len(OVERRIDES) - 1]   # above the spring rate's bound
    assert [rc.run_id for rc in resolved] == EXPECTED_CASES[f"{pump_file} {context}"]


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -float("inf")])
def test_a_value_json_cannot_write_is_refused(value):
    with pytest.raises(ValueError):
        run_id_for({"pump": {"a": value}})

"""The compiled static equilibria (model.fast.equilibria, used by model.steady.equilibria) against
the plain-Python nested root finds with scipy's brentq (model.steady.equilibrium): equal to the bit.

The compiled path is a port of scipy's brentq on the compiled kernels, so the two agree exactly
only while (a) the port follows scipy step for step and (b) every compiled kernel returns the
Python kernel's float.  (b) is checked on its own below: numba evaluates ``x ** 2`` and ``x ** 3``
as products where CPython calls ``pow`` (which can differ in the last bit), which is why the
kernels write their squares and cubes as products, the floats numba always computed: the fast
solver's results did not change with that.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from model import fast, kernels, steady
from model.compiled import equilibria as compiled_equilibria
from model.params import load_pump, with_overrides
from model.system import PumpSystem

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
PUMPS = sorted(p.name for p in (CONFIGS / "pumps").glob("*.yaml"))

# designs around the reference that move cracking, onset and the laws each kernel branch takes
DESIGNS = {
    "reference": {},
    "poiseuille": {"valve.flow_law": "poiseuille"},
    "orifice_law": {"valve.flow_law": "orifice"},
    "wuest": {"orifice.cd_model": "wuest"},
    "stiff_spool": {"spool.spring_rate": 30000.0, "spool.precompression": 0.0015},
    "soft_ring": {"ring.spring_rate": 2000.0, "ring.precompression": 0.003},
    "small_jet": {"orifice.diameter": 0.0012},
    "overlap": {"spool.overlap": 0.0005},
    "leak_relief": {"leakage.slip_coefficient": 1.0e-7, "relief.cracking_pressure": 2.5e5},
    "engine_only": {"circuit.control_flow_to_engine": False},
}
SPEEDS = np.concatenate([[0.0, 1.0], np.linspace(300.0, 6000.0, 24),
                         np.random.default_rng(7).uniform(200.0, 6000.0, 12)])


def _python(system, speeds):
    return np.array([steady.equilibrium(system, float(n)) for n in speeds])


@pytest.mark.parametrize("pump_file", PUMPS)
def test_shipped_pumps_bit_identical(pump_file):
    system = PumpSystem(load_pump(CONFIGS / "pumps" / pump_file))
    x_s, x_r = steady.equilibria(system, SPEEDS)
    ref = _python(system, SPEEDS)
    np.testing.assert_array_equal(x_s, ref[:, 0])
    np.testing.assert_array_equal(x_r, ref[:, 1])
    # the speeds cover every regime: spool and ring on their stops, spool regulating, both regulating
    assert (x_s == 0.0).any() and (x_s > 0.0).any()
    assert (x_r == 0.0).any() and (x_r > 0.0).any()


@pytest.mark.parametrize("design", DESIGNS)
def test_designs_bit_identical(reference_pump, design):
    system = PumpSystem(with_overrides(reference_pump, DESIGNS[design]))
    x_s, x_r = steady.equilibria(system, SPEEDS)
    ref = _python(system, SPEEDS)
    np.testing.assert_array_equal(x_s, ref[:, 0])
    np.testing.assert_array_equal(x_r, ref[:, 1])


@pytest.mark.slow
@pytest.mark.parametrize("design", ["reference", "poiseuille", "orifice_law", "wuest", "leak_relief"])
def test_compiled_kernels_return_the_python_floats(reference_pump, design):
    """The premise of the bit identity: static forces, compiled and plain, agree exactly everywhere."""
    system = PumpSystem(with_overrides(reference_pump, DESIGNS[design]))
    kc, table = system.float_constants, np.asarray(system.table, dtype=float)
    rng = np.random.default_rng(3)
    for n, x_s, x_r in zip(rng.uniform(0, 6000, 400), rng.uniform(0, system.upper[0], 400),
                           rng.uniform(0, system.upper[1], 400)):
        assert (fast._k_static_forces(n, x_s, x_r, table, kc)
                == kernels.static_forces(n, x_s, x_r, system.table, system.constants))


def test_equilibrium_is_a_root(reference_system):
    """Independently of scipy: where a body is free its net static force is ~0, where held it
    pushes into the stop."""
    x_s, x_r = steady.equilibria(reference_system, SPEEDS)
    for n, xs, xr in zip(SPEEDS, x_s, x_r):
        f_s, f_r = reference_system.static_forces(n, xs, xr)
        if 0.0 < xs < reference_system.upper[0]:
            assert abs(f_s) < 1e-6
        else:
            assert f_s <= 0.0 or xs == reference_system.upper[0]
        if 0.0 < xr < reference_system.upper[1]:
            assert abs(f_r) < 1e-6
        else:
            assert f_r <= 0.0 or xr == reference_system.upper[1]


def test_unfound_speeds_take_the_python_path(reference_system, monkeypatch):
    """A speed the compiled path leaves (a NaN force, no convergence) is solved, or refused, by
    the Python root finds, as before the compiled path existed."""
    def none_found(system, speeds, xtol, rtol, maxiter):
        speeds = np.atleast_1d(speeds)
        return np.full(len(speeds), -1.0), np.full(len(speeds), -1.0), np.zeros(len(speeds), dtype=bool)

    monkeypatch.setattr(compiled_equilibria, "equilibria", none_found)
    x_s, x_r = steady.equilibria(reference_system, SPEEDS[:6])
    ref = _python(reference_system, SPEEDS[:6])
    np.testing.assert_array_equal(np.column_stack([x_s, x_r]), ref)


def test_nan_force_is_flagged_not_returned(reference_system, monkeypatch):
    """A NaN force inside the compiled root find is flagged (not found), never returned as a root."""
    x_s, x_r, found = fast.equilibria(reference_system, np.array([np.nan, 3000.0]), steady._XTOL,
                                      steady._RTOL, steady._MAXITER)
    assert not found[0] and found[1]
    with pytest.raises(ValueError):   # the Python path refuses the NaN force, as scipy's brentq does
        steady.equilibrium(reference_system, float("nan"))


LAYOUTS = {   # 4 states; P2 the fifth; P_g the fifth; both (P_g the sixth)
    "four": ("reference.yaml", {}),
    "chamber": ("reference_chamber.yaml", {}),
    "gallery": ("reference_gallery.yaml", {}),
    "chamber_gallery": ("reference_chamber.yaml", {"gallery.volume": 2.0e-4}),
}


@pytest.mark.parametrize("layout", LAYOUTS)
def test_compiled_jacobian_bit_identical(layout):
    """The stability analysis' Jacobian (compiled kernels) is the plain-Python one to the bit, in
    every state layout, at equilibria and at arbitrary moving states."""
    from model import stability

    name, overrides = LAYOUTS[layout]
    system = PumpSystem(with_overrides(load_pump(CONFIGS / "pumps" / name), overrides))
    speeds = np.array([800.0, 1500.0, 2500.0, 4000.0])
    states = list(steady.equilibrium_states(system, speeds))
    rng = np.random.default_rng(11)
    for y in list(states):
        moved = y * (1.0 + 0.01 * rng.standard_normal(len(y)))
        moved[1], moved[3] = 1e-3 * rng.standard_normal(2)
        states.append(moved)
    assert len(states[0]) == system.n_states
    for n, y in zip(np.tile(speeds, 2), states):
        plain = stability.jacobian(system, n, y)
        fast_ = stability.jacobian(system, n, y, compiled=True)
        np.testing.assert_array_equal(fast_, plain)
        assert np.isfinite(plain).all() and np.abs(plain).max() > 0.0


def test_compiled_jacobian_refuses_a_wrong_state_length(reference_system):
    with pytest.raises(ValueError, match="4 states"):
        fast.jacobian(reference_system, 1000.0, np.zeros(5), np.ones(5))

"""Linearised stability (docs/model.md, "Known behaviour of the reference set"): reference damping stable, eq 2.14 damping not.

On the set those facts are stated for (conftest's ``pinned_pump``, the reference set of model 1.1.0
with the default window law): the calibrated shipped set's eq-2.14 cycle is slower (~90 Hz).
"""
import numpy as np
import pytest

from model.params import with_overrides
from model.stability import eigenvalues, is_stable
from model.system import PumpSystem


@pytest.mark.parametrize("speed", [2000.0, 3000.0, 4000.0])
def test_reference_set_is_stable_and_stiff(pinned_system, speed):
    lam = eigenvalues(pinned_system, speed)
    assert len(lam) == 4 and np.all(lam.real < 0)
    assert lam.real.min() < -5e3                     # stiff: ~ -2e4 1/s (docs/model.md)


@pytest.mark.parametrize("speed", [2500.0, 4000.0])
def test_thesis_damping_is_unstable_at_a_couple_hundred_hertz(pinned_pump, speed):
    system = PumpSystem(with_overrides(pinned_pump, {"spool.damping": None, "ring.damping": None}))
    lam = eigenvalues(system, speed)
    growing = lam[lam.real > 0]
    assert len(growing) == 2
    freq_hz = abs(growing[0].imag) / (2 * np.pi)
    assert 100 < freq_hz < 300                        # a limit cycle of a few hundred Hz


def test_below_cracking_both_parts_rest_on_stops(pinned_system, reference_system):
    assert len(eigenvalues(pinned_system, 1200.0)) == 0 and is_stable(pinned_system, 1200.0)
    below = 0.9 * independent_crack(reference_system.pump)      # the shipped set cracks lower
    assert len(eigenvalues(reference_system, below)) == 0 and is_stable(reference_system, below)


def independent_crack(pump):
    """Speed [rpm] where P_g = c0 + c1 Q_pump(e_max) reaches the preload k_s x_s0 / A_s (linear gallery law)."""
    c0, c1 = pump.circuit.gallery_coefficients[:2]
    q = (pump.spool.spring_rate * pump.spool.precompression / pump.spool.area - c0) / c1
    return 60.0 * q / (float(PumpSystem(pump).displacement(pump.geometry.max_eccentricity)) * pump.geometry.speed_ratio)

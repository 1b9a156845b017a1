"""Linearised stability (spec §5) agrees with spec §3: reference damping stable, eq 2.14 damping not."""
import numpy as np
import pytest

from model.params import with_overrides
from model.stability import eigenvalues, is_stable
from model.system import PumpSystem


@pytest.mark.parametrize("speed", [2000.0, 3000.0, 4000.0])
def test_reference_set_is_stable_and_stiff(reference_system, speed):
    lam = eigenvalues(reference_system, speed)
    assert len(lam) == 4 and np.all(lam.real < 0)
    assert lam.real.min() < -5e3                     # stiff: spec §3 quotes ~ -2e4 1/s


@pytest.mark.parametrize("speed", [2500.0, 4000.0])
def test_thesis_damping_is_unstable_at_a_couple_hundred_hertz(reference_pump, speed):
    system = PumpSystem(with_overrides(reference_pump, {"spool.damping": None, "ring.damping": None}))
    lam = eigenvalues(system, speed)
    growing = lam[lam.real > 0]
    assert len(growing) == 2
    freq_hz = abs(growing[0].imag) / (2 * np.pi)
    assert 100 < freq_hz < 300                        # spec §3: a 200-250 Hz limit cycle


def test_below_cracking_both_parts_rest_on_stops(reference_system):
    assert len(eigenvalues(reference_system, 1200.0)) == 0 and is_stable(reference_system, 1200.0)

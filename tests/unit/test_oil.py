"""Oil properties from temperature (docs/model.md, "Equations": Walther / ASTM D341 and linear rho(T))."""
import math

import pytest

from model.params import ParameterError, load_pump, with_overrides


@pytest.fixture(scope="module")
def walther_pump(reference_path):
    return load_pump(reference_path.parent / "reference_walther.yaml")


def test_110c_reproduces_the_reference_oil(walther_pump, reference_pump):
    """The reference set's 7.95 cSt / 797.5 kg/m3 are 5W-30 at 110 C (its description)."""
    assert walther_pump.oil.viscosity_m2s == pytest.approx(reference_pump.oil.kinematic_viscosity, rel=2e-3)
    assert walther_pump.oil.density_kgm3 == pytest.approx(reference_pump.oil.density, rel=1e-4)


def test_walther_equation_inverts(walther_pump):
    for t_c in (-20.0, 20.0, 80.0, 140.0):
        oil = with_overrides(walther_pump, {"oil.temperature_c": t_c}).oil
        nu_cst = oil.viscosity_m2s * 1e6
        lhs = math.log10(math.log10(nu_cst + 0.7))
        assert lhs == pytest.approx(7.9999 - 3.1077 * math.log10(t_c + 273.15), abs=1e-12)


def test_cold_oil_is_far_more_viscous_and_denser(walther_pump):
    cold = with_overrides(walther_pump, {"oil.temperature_c": 0.0}).oil
    hot = walther_pump.oil
    assert cold.viscosity_m2s > 50 * hot.viscosity_m2s
    assert cold.density_kgm3 == pytest.approx(850.0 * (1 + 6.5e-4 * 15), rel=1e-12)


def test_viscosity_and_temperature_together_is_an_error(reference_pump):
    with pytest.raises(ParameterError, match=r"oil.kinematic_viscosity: .* together with oil.temperature_c"):
        with_overrides(reference_pump, {"oil.temperature_c": 20.0})


def test_density_next_to_a_temperature_is_refused(reference_pump, walther_pump):
    """With temperature_c set, a bare ``density`` was used uncorrected (797.5 kg/m3 at 20 C, say);
    now it is refused, and the 15 C density is corrected by rho_15 (1 - 6.5e-4 (T - 15)) (docs/model.md)."""
    with pytest.raises(ParameterError, match=r"oil.density: got 797.5 together with oil.temperature_c; "
                                             r"allowed: oil.density_15c"):
        with_overrides(reference_pump, {"oil.temperature_c": 20.0, "oil.kinematic_viscosity": None})
    with pytest.raises(ParameterError, match=r"oil.density_15c: missing"):
        with_overrides(walther_pump, {"oil.density_15c": None})
    warm = with_overrides(walther_pump, {"oil.temperature_c": 20.0}).oil
    assert warm.density_kgm3 == pytest.approx(850.0 * (1 - 6.5e-4 * 5.0), rel=1e-12)


def test_the_walther_pump_is_the_reference_pump_but_for_its_oil(walther_pump, reference_pump):
    """reference_walther.yaml differs from reference.yaml only in how it gives the oil."""
    import dataclasses

    for section in ("geometry", "circuit", "spool", "valve", "orifice", "ring", "per_unit"):
        assert getattr(walther_pump, section) == getattr(reference_pump, section), section
    assert dataclasses.replace(walther_pump, oil=reference_pump.oil, name=reference_pump.name,
                               description=reference_pump.description) == reference_pump

"""A pump flattened into the kernels' constants: :class:`model.kernels.Constants` from a :class:`Pump`.

Apart from :mod:`model.kernels` (the equations, which know no pump) so that the equations sit at
the bottom of the model's layers and import nothing of it; the reference solver and the compiled
one take the same constants (:attr:`model.system.PumpSystem.constants`).
"""
from __future__ import annotations

import math

from .geometry import displacement_table
from .kernels import FLOOR_BAND_PA, FLOW_LAW_CODES, Constants, circuit_factors
from .params import MAX_COEFFICIENTS, Pump

__all__ = ["constants", "MAX_POLY"]

MAX_POLY = MAX_COEFFICIENTS  # c0..c3 carried; the pump's checks refuse longer polynomials


def constants(pump: Pump, table_points: int, temperature_varies: bool = False) -> Constants:
    """Flatten a pump into kernel constants (SI).

    ``temperature_varies``: the oil temperature follows the profile, and the callers evaluate
    the kernels with :func:`at_temperature` of the temperature at each instant (the pump's oil must
    then be given by temperature).
    """
    g = list(pump.circuit.gallery_coefficients) + [0.0] * MAX_POLY
    o = list(pump.circuit.ofca_coefficients) + [0.0] * MAX_POLY
    oil, t_ref = pump.oil, pump.circuit.reference_temperature_c
    rho, mu, nu = oil.density_kgm3, oil.dynamic_viscosity, oil.viscosity_m2s
    gr, orr = g[:], o[:]
    mu_ref = rho_ref = 0.0
    if t_ref is not None:   # the laws as given hold at t_ref: scaled to the oil's temperature
        rho_ref = oil.density_at(t_ref)
        mu_ref = oil.viscosity_at(t_ref) * rho_ref
        f_mu, f_rho = circuit_factors(mu, rho, mu_ref, rho_ref)
        g[1], g[2], g[3] = gr[1] * f_mu, gr[2] * f_rho, gr[3] * f_rho
        o[1], o[2], o[3] = orr[1] * f_mu, orr[2] * f_rho, orr[3] * f_rho
    if temperature_varies and not oil.follows_temperature:
        raise ValueError("a varying oil temperature needs an oil given by temperature (oil.temperature_c, "
                         "oil.density_15c)")
    geo = pump.geometry
    d_rad = _max_displacement(pump, table_points) / (2.0 * math.pi)
    relief_p = pump.relief.cracking_pressure
    spool_mu = (math.pi * pump.spool.diameter * pump.spool.contact_length / pump.spool.clearance
                if pump.spool.damping is None else 0.0)
    ring_mu = pump.ring.contact_area / pump.ring.clearance if pump.ring.damping is None else 0.0
    return Constants(
        e_max=geo.max_eccentricity, speed_ratio=geo.speed_ratio,
        de_table=geo.max_eccentricity / (table_points - 1),
        g0=g[0], g1=g[1], g2=g[2], g3=g[3], o0=o[0], o1=o[1], o2=o[2], o3=o[3],
        subtract_control=1.0 if pump.circuit.control_flow_to_engine else 0.0,
        rho=rho, mu=mu, nu=nu,
        area_s=pump.spool.area, k_s=pump.spool.spring_rate, x_s0=pump.spool.precompression,
        overlap=pump.spool.overlap, b_s=pump.spool_damping, m_s=pump.spool.mass,
        r_h=0.5 * pump.valve.hole_diameter, wall=pump.valve.wall_thickness,
        law=FLOW_LAW_CODES[pump.valve.flow_law], cd_valve=pump.valve.discharge_coefficient,
        area_o=pump.orifice.area, d_o=pump.orifice.diameter, cd_o=pump.orifice.discharge_coefficient,
        wuest=1.0 if pump.orifice.cd_model == "wuest" else 0.0, wuest_delta=pump.orifice.wuest_delta,
        a1=pump.ring.pilot_area, a2=pump.ring.spring_area, k_r=pump.ring.spring_rate,
        x_r0=pump.ring.precompression, b_r=pump.ring_damping, m_r=pump.ring.mass,
        x_s_max=pump.spool_stroke,
        leak=pump.leakage.slip_coefficient * d_rad,
        relief_on=0.0 if relief_p is None else 1.0, relief_p=0.0 if relief_p is None else relief_p,
        relief_g=pump.relief.flow_gain,
        temp_c=math.nan if oil.temperature_c is None else oil.temperature_c,
        oil_varies=1.0 if temperature_varies else 0.0,
        walther_a=oil.walther_a, walther_b=oil.walther_b,
        rho_15=math.nan if oil.density_15c is None else oil.density_15c,
        circuit_follows=0.0 if t_ref is None else 1.0, mu_ref=mu_ref, rho_ref=rho_ref,
        gr1=gr[1], gr2=gr[2], gr3=gr[3], or1=orr[1], or2=orr[2], or3=orr[3], bs_mu=spool_mu, br_mu=ring_mu,
        chamber=1.0 if pump.chamber.compressible else 0.0,
        v0=pump.chamber.volume if pump.chamber.compressible else 0.0, beta=pump.chamber_bulk_modulus,
        gallery=0.0 if pump.gallery.volume is None else 1.0,
        v_g=0.0 if pump.gallery.volume is None else pump.gallery.volume, beta_g=pump.gallery_bulk_modulus,
        floor_band=FLOOR_BAND_PA)


def _max_displacement(pump: Pump, table_points: int) -> float:
    """D(e_max) [m3/rev] of the pump's displacement table (0 without leakage: no table is built)."""
    if pump.leakage.slip_coefficient == 0.0:
        return 0.0
    return float(displacement_table(pump.geometry).displacement_m3[-1])

"""Spool valve, opening hole, window flow laws, restrictor and the pressure split (eqs 2.6-2.14).

All functions are vectorised over their array arguments and SI throughout.
"""
from __future__ import annotations

import numpy as np

from .params import Pump

__all__ = ["spool_force", "valve_opening", "segment_area", "segment_chord", "valve_conductance",
           "wuest_discharge_coefficient", "restrictor_discharge_coefficient", "restrictor_flow",
           "poiseuille_split", "pressure_split", "window_velocity", "FLOW_LAWS"]

VON_MISES_CD = 0.611  # sharp-edged orifice, Re > ~100 (thesis §2.2, Fig 2.11)


def spool_force(gallery_pressure_pa, spool_position_m, spool_velocity_ms, pump: Pump):
    """Net force on the spool [N] (eq 2.6 with the spec's preload).

    F = P_g A_s - k_s (x_s0 + x_s) - b_s v_s.
    """
    s = pump.spool
    return (np.asarray(gallery_pressure_pa) * s.area - s.spring_rate * (s.precompression + np.asarray(spool_position_m))
            - pump.spool_damping * np.asarray(spool_velocity_ms))


def valve_opening(spool_position_m, overlap_m, hole_diameter_m):
    """Uncovered height of the hole h = clip(x_s - overlap, 0, d_h) [m] (docs/model.md, "Equations")."""
    return np.clip(np.asarray(spool_position_m, dtype=float) - overlap_m, 0.0, hole_diameter_m)


def segment_area(opening_m, hole_radius_m):
    """Circular segment uncovered by the spool, A = r^2/2 (alpha - sin alpha) [m2] (eqs 2.7-2.8).

    alpha = 2 acos((r - h) / r); A = 0 at h = 0 and pi r^2 at h = 2 r.
    """
    h = np.clip(np.asarray(opening_m, dtype=float), 0.0, 2.0 * hole_radius_m)
    alpha = 2.0 * np.arccos(np.clip((hole_radius_m - h) / hole_radius_m, -1.0, 1.0))
    return 0.5 * hole_radius_m ** 2 * (alpha - np.sin(alpha))


def segment_chord(opening_m, hole_radius_m):
    """Width b of the uncovered segment [m]: its chord, and d_h once h > r_h (eq 2.10's b)."""
    h = np.clip(np.asarray(opening_m, dtype=float), 0.0, hole_radius_m)
    return 2.0 * np.sqrt(h * (2.0 * hole_radius_m - h))


def valve_conductance(opening_m, pump: Pump):
    """Laminar window conductance K = b h_eq^3 / (12 mu l) [m3/(s Pa)] (eq 2.10), h_eq = A / b."""
    r_h = 0.5 * pump.valve.hole_diameter
    area = segment_area(opening_m, r_h)
    chord = segment_chord(opening_m, r_h)
    h_eq = np.divide(area, chord, out=np.zeros_like(area), where=chord > 0.0)
    return chord * h_eq ** 3 / (12.0 * pump.oil.dynamic_viscosity * pump.valve.wall_thickness)


def wuest_discharge_coefficient(reynolds, delta: float = 0.2, cap: float = VON_MISES_CD):
    """C_d(Re) = min(cap, delta sqrt(Re)) (Wuest's laminar rise, capped at von Mises' 0.611).

    Continuous at Re* = (cap / delta)^2 by construction (Fig 2.11).
    """
    return np.minimum(cap, delta * np.sqrt(np.maximum(np.asarray(reynolds, dtype=float), 0.0)))


def restrictor_flow(orifice_dp_pa, discharge_coefficient, pump: Pump):
    """Q = C_d A_o sqrt(2 dP / rho) [m3/s] (eq 2.11 in its standard form; docs/model.md, "Equations")."""
    return discharge_coefficient * pump.orifice.area * np.sqrt(
        2.0 * np.maximum(np.asarray(orifice_dp_pa), 0.0) / pump.oil.density_kgm3)


def poiseuille_split(outlet_pressure_pa, conductance, orifice_c):
    """Closed-form series split of P1 over restrictor and laminar window (eqs 2.12-2.13).

    With s = sqrt(dP_orifice): K s^2 + c s - K P1 = 0, c = C_d A_o sqrt(2 / rho); the stable root
    s = 2 K P1 / (c + sqrt(c^2 + 4 K^2 P1)). Returns (Q, dP_orifice).
    """
    p1 = np.maximum(np.asarray(outlet_pressure_pa, dtype=float), 0.0)
    k = np.asarray(conductance, dtype=float)
    s = 2.0 * k * p1 / (orifice_c + np.sqrt(orifice_c ** 2 + 4.0 * k ** 2 * p1))
    return orifice_c * s, s * s


def _quadratic_split(p1, conductance, a_total):
    """Q from a_total Q^2 + Q / K = P1 (orifice and combined laws); stable root."""
    k = conductance
    return 2.0 * k * p1 / (1.0 + np.sqrt(1.0 + 4.0 * a_total * k ** 2 * p1))


def _split_constant_cd(law: str, p1, opening_m, cd_orifice, pump: Pump):
    rho = pump.oil.density_kgm3
    a_o = 0.5 * rho / (cd_orifice * pump.orifice.area) ** 2          # dP_o = a_o Q^2
    if law == "poiseuille":
        c = 1.0 / np.sqrt(a_o)
        return poiseuille_split(p1, valve_conductance(opening_m, pump), c)
    area_v = segment_area(opening_m, 0.5 * pump.valve.hole_diameter)
    with np.errstate(divide="ignore"):
        a_v = np.where(area_v > 0.0, 0.5 * rho / np.maximum(pump.valve.discharge_coefficient * area_v, 1e-300) ** 2,
                       np.inf)
    if law == "orifice":
        q = np.where(np.isfinite(a_v), np.sqrt(p1 / (a_v + a_o)), 0.0)
    else:  # combined: dP_v = Q / K + a_v Q^2
        k = valve_conductance(opening_m, pump)
        q = np.where(np.isfinite(a_v), _quadratic_split(p1, k, np.where(np.isfinite(a_v), a_v, 0.0) + a_o), 0.0)
    return q, a_o * q ** 2


FLOW_LAWS = ("poiseuille", "orifice", "combined")


def window_velocity(control_flow_m3s, opening_m, window_dp_pa, pump: Pump):
    """Mean velocity in the uncovered window and its ratio to the Bernoulli limit.

    v = Q / A(h) [m/s] with A the segment area (eqs 2.7-2.8); the limit is the velocity of an
    ideal, loss-free jet driven by the window's pressure drop, v_B = sqrt(2 dP_valve / rho)
    [m/s], with dP_valve = P2 (the window exits to the sump; eqs 2.12-2.13).  No real flow
    exceeds it, so a ratio v / v_B > 1 marks a window law outside its validity (docs/model.md,
    "Valve window flow law").  Both are 0 where no flow passes (closed window); NaN inputs stay NaN.

    Returns
    -------
    (velocity_ms, ratio)
    """
    q = np.asarray(control_flow_m3s, dtype=float)
    area = segment_area(opening_m, 0.5 * pump.valve.hole_diameter)
    dp = np.maximum(np.asarray(window_dp_pa, dtype=float), 0.0)
    v_limit = np.sqrt(2.0 * dp / pump.oil.density_kgm3)
    flowing = q != 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.where(flowing, q / np.where(area > 0.0, area, np.nan), 0.0)
        ratio = np.where(flowing, v / np.where(v_limit > 0.0, v_limit, np.nan), 0.0)
    nan = np.isnan(q) | np.isnan(np.asarray(opening_m, dtype=float)) | np.isnan(np.asarray(window_dp_pa, dtype=float))
    return np.where(nan, np.nan, v), np.where(nan, np.nan, ratio)


def restrictor_discharge_coefficient(flow_m3s, pump: Pump):
    """C_d of the restrictor: constant, or Wuest's C_d(Re) with Re = 4 Q / (pi d nu)."""
    o = pump.orifice
    if o.cd_model == "constant":
        return np.full_like(np.asarray(flow_m3s, dtype=float), o.discharge_coefficient)
    reynolds = 4.0 * np.abs(flow_m3s) / (np.pi * o.diameter * pump.oil.viscosity_m2s)
    return wuest_discharge_coefficient(reynolds, o.wuest_delta, o.discharge_coefficient)


def pressure_split(outlet_pressure_pa, opening_m, pump: Pump, *, tol: float = 1e-13, max_iter: int = 200):
    """Control flow and restrictor drop for P1 over restrictor + window in series (eqs 2.12-2.13).

    The valve exits to the sump, so P1 = dP_valve + dP_orifice with one flow through both.
    ``valve.flow_law`` picks the window law; all three have closed forms for a constant
    restrictor C_d. With ``orifice.cd_model: wuest`` the C_d(Re) coupling is solved by fixed-point
    iteration on C_d (a contraction: C_d ~ sqrt(Q) and Q ~ C_d at most).

    Returns
    -------
    (control_flow_m3s, orifice_dp_pa)
    """
    p1 = np.maximum(np.asarray(outlet_pressure_pa, dtype=float), 0.0)
    h = np.asarray(opening_m, dtype=float)
    law, o = pump.valve.flow_law, pump.orifice
    if o.cd_model == "constant":
        return _split_constant_cd(law, p1, h, o.discharge_coefficient, pump)
    cd = np.full(np.broadcast(p1, h).shape, o.discharge_coefficient)
    for _ in range(max_iter):
        q, dp = _split_constant_cd(law, p1, h, cd, pump)
        cd_new = np.maximum(restrictor_discharge_coefficient(q, pump), 1e-6)
        done = np.all(np.abs(cd_new - cd) <= tol * o.discharge_coefficient)
        cd = cd_new
        if done:
            break
    return _split_constant_cd(law, p1, h, cd, pump)

"""The model's equations, each in one scalar function, in the subset of Python that numba compiles.

This module is the only implementation of the thesis' algebra and force balances (docs/model.md,
"Equations"): the reference solver calls these functions as plain Python, the compiled solver
(:mod:`model.compiled`) calls numba compilations of the very same code objects, and the output frame,
the steady solver and the stability analysis evaluate them too (arrays through
:func:`model.system.operating_points`, a compiled loop over :func:`frame_point`).  This module imports
nothing of the model: it is the bottom layer (a pump becomes its :class:`Constants` in
:mod:`model.constants`).  The displacement
D(e) is tabulated once per geometry by :mod:`model.geometry` (eqs 2.2-2.5) and interpolated here.

Parameters travel as a :class:`Constants` named tuple of floats (numba passes it by value) and
the displacement table as an evenly spaced array over [0, e_max].  SI throughout.  Tests:
``tests/unit/test_valve.py`` (window, restrictor, split: closed forms and quadrature),
``tests/unit/test_forces.py`` (eqs 2.1, 2.6), ``tests/unit/test_system.py`` (conservation),
``tests/unit/test_leakage_relief.py`` (leakage, relief valve: closed forms, conservation),
``tests/unit/test_temperature.py`` (Walther, circuit laws and constants at a temperature).
"""
from __future__ import annotations

import math
from typing import NamedTuple

__all__ = ["Constants", "FLOW_LAW_CODES", "VON_MISES_CD", "displacement", "gallery_pressure",
           "ofca_pressure_drop", "valve_opening", "segment", "window", "wuest_cd", "restrictor_resistance",
           "restrictor_flow", "split", "control_flow", "operating_point", "spool_force", "ring_force",
           "static_forces", "rhs", "window_velocity", "frame_point", "FRAME_POINT_FIELDS", "walther_viscosity",
           "oil_density", "circuit_factors", "at_temperature", "leakage_flow", "relief_flow",
           "restrictor_flow_signed", "window_flow", "chamber_inflow", "chamber_point", "chamber_volume",
           "chamber_pressure_rate", "static_forces_chamber", "rhs_chamber", "frame_point_chamber",
           "FLOOR_BAND_PA", "engine_flow", "ofca_drop_signed", "gallery_inflow", "gallery_point",
           "gallery_rest_pressure", "gallery_pressure_rate", "static_forces_gallery", "rhs_gallery", "frame_point_gallery"]

FLOW_LAW_CODES = {"poiseuille": 0.0, "orifice": 1.0, "combined": 2.0}
VON_MISES_CD = 0.611  # sharp-edged orifice, Re > ~100 (thesis section 2.2, Fig 2.11)
FLOOR_BAND_PA = 1.0e3  # [Pa] below 0 gauge the engine's draw falls from Q_e(0) to 0 over this band (row 8b)


class Constants(NamedTuple):
    e_max: float
    speed_ratio: float
    de_table: float
    g0: float
    g1: float
    g2: float
    g3: float
    o0: float
    o1: float
    o2: float
    o3: float
    subtract_control: float
    rho: float
    mu: float
    nu: float
    area_s: float
    k_s: float
    x_s0: float
    overlap: float
    b_s: float
    m_s: float
    r_h: float
    wall: float
    law: float
    cd_valve: float
    area_o: float
    d_o: float
    cd_o: float
    wuest: float
    wuest_delta: float
    a1: float
    a2: float
    k_r: float
    x_r0: float
    b_r: float
    m_r: float
    x_s_max: float
    # leakage, relief valve, oil temperature (docs/model.md, "Leakage", "Relief valve", "Oil temperature")
    leak: float         # C_s D_rad [m3]: Q_leak = leak P1 / mu; 0 = no leakage
    relief_on: float    # 1.0: a relief valve at the outlet
    relief_p: float     # its cracking pressure [Pa]
    relief_g: float     # its flow gain [m3/(s Pa)]
    temp_c: float       # oil temperature [degC] (NaN: an oil of fixed properties)
    oil_varies: float   # 1.0: the temperature follows the profile; the callers apply at_temperature
    walther_a: float
    walther_b: float
    rho_15: float
    circuit_follows: float  # 1.0: gallery and OFCA laws follow mu(T) and rho(T)
    mu_ref: float       # mu and rho at circuit.reference_temperature_c
    rho_ref: float
    gr1: float          # gallery and OFCA coefficients as given (at the reference temperature)
    gr2: float
    gr3: float
    or1: float
    or2: float
    or3: float
    bs_mu: float        # eq 2.14 damping per unit mu [m] (0: an effective damping is given)
    br_mu: float
    # the compressible spring chamber (docs/model.md, rows 16a-16c)
    chamber: float   # 1.0: the spring-chamber pressure is a state (chamber.compressible), else 0.0
    v0: float        # chamber volume at x_r = 0 [m3] (0.0 when off)
    beta: float      # the chamber oil's effective bulk modulus [Pa]
    # the gallery volume (docs/model.md, rows 8a-8d)
    gallery: float   # 1.0: the gallery pressure P_g is a state (gallery.volume given), else 0.0
    v_g: float       # the volume of the gallery, filter, cooler and lines [m3] (0.0 when off)
    beta_g: float    # its oil's effective bulk modulus [Pa]
    floor_band: float  # [Pa] FLOOR_BAND_PA: the engine's draw below 0 gauge (row 8b)


# -- oil and temperature ---------------------------------------------------------------------------
def walther_viscosity(temp_c, a, b):
    """nu [m2/s] by Walther's equation (ASTM D341): log10 log10(nu + 0.7) = A - B log10(T), nu in cSt, T in K."""
    t_k = temp_c + 273.15
    nu_cst = 10.0 ** (10.0 ** (a - b * math.log10(t_k))) - 0.7
    return nu_cst * 1e-6


def oil_density(temp_c, rho_15):
    """rho [kg/m3] = rho_15 (1 - 6.5e-4 (T - 15 C)): the linear thermal expansion of a mineral oil."""
    return rho_15 * (1.0 - 6.5e-4 * (temp_c - 15.0))


def circuit_factors(mu, rho, mu_ref, rho_ref):
    """(mu / mu_ref, rho / rho_ref): how the gallery and OFCA laws follow the oil (docs/model.md, "Oil temperature").

    The laws are P = c0 + c1 Q + c2 Q^2 + c3 Q^3 measured at the reference temperature: the linear
    term is the laminar (viscous) part, c1 ~ mu at a given flow (Hagen-Poiseuille through the
    bearing, filter and cooler passages), the higher ones the inertial part, ~ rho (velocity heads
    of fittings and orifices); c0 is a static offset.  Exactly 1 at the reference temperature.
    """
    return mu / mu_ref, rho / rho_ref


def at_temperature(temp_c, k):
    """The constants k with the oil at temp_c [degC]: nu (Walther), rho, mu, and what follows them.

    The circuit laws (when ``circuit_follows``) and the eq 2.14 dampings (when no effective value
    is given) follow mu and rho; every other constant stays.  For a temperature that varies in
    time (a profile's temperature column); a constant one is the pump's own ``oil.temperature_c``.
    """
    nu = walther_viscosity(temp_c, k.walther_a, k.walther_b)
    rho = oil_density(temp_c, k.rho_15)
    mu = nu * rho
    g1, g2, g3, o1, o2, o3 = k.g1, k.g2, k.g3, k.o1, k.o2, k.o3
    if k.circuit_follows != 0.0:
        f_mu, f_rho = circuit_factors(mu, rho, k.mu_ref, k.rho_ref)
        g1, g2, g3 = k.gr1 * f_mu, k.gr2 * f_rho, k.gr3 * f_rho
        o1, o2, o3 = k.or1 * f_mu, k.or2 * f_rho, k.or3 * f_rho
    b_s = k.bs_mu * mu if k.bs_mu > 0.0 else k.b_s
    b_r = k.br_mu * mu if k.br_mu > 0.0 else k.b_r
    return Constants(k.e_max, k.speed_ratio, k.de_table, k.g0, g1, g2, g3, k.o0, o1, o2, o3,
                     k.subtract_control, rho, mu, nu, k.area_s, k.k_s, k.x_s0, k.overlap, b_s, k.m_s,
                     k.r_h, k.wall, k.law, k.cd_valve, k.area_o, k.d_o, k.cd_o, k.wuest, k.wuest_delta,
                     k.a1, k.a2, k.k_r, k.x_r0, b_r, k.m_r, k.x_s_max,
                     k.leak, k.relief_on, k.relief_p, k.relief_g, temp_c, k.oil_varies,
                     k.walther_a, k.walther_b, k.rho_15, k.circuit_follows, k.mu_ref, k.rho_ref,
                     k.gr1, k.gr2, k.gr3, k.or1, k.or2, k.or3, k.bs_mu, k.br_mu,
                     k.chamber, k.v0, k.beta, k.gallery, k.v_g, k.beta_g, k.floor_band)


# -- the root finder of every balance -------------------------------------------------------------
def safeguarded_newton(balance, p, k, x, lo, hi, max_iter, xtol, xtol_per_hi=0.0, root_stop=True, ftol=-1.0,
                       guarded=True):
    """The root of a rising F in the bracket [lo, hi] from the start x: Newton's method safeguarded by
    bisection, the one scalar solver of every balance in this module.

    F and F' are :func:`balance_residual` of the balance numbered ``balance``, with its parameters
    ``p`` (six floats) and the constants k.  (A balance by number, not the residual function as an
    argument: numba passes a function as the address of its dispatcher, which this process alone
    knows, and the solver's compiled entry points could no longer be cached on disk.)
    Each of at most ``max_iter`` iterations evaluates F at x and narrows the bracket (F < 0: lo = x,
    F > 0: hi = x), then steps to x - F / F', or to the bracket's midpoint where that step leaves
    the open bracket (and, ``guarded``, where F' is not finite and positive, a step that would leave
    the bracket anyway: x is one of its ends; without it a NaN step is taken as it is, so that a NaN
    residual shows in the result).  The stopping rules, in order:

    * ``root_stop``: at x where F is 0 or has no sign (NaN), without a step;
    * ``ftol`` >= 0: at x where |F| <= ftol, from the second evaluation on (the start is the
      caller's, who knows its residual);
    * after the step, at the new x when |step| <= tol, tol = ``xtol``, or ``xtol_per_hi`` x hi (a
      tolerance that follows the bracket's upper end) where that is not 0.  The step never spans
      more than the bracket, so a bracket narrower than tol stops here too.

    Returns the last x: the last step's target after a tolerance stop or the cap (F not evaluated
    there), the evaluated x after a residual stop.  Each balance passes the caps and rules it has
    always had, so each keeps its arithmetic to the bit.  Tests: ``tests/unit/test_newton_helper.py``.
    """
    for i in range(max_iter):
        f, d = balance_residual(balance, x, p, k)
        if f < 0.0:
            lo = x
        elif f > 0.0:
            hi = x
        elif root_stop:
            break
        if i > 0 and abs(f) <= ftol:
            break
        if guarded:
            new = x - f / d if (math.isfinite(d) and d > 0.0) else 0.5 * (lo + hi)
            if not (lo < new < hi):
                new = 0.5 * (lo + hi)
        else:
            new = x - f / d
            if new <= lo or new >= hi:
                new = 0.5 * (lo + hi)
        done = abs(new - x) <= (xtol if xtol_per_hi == 0.0 else xtol_per_hi * hi)
        x = new
        if done:
            break
    return x


def balance_residual(balance, x, p, k):
    """(F, dF/dx) at x of the balance that safeguarded_newton solves, by number: 0 _lossy_flow's,
    1 control_flow's, 2 chamber_inflow's, 3 _chamber_lossy_inflow's, 4 the gallery law's
    (_gallery_law_flow), 5 the gallery outlet's (gallery_inflow); p its parameters, six floats
    (those it does not use 0.0), in the order of its residual function."""
    if balance == 0:
        return _lossy_residual(x, p, k)
    if balance == 1:
        return _control_residual(x, p, k)
    if balance == 2:
        return _chamber_residual(x, p, k)
    if balance == 3:
        return _chamber_lossy_residual(x, p, k)
    if balance == 4:
        return _gallery_law_residual(x, p, k)
    return _gallery_residual(x, p, k)


def displacement(e, table, k):
    """D(e) [m3/rev] by linear interpolation in the evenly spaced table (geometry.DisplacementTable)."""
    n = len(table)
    u = e / k.de_table
    if u <= 0.0:
        return table[0]
    if u >= n - 1:
        return table[n - 1]
    i = int(u)
    f = u - i
    return table[i] + f * (table[i + 1] - table[i])


def gallery_pressure(qe, k):
    """(P_g [Pa], dP_g/dQ_e [Pa s/m3]) of the engine gallery at engine flow Q_e [m3/s].

    P_g = max(0, g0 + g1 Q + g2 Q^2 + g3 Q^3): the lube-survey fit of thesis Fig 2.5 (a cubic at
    most; the pump's checks refuse longer polynomials), clamped at 0 below the fit's root.
    """
    p = ((k.g3 * qe + k.g2) * qe + k.g1) * qe + k.g0
    dp = (3.0 * k.g3 * qe + 2.0 * k.g2) * qe + k.g1
    if p <= 0.0:
        return 0.0, 0.0
    return p, dp


def ofca_pressure_drop(qe, k):
    """(dP_OFCA [Pa], its slope [Pa s/m3]) of the oil filter and cooler at Q_e: the rig fit of Fig 2.7."""
    p = ((k.o3 * qe + k.o2) * qe + k.o1) * qe + k.o0
    dp = (3.0 * k.o3 * qe + 2.0 * k.o2) * qe + k.o1
    return p, dp


def valve_opening(x_s, k):
    """Uncovered height of the hole h = clip(x_s - overlap, 0, d_h) [m] (docs/model.md, "Equations")."""
    return min(max(x_s - k.overlap, 0.0), 2.0 * k.r_h)


def segment(h, r):
    """(area [m2], chord b [m]) of the circular segment of a hole of radius r uncovered to height h.

    A = r^2/2 (alpha - sin alpha), alpha = 2 acos((r - h) / r) (eqs 2.7, 2.8): 0 at h = 0, pi r^2
    at h = 2 r.  b is the segment's chord, and d_h once h > r (eq 2.10's width).
    """
    if h <= 0.0:
        return 0.0, 0.0
    hh = min(h, 2.0 * r)
    c = (r - hh) / r
    c = min(1.0, max(-1.0, c))
    # with sin alpha = 2 c sqrt(1 - c^2) and r sqrt(1 - c^2) = sqrt(hh (2r - hh)): half the chord
    # while hh <= r (one libm call fewer)
    half_chord = math.sqrt(max(hh * (2.0 * r - hh), 0.0))
    area = r * (r * math.acos(c) - c * half_chord)
    chord = 2.0 * half_chord if hh <= r else 2.0 * r
    return area, chord


def window(h, k):
    """(segment area [m2], laminar conductance K [m3/(s Pa)]) of the uncovered hole.

    K = b h_eq^3 / (12 mu l) with h_eq = A / b (eq 2.10; l = the valve wall thickness).
    """
    area, chord = segment(h, k.r_h)
    if chord <= 0.0:
        return area, 0.0
    h_eq = area / chord
    return area, chord * (h_eq * h_eq * h_eq) / (12.0 * k.mu * k.wall)


def wuest_cd(re, delta, cap):
    """C_d(Re) = min(cap, delta sqrt(Re)): Wuest's laminar rise, capped at von Mises' value (Fig 2.11).

    Continuous at Re* = (cap / delta)^2 by construction.
    """
    return min(cap, delta * math.sqrt(max(re, 0.0)))


def restrictor_resistance(cd, k):
    """a_o [Pa s^2/m6] of the restrictor, dP_o = a_o Q^2 with a_o = rho / (2 (C_d A_o)^2) (eq 2.11)."""
    ca = cd * k.area_o
    return 0.5 * k.rho / (ca * ca)


def restrictor_flow(dp_o, cd, k):
    """Q = C_d A_o sqrt(2 dP_o / rho) [m3/s] through the restrictor (eq 2.11, standard form)."""
    return math.sqrt(max(dp_o, 0.0) / restrictor_resistance(cd, k))


def _split_cd(p1, area_v, kv, cd, k):
    """(Q, dP_orifice) for a restrictor C_d (see valve.pressure_split)."""
    q, dp, _ = _split_flow(p1, area_v, kv, cd, k)
    return q, dp


def _split_flow(p1, area_v, kv, cd, k):
    """(Q, dP_orifice, dQ/dP1) for a restrictor C_d and a window (area, conductance) (eqs 2.11-2.13).

    The valve exits to the sump, so P1 = dP_valve + dP_orifice with one flow through both; the
    window law (``valve.flow_law``) has a closed form for each: Poiseuille (eq 2.10, the thesis),
    orifice (dP_v = a_v Q^2, a_v = rho / (2 (C_dv A)^2)) and combined (dP_v = Q / K + a_v Q^2, the
    default: docs/model.md, "Valve window flow law").
    """
    a_o = restrictor_resistance(cd, k)
    if area_v <= 0.0 or p1 <= 0.0:
        return 0.0, 0.0, 0.0
    if k.law == 0.0:  # Q = c s, s = 2 K P1 / (c + r), r = sqrt(c^2 + 4 K^2 P1), dP_o = s^2
        c = 1.0 / math.sqrt(a_o)
        r = math.sqrt(c * c + 4.0 * kv * kv * p1)
        s = 2.0 * kv * p1 / (c + r)
        return c * s, s * s, c * (2.0 * kv - s * 2.0 * kv * kv / r) / (c + r)
    ca = k.cd_valve * area_v
    a_v = 0.5 * k.rho / (ca * ca)
    if k.law == 1.0:  # Q = sqrt(P1 / (a_v + a_o))
        q = math.sqrt(p1 / (a_v + a_o))
        return q, a_o * q * q, 0.5 * q / p1
    # Q = 2 K P1 / (1 + r), r = sqrt(1 + 4 (a_v + a_o) K^2 P1)
    r = math.sqrt(1.0 + 4.0 * (a_v + a_o) * kv * kv * p1)
    q = 2.0 * kv * p1 / (1.0 + r)
    return q, a_o * q * q, (2.0 * kv - q * 2.0 * (a_v + a_o) * kv * kv / r) / (1.0 + r)


def split(p1, h, k):
    """Control flow and restrictor drop for outlet pressure p1 and opening h (eqs 2.11-2.13)."""
    area_v, kv = window(h, k)
    return _split_window(p1, area_v, kv, k)


def _split_window(p1, area_v, kv, k):
    """split() for the window (area, conductance) of an opening, computed once by the caller."""
    if k.wuest == 0.0:
        return _split_cd(p1, area_v, kv, k.cd_o, k)
    cd = k.cd_o
    for _ in range(200):
        q, dp = _split_cd(p1, area_v, kv, cd, k)
        re = 4.0 * q / (math.pi * k.d_o * k.nu)
        cd_new = max(wuest_cd(re, k.wuest_delta, k.cd_o), 1e-6)
        if abs(cd_new - cd) <= 1e-13 * k.cd_o:
            cd = cd_new
            break
        cd = cd_new
    return _split_cd(p1, area_v, kv, cd, k)


def _split_slope(p1, area_v, kv, k):
    """(Q_c, dQ_c/dP1) of the split at outlet pressure p1: the slope in closed form with a constant
    restrictor C_d; with C_d(Re), which iterates inside the split, a difference quotient."""
    if k.wuest == 0.0:
        q, _, dq = _split_flow(p1, area_v, kv, k.cd_o, k)
        return q, dq
    q, _ = _split_window(p1, area_v, kv, k)
    dp1 = 1e-7 * max(p1, 1.0)
    q2, _ = _split_window(p1 + dp1, area_v, kv, k)
    return q, (q2 - q) / dp1


def _control_flow_guess(qp, area_v, kv, k):
    """Newton's start for Q_c (eqs 2.11-2.13): exact when P1(Q) is at most quadratic, laminar-in-series.

    With the constant restrictor C_d, the Poiseuille and combined window laws both read
    K a Q^2 + Q - K P1 = 0 (a = a_o, or a_o + a_v); P1(Q_p - Q) to second order about Q_p then
    gives K (a - p2) Q^2 + (1 + K P1') Q - K P1 = 0, solved in its stable form.  Anything
    else (turbulent window law, C_d(Re), a clamped gallery) starts from 0 as before; the
    guess only saves iterations, the bracketed Newton iteration decides the value.
    """
    if k.wuest != 0.0 or k.law == 1.0 or kv <= 0.0:
        return 0.0
    a = restrictor_resistance(k.cd_o, k)
    if k.law == 2.0:
        ca = k.cd_valve * area_v
        a += 0.5 * k.rho / (ca * ca)
    pg, dpg = gallery_pressure(qp, k)
    do, ddo = ofca_pressure_drop(qp, k)
    c = kv * (pg + do)
    if pg <= 0.0 or c <= 0.0:
        return 0.0
    half_curvature = 3.0 * (k.g3 + k.o3) * qp + k.g2 + k.o2
    a2 = kv * (a - half_curvature)
    b = 1.0 + kv * (dpg + ddo)
    disc = b * b + 4.0 * a2 * c
    if disc < 0.0 or b + math.sqrt(disc) <= 0.0:
        return 0.0
    guess = 2.0 * c / (b + math.sqrt(disc))
    return guess if 0.0 < guess < qp else 0.0


def leakage_flow(p1, k):
    """(Q_leak [m3/s], dQ_leak/dP1): Wilson's slip Q = C_s D_rad P1 / mu, outlet to inlet (0 gauge).

    ``k.leak`` = C_s D_rad with D_rad = D(e_max) / (2 pi) [m3/rad] (docs/model.md, "Leakage").
    """
    if p1 <= 0.0:
        return 0.0, 0.0
    g = k.leak / k.mu
    return g * p1, g


def relief_flow(p1, k):
    """(Q_relief [m3/s], dQ/dP1) of the outlet's relief valve: G (P1 - P_crack) above cracking, else 0."""
    if k.relief_on == 0.0 or p1 <= k.relief_p:
        return 0.0, 0.0
    return k.relief_g * (p1 - k.relief_p), k.relief_g


def _outlet_losses(qe, k):
    """(P1, dP1/dQ_e, Q_leak, dQ_leak/dP1, Q_relief, dQ_relief/dP1) at engine flow Q_e: the outlet
    pressure P1 = P_g(Q_e) + dP_OFCA(Q_e) and what leaks and relieves there."""
    pg, dpg = gallery_pressure(qe, k)
    do, ddo = ofca_pressure_drop(qe, k)
    p1 = pg + do
    ql, dql = leakage_flow(p1, k)
    qr, dqr = relief_flow(p1, k)
    return p1, dpg + ddo, ql, dql, qr, dqr


def _lossy_residual(qe, p, k):
    """(F, dF/dQ_e) of _lossy_flow's balance at engine flow Q_e; p = (Q_p, window area, K, with control 1.0/0.0, 0, 0)."""
    qp, area_v, kv, with_control, _, _ = p
    p1, dp1, ql, dql, qr, dqr = _outlet_losses(qe, k)
    q, dq = 0.0, 0.0
    if with_control != 0.0:
        q, dq = _split_slope(p1, area_v, kv, k)
    return qe + q + ql + qr - qp, 1.0 + (dq + dql + dqr) * dp1


def _lossy_flow(qp, h, k):
    """control_flow() with leakage and/or a relief valve: Q_p = Q_e + Q_c + Q_leak + Q_relief.

    Every term but Q_e is a function of P1 = P_g(Q_e) + dP_OFCA(Q_e), which rises with Q_e, so
    F(Q_e) = Q_e + Q_c(P1) + Q_leak(P1) + Q_relief(P1) - Q_p rises too and has its root in
    [0, Q_p] (F(Q_p) >= 0; F(0) = -Q_p for a circuit without pressure at zero flow): a bracketed
    Newton iteration.  ``control_flow_to_engine: false`` leaves Q_c out of the balance, as without
    losses.
    """
    area_v, kv = window(h, k) if h > 0.0 else (0.0, 0.0)
    with_control = 1.0 if (h > 0.0 and k.subtract_control != 0.0) else 0.0
    qe = safeguarded_newton(0, (qp, area_v, kv, with_control, 0.0, 0.0), k, qp, 0.0, qp, 60, 1e-15 * max(qp, 1e-12),
                            guarded=False)
    pg, _ = gallery_pressure(qe, k)
    do, _ = ofca_pressure_drop(qe, k)
    if h <= 0.0:
        return 0.0, 0.0, qe, pg, pg + do
    q, dp = _split_window(pg + do, area_v, kv, k)
    return q, dp, qe, pg, pg + do


def _control_residual(qc, p, k):
    """(F, dF/dQ_c) of control_flow's balance F = Q_c - split(P1(Q_p - Q_c)); p = (Q_p, window area, K, 0, 0, 0)."""
    qp, area_v, kv, _, _, _ = p
    qe = qp - qc
    pg, dpg = gallery_pressure(qe, k)
    do, ddo = ofca_pressure_drop(qe, k)
    p1 = pg + do
    q, dq = _split_slope(p1, area_v, kv, k)
    return qc - q, 1.0 + dq * (dpg + ddo)


def control_flow(qp, h, k):
    """(Q_c, dP_orifice, Q_engine, P_g, P1) with Q_c = split(P1(Q_p - Q_c), h) (system.control_flow)."""
    if k.leak != 0.0 or k.relief_on != 0.0:
        return _lossy_flow(qp, h, k)
    if h <= 0.0:
        pg, _ = gallery_pressure(qp, k)
        dpo_, _ = ofca_pressure_drop(qp, k)
        return 0.0, 0.0, qp, pg, pg + dpo_
    if k.subtract_control == 0.0:
        pg, _ = gallery_pressure(qp, k)
        do, _ = ofca_pressure_drop(qp, k)
        q, dp = split(pg + do, h, k)
        return q, dp, qp, pg, pg + do
    area_v, kv = window(h, k)  # the opening is fixed during the iteration
    # a zero residual does not stop this one (as it never has): the step is then 0, or a bisection
    # from a start on the bracket's end
    qc = safeguarded_newton(1, (qp, area_v, kv, 0.0, 0.0, 0.0), k, _control_flow_guess(qp, area_v, kv, k), 0.0, qp,
                            50, 1e-15 * max(qp, 1e-12), root_stop=False, guarded=False)
    qe = qp - qc
    pg, _ = gallery_pressure(qe, k)
    do, _ = ofca_pressure_drop(qe, k)
    q, dp = _split_window(pg + do, area_v, kv, k)
    return q, dp, qe, pg, pg + do


def operating_point(n_rpm, x_s, x_r, table, k):
    """(Q_p, Q_c, Q_e, P_g, P1, dP_o, h, e) at speed and positions (system.operating_point)."""
    e = k.e_max - x_r
    qp = displacement(e, table, k) * k.speed_ratio * n_rpm / 60.0
    h = valve_opening(x_s, k)
    qc, dpo, qe, pg, p1 = control_flow(qp, h, k)
    return qp, qc, qe, pg, p1, dpo, h, e


def spool_force(pg, x_s, v_s, k):
    """Net force on the spool towards opening [N] (eq 2.6, with the spring's preload k_s x_s0).

    F_s = P_g A_s - k_s (x_s0 + x_s) - b_s v_s.
    """
    return (pg * k.area_s - k.k_s * (k.x_s0 + x_s)) - k.b_s * v_s


def ring_force(p1, p2, x_r, v_r, k):
    """Net force on the ring towards the spring [N] (eq 2.1; x_r = 0 is the maximum-eccentricity stop).

    F_r = P1 A1 - P2 A2 - k_r (x_r0 + x_r) - b_r v_r, with P2 = P1 - dP_orifice the spring-chamber
    pressure.
    """
    return (p1 * k.a1 - p2 * k.a2 - k.k_r * (k.x_r0 + x_r)) - k.b_r * v_r


def static_forces(n_rpm, x_s, x_r, table, k):
    """Net spool and ring forces at zero velocity [N] (eqs 2.6, 2.1)."""
    qp, qc, qe, pg, p1, dpo, h, e = operating_point(n_rpm, x_s, x_r, table, k)
    return spool_force(pg, x_s, 0.0, k), ring_force(p1, p1 - dpo, x_r, 0.0, k)


def rhs(n_rpm, x_s, v_s, x_r, v_r, held_s, held_r, table, k):
    """(dx_s, dv_s, dx_r, dv_r): Newton's law for both bodies (eqs 2.1, 2.6); a held body has zero
    velocity and acceleration."""
    qp, qc, qe, pg, p1, dpo, h, e = operating_point(n_rpm, x_s, x_r, table, k)
    if held_s:
        d0, d1 = 0.0, 0.0
    else:
        d0, d1 = v_s, spool_force(pg, x_s, v_s, k) / k.m_s
    if held_r:
        d2, d3 = 0.0, 0.0
    else:
        d2, d3 = v_r, ring_force(p1, p1 - dpo, x_r, v_r, k) / k.m_r
    return d0, d1, d2, d3


def window_velocity(qc, h, p2, k):
    """(v [m/s], v / v_B): mean velocity Q_c / A(h) in the uncovered window and its ratio to the
    Bernoulli limit v_B = sqrt(2 dP_valve / rho), dP_valve = P2 (the window exits to the sump).

    No real flow exceeds v_B, so a ratio > 1 marks a window law outside its validity (docs/model.md,
    "Valve window flow law").  Both are 0 where no flow passes; NaN where the flow has no area or
    no pressure drop to drive it.
    """
    if qc == 0.0:
        return 0.0, 0.0
    area, _ = segment(h, k.r_h)
    v_limit = math.sqrt(2.0 * max(p2, 0.0) / k.rho)
    v = qc / area if area > 0.0 else math.nan
    return v, (v / v_limit if v_limit > 0.0 else math.nan)


FRAME_POINT_FIELDS = ("pump_flow_m3s", "control_flow_m3s", "engine_flow_m3s", "gallery_pressure_pa",
                      "outlet_pressure_pa", "orifice_dp_pa", "valve_opening_m", "eccentricity_m",
                      "valve_window_velocity_ms", "valve_window_bernoulli_ratio", "leakage_flow_m3s",
                      "relief_flow_m3s", "volumetric_efficiency", "oil_viscosity_m2s", "gallery_inflow_m3s")


def frame_point(n_rpm, x_s, x_r, table, k):
    """Every algebraic output at one speed and positions, in FRAME_POINT_FIELDS order.

    Volumetric efficiency eta_v = 1 - Q_leak / Q_p (1 where the pump stands and nothing leaks).  The
    gallery's inflow is the engine flow (no gallery volume: what the OFCA passes, the engine draws).
    """
    qp, qc, qe, pg, p1, dpo, h, e = operating_point(n_rpm, x_s, x_r, table, k)
    v, ratio = window_velocity(qc, h, p1 - dpo, k)
    ql, qr, eta, nu = _loss_outputs(qp, p1, k)
    return qp, qc, qe, pg, p1, dpo, h, e, v, ratio, ql, qr, eta, nu, qe


def _loss_outputs(qp, p1, k):
    """(Q_leak, Q_relief, eta_v, nu) at pump flow Q_p and outlet pressure P1, the tail of FRAME_POINT_FIELDS."""
    ql, _ = leakage_flow(p1, k)
    qr, _ = relief_flow(p1, k)
    if qp > 0.0:
        eta = 1.0 - ql / qp
    else:
        eta = 1.0 if ql <= 0.0 else 0.0
    return ql, qr, eta, k.nu


# -- the compressible spring chamber (chamber.compressible; docs/model.md, rows 16a-16c) ------------
# P2 is a state: the restrictor and the window pass the flows their laws give for the pressures on
# either side (no longer one flow through both), and the difference compresses the chamber's oil.

def restrictor_flow_signed(dp, k):
    """(Q [m3/s], dQ/d(dP) [m3/(s Pa)]) through the restrictor for a drop dP = P1 - P2 of either sign.

    Eq 2.11, Q = C_d A_o sqrt(2 |dP| / rho) sign(dP), with Wuest's laminar branch below
    Re* = (C_d / delta)^2 (~9 with delta = ``orifice.wuest_delta``) whatever ``orifice.cd_model``:
    C_d = delta sqrt(Re), Re = 4 Q / (pi d_o nu), gives Q = 8 delta^2 A_o^2 |dP| / (pi d_o nu rho),
    and the flow is the smaller of the two branches (Wuest's C_d(Re) = min(C_d, delta sqrt(Re)) in
    closed form).  The constant-C_d law alone has an infinite slope at dP = 0, which would make the
    chamber pressure infinitely stiff wherever the valve is shut (docs/model.md, row 16b).
    """
    a = abs(dp)
    sign = 1.0 if dp >= 0.0 else -1.0
    q = math.sqrt(a / restrictor_resistance(k.cd_o, k))
    c_lam = 8.0 * (k.wuest_delta * k.wuest_delta) * (k.area_o * k.area_o) / (math.pi * k.d_o * k.nu * k.rho)
    if c_lam * a <= q:
        return sign * c_lam * a, c_lam
    return sign * q, 0.5 * q / a


def window_flow(p2, h, k):
    """Q [m3/s] through the window uncovered to h, driven by P2 (the window exits to the sump), either sign.

    The law of ``valve.flow_law`` for the drop |P2| (eq 2.10 Poiseuille Q = K dP; orifice
    Q = sqrt(dP / a_v), a_v = rho / (2 (C_dv A)^2); combined dP = Q / K + a_v Q^2), signed.
    """
    area_v, kv = window(h, k)
    if area_v <= 0.0 or p2 == 0.0:
        return 0.0
    a = abs(p2)
    sign = 1.0 if p2 > 0.0 else -1.0
    if k.law == 0.0:
        return sign * kv * a
    ca = k.cd_valve * area_v
    a_v = 0.5 * k.rho / (ca * ca)
    if k.law == 1.0:
        return sign * math.sqrt(a / a_v)
    return sign * 2.0 * kv * a / (1.0 + math.sqrt(1.0 + 4.0 * a_v * kv * kv * a))


def _chamber_residual(qc, p, k):
    """(F, dF/dQ_o) of chamber_inflow's balance F = Q_o - Q_o(P1(Q_p - Q_o) - P2); p = (Q_p, P2, 0, 0, 0, 0)."""
    qp, p2, _, _, _, _ = p
    qe = qp - qc
    pg, dpg = gallery_pressure(qe, k)
    do, ddo = ofca_pressure_drop(qe, k)
    q, dq = restrictor_flow_signed(pg + do - p2, k)
    return qc - q, 1.0 + dq * (dpg + ddo)


def chamber_inflow(qp, p2, k):
    """(Q_o, Q_engine, P_g, P1): the restrictor flow into the chamber at pressure P2, with
    Q_o = Q_o(P1(Q_p - Q_o) - P2) (eqs 2.11, Fig 2.5, Fig 2.7) by a bracketed Newton iteration.

    Q_o falls as it rises (less engine flow, lower P1), so the root lies between 0 and
    g0 = Q_o(P1(Q_p) - P2); ``circuit.control_flow_to_engine: false`` evaluates it at P1(Q_p).
    """
    if k.leak != 0.0 or k.relief_on != 0.0:
        return _chamber_lossy_inflow(qp, p2, k)
    pg, dpg = gallery_pressure(qp, k)
    do, ddo = ofca_pressure_drop(qp, k)
    g0, _ = restrictor_flow_signed(pg + do - p2, k)
    if k.subtract_control == 0.0 or g0 == 0.0:
        return g0, qp, pg, pg + do
    lo, hi = min(0.0, g0), max(0.0, g0)
    qc = safeguarded_newton(2, (qp, p2, 0.0, 0.0, 0.0, 0.0), k, 0.5 * (lo + hi), lo, hi, 100,
                            1e-15 * max(abs(g0), 1e-300))
    qe = qp - qc
    pg, _ = gallery_pressure(qe, k)
    do, _ = ofca_pressure_drop(qe, k)
    q, _ = restrictor_flow_signed(pg + do - p2, k)
    return q, qe, pg, pg + do


def _chamber_lossy_residual(qe, p, k):
    """(F, dF/dQ_e) of _chamber_lossy_inflow's balance at engine flow Q_e; p = (Q_p, P2, with control 1.0/0.0, 0, 0, 0)."""
    qp, p2, with_control, _, _, _ = p
    p1, dp1, ql, dql, qr, dqr = _outlet_losses(qe, k)
    q, dq = 0.0, 0.0
    if with_control != 0.0:
        q, dq = restrictor_flow_signed(p1 - p2, k)
    return qe + q + ql + qr - qp, 1.0 + (dq + dql + dqr) * dp1


def _chamber_lossy_inflow(qp, p2, k):
    """chamber_inflow() with leakage and/or a relief valve: Q_p = Q_e + Q_o + Q_leak + Q_relief.

    Q_o = Q_o(P1 - P2), Q_leak(P1), Q_relief(P1) with P1 = P_g(Q_e) + dP_OFCA(Q_e) all rise with Q_e,
    so F(Q_e) = Q_e + Q_o + Q_leak + Q_relief - Q_p rises too; with g0, l0 the restrictor's and the
    losses' flows at P1(Q_p), F <= 0 at Q_p - max(0, g0) - l0 and F >= 0 at Q_p - min(0, g0): a
    bracketed Newton iteration on Q_e (the balance of _lossy_flow with the restrictor's flow into the
    chamber at P2).  ``control_flow_to_engine: false`` leaves Q_o out of the balance.
    """
    with_control = k.subtract_control != 0.0
    pg, _ = gallery_pressure(qp, k)
    do, _ = ofca_pressure_drop(qp, k)
    g0, _ = restrictor_flow_signed(pg + do - p2, k)
    if not with_control:
        g0 = 0.0
    l0 = leakage_flow(pg + do, k)[0] + relief_flow(pg + do, k)[0]
    lo, hi = qp - max(0.0, g0) - l0, qp - min(0.0, g0)
    scale = max(abs(qp) + abs(g0) + l0, 1e-300)
    qe = qp - g0
    if not (lo < qe < hi):
        qe = 0.5 * (lo + hi)
    qe = safeguarded_newton(3, (qp, p2, 1.0 if with_control else 0.0, 0.0, 0.0, 0.0), k, qe, lo, hi, 100,
                            1e-15 * scale)
    pg, _ = gallery_pressure(qe, k)
    do, _ = ofca_pressure_drop(qe, k)
    q, _ = restrictor_flow_signed(pg + do - p2, k)
    return q, qe, pg, pg + do


def chamber_point(n_rpm, x_s, x_r, p2, table, k):
    """(Q_p, Q_o, Q_w, Q_e, P_g, P1, h, e) at speed, positions and spring-chamber pressure P2."""
    e = k.e_max - x_r
    qp = displacement(e, table, k) * k.speed_ratio * n_rpm / 60.0
    h = valve_opening(x_s, k)
    qo, qe, pg, p1 = chamber_inflow(qp, p2, k)
    return qp, qo, window_flow(p2, h, k), qe, pg, p1, h, e


def chamber_volume(x_r, k):
    """V2 = V0 - A2 x_r [m3]: the ring moving against its spring (x_r up) enters the spring chamber."""
    return k.v0 - k.a2 * x_r


def chamber_pressure_rate(qo, qw, x_r, v_r, k):
    """dP2/dt = beta / V2 (Q_o - Q_w - dV2/dt), dV2/dt = -A2 v_r [Pa/s] (continuity of the chamber)."""
    return k.beta / chamber_volume(x_r, k) * (qo - qw + k.a2 * v_r)


def static_forces_chamber(n_rpm, x_s, x_r, p2, table, k):
    """Net spool and ring forces at zero velocity [N] with the chamber pressure P2 a state (eqs 2.6, 2.1)."""
    qp, qo, qw, qe, pg, p1, h, e = chamber_point(n_rpm, x_s, x_r, p2, table, k)
    return spool_force(pg, x_s, 0.0, k), ring_force(p1, p2, x_r, 0.0, k)


def rhs_chamber(n_rpm, x_s, v_s, x_r, v_r, p2, held_s, held_r, table, k):
    """(dx_s, dv_s, dx_r, dv_r, dP2): eqs 2.6, 2.1 with the state P2, and the chamber's continuity."""
    qp, qo, qw, qe, pg, p1, h, e = chamber_point(n_rpm, x_s, x_r, p2, table, k)
    if held_s:
        d0, d1 = 0.0, 0.0
    else:
        d0, d1 = v_s, spool_force(pg, x_s, v_s, k) / k.m_s
    if held_r:
        d2, d3 = 0.0, 0.0
    else:
        d2, d3 = v_r, ring_force(p1, p2, x_r, v_r, k) / k.m_r
    return d0, d1, d2, d3, chamber_pressure_rate(qo, qw, x_r, 0.0 if held_r else v_r, k)


def frame_point_chamber(n_rpm, x_s, x_r, p2, table, k):
    """frame_point with the state P2: the control flow is the restrictor's, the window velocity the window's."""
    qp, qo, qw, qe, pg, p1, h, e = chamber_point(n_rpm, x_s, x_r, p2, table, k)
    v, ratio = window_velocity(qw, h, p2, k)
    ql, qr, eta, nu = _loss_outputs(qp, p1, k)
    return qp, qo, qe, pg, p1, p1 - p2, h, e, v, ratio, ql, qr, eta, nu, qe


# -- the gallery volume (gallery.volume; docs/model.md, rows 8a-8d) -----------------------------------
# P_g is a state: the OFCA passes into the volume of gallery, filter, cooler and lines what the pump
# outlet does not lose to the control flow, the leakage and the relief valve; the engine draws the
# flow its gallery law (Fig 2.5) gives at P_g; the difference compresses the volume's oil.


def _gallery_law_residual(q, p, k):
    """(F, dF/dQ) of the gallery law's F = g0 + g1 Q + g2 Q^2 + g3 Q^3 - P; p = (P, 0, 0, 0, 0, 0)."""
    pressure = p[0]
    return ((k.g3 * q + k.g2) * q + k.g1) * q + k.g0 - pressure, (3.0 * k.g3 * q + 2.0 * k.g2) * q + k.g1


def _gallery_law_flow(p, k):
    """Q >= 0 [m3/s] with g0 + g1 Q + g2 Q^2 + g3 Q^3 = p: the gallery law of row 6, unclamped, solved for
    the flow; 0 where p <= g0 (the engine passes no oil back into the gallery).

    Closed form for a linear law; otherwise a bracketed Newton iteration on the polynomial, which
    rises with Q where the model uses it (g1 > 0, the pump's checks).
    """
    if p <= k.g0:
        return 0.0
    q = (p - k.g0) / k.g1
    if k.g2 == 0.0 and k.g3 == 0.0:
        return q
    lo, hi = 0.0, q
    for _ in range(60):
        if ((k.g3 * hi + k.g2) * hi + k.g1) * hi + k.g0 >= p:
            break
        lo, hi = hi, 2.0 * hi
    return safeguarded_newton(4, (p, 0.0, 0.0, 0.0, 0.0, 0.0), k, 0.5 * (lo + hi), lo, hi, 100, 0.0,
                              xtol_per_hi=1e-15)


def engine_flow(pg, k):
    """Q_e [m3/s] that the engine draws from the gallery at pressure P_g (row 8b).

    P_g > 0: the gallery law of row 6 solved for the flow (the inverse of the algebraic model's
    P_g = max(0, poly(Q_e)) wherever that is above 0), 0 at or below a positive intercept g0 (no
    backflow from the engine).  The clamped law is a vertical line at P_g = 0 for 0 < Q_e < Q_0 =
    Q_e(0) (the flow the engine takes at zero gauge where the fit's intercept g0 is negative); the
    state cannot sit on a vertical line, so below 0 gauge the draw falls from Q_0 to 0 over the band
    b = FLOOR_BAND_PA (``k.floor_band``) and is 0 further down (no backflow): P_g stays within 1 kPa
    of 0 while the supply is below Q_0, the draining gallery of a pump that delivers too little.  In
    the band, u = 1 + P_g / b, Q_e = Q_0 u^2 ((3 - s) + (s - 2) u), the cubic that joins 0 at
    u = 0 and the law at u = 1 with their slopes (s = b / (Q_0 dP/dQ(Q_0)), at most 3 to keep it
    rising): a right-hand side without kinks, which implicit steps cross without overshooting.
    """
    if pg > 0.0 or k.g0 >= 0.0:
        return _gallery_law_flow(pg, k)
    return _gallery_band_flow(max(0.0, 1.0 + pg / k.floor_band), k)


def _gallery_band_flow(u, k):
    """Q_e at u = 1 + P_g / b in the floor band of engine_flow (0 <= u <= 1)."""
    q0 = _gallery_law_flow(0.0, k)
    s = min(3.0, k.floor_band / (q0 * ((3.0 * k.g3 * q0 + 2.0 * k.g2) * q0 + k.g1)))
    return q0 * u * u * ((3.0 - s) + (s - 2.0) * u)


def ofca_drop_signed(q, k):
    """(dP_OFCA [Pa], slope [Pa s/m3]) at a flow of either sign: the rig fit of Fig 2.7 for Q >= 0 and
    its odd continuation c0 + c1 Q - c2 Q^2 + c3 Q^3 for Q < 0 (oil pushed back from the gallery
    volume towards the outlet; continuous at 0 and never falling with Q, since c1.. >= 0)."""
    if q >= 0.0:
        return ofca_pressure_drop(q, k)
    a = -q
    return k.o0 - ((k.o3 * a + k.o2) * a + k.o1) * a, (3.0 * k.o3 * a + 2.0 * k.o2) * a + k.o1


def _gallery_balance(qf, qp, pg, p2, h, area_v, kv, k):
    """(F, dF/dQ_in, P1) of the outlet's balance F = Q_in + Q_c + Q_leak + Q_relief - Q_p at an OFCA flow
    Q_in, with P1 = P_g + dP_OFCA(Q_in); Q_c is the restrictor's flow at P1 - P2 (chamber on) or
    the split at P1 (eqs 2.11-2.13), and stays out of F with ``control_flow_to_engine: false``."""
    do, ddo = ofca_drop_signed(qf, k)
    p1 = pg + do
    ql, dql = leakage_flow(p1, k)
    qr, dqr = relief_flow(p1, k)
    q, dq = 0.0, 0.0
    if k.subtract_control != 0.0:
        if k.chamber != 0.0:
            q, dq = restrictor_flow_signed(p1 - p2, k)
        elif h > 0.0:
            q, dq = _split_slope(p1, area_v, kv, k)
    return qf + q + ql + qr - qp, 1.0 + (dq + dql + dqr) * ddo, p1


def _gallery_residual(qf, p, k):
    """(F, dF/dQ_in) of _gallery_balance; p = (Q_p, P_g, P2, h, window area, K)."""
    qp, pg, p2, h, area_v, kv = p
    f, d, _ = _gallery_balance(qf, qp, pg, p2, h, area_v, kv, k)
    return f, d


def gallery_inflow(qp, pg, p2, h, k):
    """(Q_in, Q_c, dP_orifice, P1): the pump outlet at a given gallery pressure P_g (row 8c).

    The outlet node has no volume: Q_p = Q_in + Q_c + Q_leak + Q_relief with every term but Q_in a
    function of P1 = P_g + dP_OFCA(Q_in), solved for the OFCA's flow Q_in into the gallery volume.
    Q_c is the control flow: the split of eqs 2.11-2.13 at P1 (chamber off; 0 with the window
    shut) or the restrictor's flow at P1 - P2 (chamber on, P2 its state ``p2``).  P1 rises with
    Q_in and every loss with P1, so F = Q_in + Q_c + Q_leak + Q_relief - Q_p rises with slope >= 1:
    F(q - F(q)) has the other sign of F(q), which brackets the root after one evaluation, and a
    bracketed Newton iteration finds it.  dP_orifice is P1 - P2 (chamber on) or the split's.
    """
    area_v, kv = window(h, k) if (h > 0.0 and k.chamber == 0.0) else (0.0, 0.0)
    qf = qp
    f, d, p1 = _gallery_balance(qf, qp, pg, p2, h, area_v, kv, k)
    if f != 0.0:
        tol = 1e-15 * max(abs(qp), abs(f), 1e-300)
        # slope >= 1: |Q_in - root| <= |F|, so a residual at round-off is the root (ftol)
        qf = safeguarded_newton(5, (qp, pg, p2, h, area_v, kv), k, qf, min(qf, qf - f), max(qf, qf - f), 100, tol,
                                root_stop=False, ftol=tol)
        f, d, p1 = _gallery_balance(qf, qp, pg, p2, h, area_v, kv, k)
    if k.chamber != 0.0:
        qc, _ = restrictor_flow_signed(p1 - p2, k)
        return qf, qc, p1 - p2, p1
    if h <= 0.0:
        return qf, 0.0, 0.0, p1
    qc, dpo = _split_window(p1, area_v, kv, k)
    return qf, qc, dpo, p1


def gallery_point(n_rpm, x_s, x_r, p2, pg, table, k):
    """(Q_p, Q_c, Q_w, Q_in, Q_e, P1, dP_o, h, e) at speed, positions, gallery pressure P_g and (chamber
    on) spring-chamber pressure P2: Q_w the window's flow (the split's Q_c with the chamber off)."""
    e = k.e_max - x_r
    qp = displacement(e, table, k) * k.speed_ratio * n_rpm / 60.0
    h = valve_opening(x_s, k)
    qf, qc, dpo, p1 = gallery_inflow(qp, pg, p2, h, k)
    qw = window_flow(p2, h, k) if k.chamber != 0.0 else qc
    return qp, qc, qw, qf, engine_flow(pg, k), p1, dpo, h, e


def gallery_rest_pressure(qp, h, p2, pg, k):
    """P_g [Pa] at which the gallery volume rests (dP_g/dt = 0) for pump flow Q_p and opening h, given
    the algebraic model's P_g there (row 6): that P_g where it is above 0 gauge (the OFCA then passes
    what the engine draws, the algebraic balance), else the point of the floor band of row 8b where
    the draw equals the OFCA's flow Q_in (bisection on the band's cubic, a few fixed-point steps
    outside it: Q_in hardly depends on P_g there)."""
    if pg > 0.0 or k.g0 >= 0.0:
        return pg
    q0 = _gallery_law_flow(0.0, k)
    p = 0.0
    for _ in range(8):
        qf, qc, dpo, p1 = gallery_inflow(qp, p, p2, h, k)
        lo, hi = 0.0, 1.0
        if qf >= q0:
            lo = 1.0
        elif qf > 0.0:
            for _ in range(60):
                u = 0.5 * (lo + hi)
                if _gallery_band_flow(u, k) < qf:
                    lo = u
                else:
                    hi = u
        p = (lo - 1.0) * k.floor_band
    return p


def gallery_pressure_rate(qf, qe, k):
    """dP_g/dt = K / V_g (Q_in - Q_e) [Pa/s] (row 8a: continuity of the gallery volume)."""
    return k.beta_g / k.v_g * (qf - qe)


def static_forces_gallery(n_rpm, x_s, x_r, p2, pg, table, k):
    """Net spool and ring forces at zero velocity [N] with the gallery pressure P_g a state (eqs 2.6, 2.1):
    the spool reads P_g, the ring P1 of the outlet's balance and P2 (the state, or the split's)."""
    qp, qc, qw, qf, qe, p1, dpo, h, e = gallery_point(n_rpm, x_s, x_r, p2, pg, table, k)
    return spool_force(pg, x_s, 0.0, k), ring_force(p1, p2 if k.chamber != 0.0 else p1 - dpo, x_r, 0.0, k)


def rhs_gallery(n_rpm, x_s, v_s, x_r, v_r, p2, pg, held_s, held_r, table, k):
    """(dx_s, dv_s, dx_r, dv_r, dP2, dP_g): eqs 2.6, 2.1, the chamber's continuity (row 16a; 0 with the
    chamber off, where P2 is the split's) and the gallery volume's (row 8a)."""
    qp, qc, qw, qf, qe, p1, dpo, h, e = gallery_point(n_rpm, x_s, x_r, p2, pg, table, k)
    chamber = k.chamber != 0.0
    if held_s:
        d0, d1 = 0.0, 0.0
    else:
        d0, d1 = v_s, spool_force(pg, x_s, v_s, k) / k.m_s
    if held_r:
        d2, d3 = 0.0, 0.0
    else:
        d2, d3 = v_r, ring_force(p1, p2 if chamber else p1 - dpo, x_r, v_r, k) / k.m_r
    d4 = chamber_pressure_rate(qc, qw, x_r, 0.0 if held_r else v_r, k) if chamber else 0.0
    return d0, d1, d2, d3, d4, gallery_pressure_rate(qf, qe, k)


def frame_point_gallery(n_rpm, x_s, x_r, p2, pg, table, k):
    """frame_point with the state P_g (and P2 with the chamber on): the engine flow is the engine's draw
    Q_e(P_g), the gallery's inflow the OFCA's flow Q_in, the outlet pressure that of the outlet's balance."""
    qp, qc, qw, qf, qe, p1, dpo, h, e = gallery_point(n_rpm, x_s, x_r, p2, pg, table, k)
    if k.chamber != 0.0:
        v, ratio = window_velocity(qw, h, p2, k)
    else:
        v, ratio = window_velocity(qc, h, p1 - dpo, k)
    ql, qr, eta, nu = _loss_outputs(qp, p1, k)
    return qp, qc, qe, pg, p1, dpo, h, e, v, ratio, ql, qr, eta, nu, qf

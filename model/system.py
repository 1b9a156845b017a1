"""The coupled system: state vector, algebraic operating point, right-hand side and output frame.

State ``y = [x_s, v_s, x_r, v_r]``: spool position/velocity and ring position/velocity [m, m/s];
with ``chamber.compressible`` a fifth state, the spring-chamber pressure P2 [Pa], and with
``gallery.volume`` a last one, the gallery pressure P_g [Pa] (:attr:`PumpSystem.n_states`, 4 to 6:
``[x_s, v_s, x_r, v_r, (P2), (P_g)]``).  Given the engine speed and the two positions (and P2, P_g),
every other variable follows algebraically
(:meth:`PumpSystem.operating_point`); the control flow that leaves through the spool hole is
taken out of the engine flow (docs/model.md, "Equations") and that small loop is solved by Newton's
method.  Every equation is evaluated by :mod:`model.kernels`, the one implementation.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import pandas as pd

from . import kernels
from .compiled.points import frame_points
from .constants import constants
from .geometry import displacement_table
from .names import OUTPUT_UNITS, STATE_NAMES
from .params import Pump
from .stops import release_margin

__all__ = ["PumpSystem", "OperatingPoint", "operating_points", "output_frame", "STATE_NAMES", "BODY_STATES",
           "OUTPUT_UNITS"]

# (position, velocity) indices in the state of each body (spool, ring): the states a stop holds
BODY_STATES = ((0, 1), (2, 3))


@dataclass(frozen=True)
class OperatingPoint:
    """Algebraic variables at given speed and positions (all SI, arrays or floats)."""

    engine_speed_rpm: np.ndarray
    pump_flow_m3s: np.ndarray
    engine_flow_m3s: np.ndarray
    control_flow_m3s: np.ndarray
    gallery_pressure_pa: np.ndarray
    outlet_pressure_pa: np.ndarray
    spring_chamber_pressure_pa: np.ndarray
    orifice_dp_pa: np.ndarray
    valve_opening_m: np.ndarray
    eccentricity_m: np.ndarray
    valve_window_velocity_ms: np.ndarray
    valve_window_bernoulli_ratio: np.ndarray
    leakage_flow_m3s: np.ndarray
    relief_flow_m3s: np.ndarray
    volumetric_efficiency: np.ndarray
    oil_viscosity_m2s: np.ndarray
    gallery_inflow_m3s: np.ndarray

    @property
    def drive_power_w(self):
        """Hydraulic drive power P1 Q_pump [W] (docs/model.md, "Equations")."""
        return self.outlet_pressure_pa * self.pump_flow_m3s


class PumpSystem:
    """Right-hand side and outputs of the thesis model for one pump (tables built once).

    ``temperature_varies``: the oil temperature follows the scenario's profile; the solvers then
    evaluate the kernels on :meth:`at_temperature` of each instant (the pump's oil must be given by
    temperature, ``oil.temperature_c``).
    """

    def __init__(self, pump: Pump, temperature_varies: bool = False):
        self.pump = pump
        self.temperature_varies = bool(temperature_varies)
        self.displacement = displacement_table(pump.geometry)
        self.lower = np.array([0.0, 0.0])
        self.upper = np.array([pump.spool_stroke, pump.geometry.max_eccentricity])
        self.mass = np.array([pump.spool.mass, pump.ring.mass])
        self.damping = np.array([pump.spool_damping, pump.ring_damping])
        # [N] by which a held body's force must point away from its stop to release it (both solvers)
        self.release_margin = np.array([release_margin(pump.spool.spring_rate, self.upper[0]),
                                        release_margin(pump.ring.spring_rate, self.upper[1])])
        self.constants = constants(pump, len(self.displacement.eccentricity_m), self.temperature_varies)
        self._float_constants: tuple | None = None    # (constants, their float copy): float_constants
        self.table = [float(d) for d in self.displacement.displacement_m3]  # fast scalar indexing
        self.chamber = bool(pump.chamber.compressible)
        self.gallery = pump.gallery.volume is not None
        self.n_states = 4 + int(self.chamber) + int(self.gallery)
        # where P2 and P_g sit in the state vector (None: algebraic)
        self.p2_index = 4 if self.chamber else None
        self.pg_index = 4 + int(self.chamber) if self.gallery else None

    @property
    def float_constants(self) -> kernels.Constants:
        """:attr:`constants` with every value a float, as the compiled kernels take them (one
        compiled signature for every pump); built once per constants object (a steady run asks
        five times, a dynamic run three)."""
        cached = self._float_constants
        if cached is None or cached[0] is not self.constants:
            cached = (self.constants, kernels.Constants(*(float(v) for v in self.constants)))
            self._float_constants = cached
        return cached[1]

    def initial_state(self, engine_speed_rpm, temperature_c=None) -> np.ndarray:
        """At rest, spool shut, ring at maximum eccentricity; P2 (a state with the chamber on) at the
        algebraic split of that point (eq 16: P1 with the window shut) and P_g (a state with the
        gallery volume) at the volume's rest point there (kernels.gallery_rest_pressure: the gallery
        law's pressure, or within the floor band while the pump delivers less than the engine takes at
        0 gauge), with the oil at ``temperature_c`` [degC] where its temperature varies: the circuit
        at rest with the first instant's pump flow."""
        y = np.zeros(self.n_states)
        if self.chamber or self.gallery:
            k = self.constants
            if self.temperature_varies and temperature_c is not None:
                k = kernels.at_temperature(float(temperature_c), k)
            qp, qc, qe, pg, p1, dpo, h, e = kernels.operating_point(float(engine_speed_rpm), 0.0, 0.0, self.table, k)
            if self.chamber:
                y[self.p2_index] = p1 - dpo
            if self.gallery:
                y[self.pg_index] = kernels.gallery_rest_pressure(qp, h, y[4] if self.chamber else 0.0, pg, k)
        return y

    def pressure_states(self, states):
        """(P2, P_g) columns of state rows (n x n_states), each None where that pressure is algebraic."""
        states = np.asarray(states, dtype=float)
        p2 = states[..., self.p2_index] if self.chamber else None
        pg = states[..., self.pg_index] if self.gallery else None
        return p2, pg

    def at_temperature(self, temperature_c: float) -> "PumpSystem":
        """This system with the oil at ``temperature_c`` [degC] (kernels.at_temperature): what the
        reference solver evaluates at each instant of a varying temperature."""
        other = copy.copy(self)
        other.constants = kernels.at_temperature(float(temperature_c), self.constants)
        other.temperature_varies = False
        return other

    # -- algebraic part -------------------------------------------------------------------
    def operating_point(self, engine_speed_rpm, spool_position_m, ring_position_m,
                        chamber_pressure_pa=None, temperature_c=None, gallery_pressure_pa=None) -> OperatingPoint:
        """The algebraic variables at speeds and positions (arrays broadcast; kernels.frame_point).

        ``chamber_pressure_pa``: P2 where it is a state (chamber on; kernels.frame_point_chamber);
        ``gallery_pressure_pa``: P_g where it is a state (gallery volume; kernels.frame_point_gallery).
        A system with such states takes them all, or none: the algebraic split and gallery law
        (statics, and every point of a system without them).
        ``temperature_c`` [degC] per point where the oil temperature varies.
        """
        n, x_s, x_r, p2, pg = np.broadcast_arrays(
            np.asarray(engine_speed_rpm, dtype=float), np.asarray(spool_position_m, dtype=float),
            np.asarray(ring_position_m, dtype=float),
            np.asarray(0.0 if chamber_pressure_pa is None else chamber_pressure_pa, dtype=float),
            np.asarray(0.0 if gallery_pressure_pa is None else gallery_pressure_pa, dtype=float))
        given = ((chamber_pressure_pa is not None) if self.chamber else None,
                 (gallery_pressure_pa is not None) if self.gallery else None)
        with_states = any(g for g in given if g is not None)
        if with_states and not all(g for g in given if g is not None):
            raise ValueError("operating_point: give every pressure that is a state (P2 with the chamber, "
                             "P_g with the gallery volume), or none")
        states = np.zeros((n.size, self.n_states if with_states else 4))
        states[:, 0], states[:, 2] = x_s.ravel(), x_r.ravel()
        if with_states and self.chamber:
            states[:, self.p2_index] = p2.ravel()
        if with_states and self.gallery:
            states[:, self.pg_index] = pg.ravel()
        temps = None if temperature_c is None else np.broadcast_to(np.asarray(temperature_c, dtype=float),
                                                                    n.shape).ravel()
        op = operating_points(self, n.ravel(), states, temps)
        if n.shape == (n.size,):
            return op
        return OperatingPoint(**{f: getattr(op, f).reshape(n.shape)[()] for f in OperatingPoint.__dataclass_fields__})

    # -- forces and right-hand side (scalar kernels; see model/kernels.py) -----------------
    def static_forces(self, engine_speed_rpm, spool_position_m, ring_position_m):
        """Net spool and ring forces at zero velocity [N]: (F_s, F_r) (eqs 2.6, 2.1)."""
        return kernels.static_forces(float(engine_speed_rpm), float(spool_position_m), float(ring_position_m),
                                     self.table, self.constants)

    def static_forces_y(self, engine_speed_rpm, y):
        """(F_s, F_r) [N] at zero velocity for a state vector y (its P2 and P_g where they are states)."""
        if self.gallery:
            return kernels.static_forces_gallery(float(engine_speed_rpm), float(y[0]), float(y[2]),
                                                 float(y[4]) if self.chamber else 0.0, float(y[self.pg_index]),
                                                 self.table, self.constants)
        if self.chamber:
            return kernels.static_forces_chamber(float(engine_speed_rpm), float(y[0]), float(y[2]), float(y[4]),
                                                 self.table, self.constants)
        return self.static_forces(engine_speed_rpm, y[0], y[2])

    def rhs(self, engine_speed_rpm, y, stopped=(False, False)):
        """dy/dt for state y at a speed; a body held at a stop has zero velocity and acceleration."""
        if self.gallery:
            d = kernels.rhs_gallery(float(engine_speed_rpm), float(y[0]), float(y[1]), float(y[2]), float(y[3]),
                                    float(y[4]) if self.chamber else 0.0, float(y[self.pg_index]), stopped[0],
                                    stopped[1], self.table, self.constants)
            return np.array(d if self.chamber else d[:4] + d[5:])
        if self.chamber:
            return np.array(kernels.rhs_chamber(float(engine_speed_rpm), float(y[0]), float(y[1]), float(y[2]),
                                                float(y[3]), float(y[4]), stopped[0], stopped[1], self.table,
                                                self.constants))
        return np.array(kernels.rhs(float(engine_speed_rpm), float(y[0]), float(y[1]), float(y[2]), float(y[3]),
                                    stopped[0], stopped[1], self.table, self.constants))


def operating_points(system: PumpSystem, engine_speed_rpm, states, temperature_c=None) -> OperatingPoint:
    """The operating point of each row of states (n x 4): :func:`kernels.frame_point`, compiled, in a loop.

    The one way arrays of outputs are computed (the output frame of both solvers, the steady
    curves, the metrics' dense samples), so they are the integrated equations themselves.  Rows
    of the system's n_states > 4 states carry P2 (chamber on: :func:`kernels.frame_point_chamber`,
    and the spring-chamber pressure is that state) and/or P_g (gallery volume:
    :func:`kernels.frame_point_gallery`, and the gallery pressure is that state); rows of 4 give
    the algebraic point.
    ``temperature_c``: the oil temperature of each row [degC], needed when the system's oil
    temperature varies (PumpSystem(..., temperature_varies=True)).
    """
    states = np.asarray(states, dtype=float)
    full = states.ndim == 2 and states.shape[-1] == system.n_states > 4
    width = system.n_states if full else 4
    states = np.ascontiguousarray(states.reshape(-1, width))
    speed = np.array(np.broadcast_to(np.asarray(engine_speed_rpm, dtype=float), (len(states),)))
    if system.temperature_varies and temperature_c is None:
        raise ValueError("operating_points: the oil temperature varies; give temperature_c of each row")
    temps = np.array(np.broadcast_to(np.asarray(0.0 if temperature_c is None else temperature_c, dtype=float),
                                     (len(states),)))
    r = frame_points(system.float_constants, np.asarray(system.table, dtype=float), speed, states, temps)
    qp, qc, qe, pg, p1, dpo, h, e, v, ratio, ql, qr, eta, nu, qf = r.T
    return OperatingPoint(engine_speed_rpm=speed, pump_flow_m3s=qp, engine_flow_m3s=qe, control_flow_m3s=qc,
                          gallery_pressure_pa=pg, outlet_pressure_pa=p1,
                          spring_chamber_pressure_pa=states[:, 4].copy() if full and system.chamber else p1 - dpo,
                          orifice_dp_pa=dpo, valve_opening_m=h, eccentricity_m=e,
                          valve_window_velocity_ms=v, valve_window_bernoulli_ratio=ratio, leakage_flow_m3s=ql,
                          relief_flow_m3s=qr, volumetric_efficiency=eta, oil_viscosity_m2s=nu,
                          gallery_inflow_m3s=qf)




def output_frame(system: PumpSystem, time_s, engine_speed_rpm, states,
                 operating_point: OperatingPoint | None = None, temperature_c=None) -> "pd.DataFrame":
    """The time-series columns of docs/model.md ("Outputs and metrics") from states (n x 4, or n x n_states
    with the chamber's P2 and the gallery's P_g) at the given speeds (SI + pu).

    Two more columns show where the valve-window law holds: ``valve_window_velocity_ms``, the
    mean velocity Q_c / A(h) in the uncovered window [m/s], and ``valve_window_bernoulli_ratio``,
    its ratio to the Bernoulli limit sqrt(2 dP_valve / rho) (> 1 is outside any real flow; see
    :func:`model.kernels.window_velocity`).

    ``operating_point``: the states' operating points if the caller has them already (they carry
    the speeds: ``engine_speed_rpm`` may then be None).  ``temperature_c``: the oil temperature of
    each row where it varies.  Leakage, relief flow, volumetric efficiency, the oil's viscosity and the
    gallery's inflow close the table (docs/model.md, "Outputs and metrics").
    """
    states = np.atleast_2d(np.asarray(states, dtype=float))
    pump = system.pump
    if operating_point is None:
        p2, pg = system.pressure_states(states) if states.shape[1] > 4 else (None, None)
        op = system.operating_point(np.asarray(engine_speed_rpm, dtype=float), states[:, 0], states[:, 2],
                                    p2, temperature_c=temperature_c, gallery_pressure_pa=pg)
    else:
        op = operating_point
    pu_p, pu_q = pump.per_unit.pressure, pump.per_unit.flow
    cols = {
        "time_s": np.full(len(states), np.nan) if time_s is None else np.asarray(time_s, dtype=float),
        "engine_speed_rpm": op.engine_speed_rpm,
        "pump_flow_m3s": op.pump_flow_m3s, "engine_flow_m3s": op.engine_flow_m3s,
        "control_flow_m3s": op.control_flow_m3s, "gallery_pressure_pa": op.gallery_pressure_pa,
        "outlet_pressure_pa": op.outlet_pressure_pa, "spring_chamber_pressure_pa": op.spring_chamber_pressure_pa,
        "orifice_dp_pa": op.orifice_dp_pa, "spool_position_m": states[:, 0], "valve_opening_m": op.valve_opening_m,
        "ring_position_m": states[:, 2], "eccentricity_m": op.eccentricity_m, "drive_power_w": op.drive_power_w,
        "gallery_pressure_pu": op.gallery_pressure_pa / pu_p, "outlet_pressure_pu": op.outlet_pressure_pa / pu_p,
        "pump_flow_pu": op.pump_flow_m3s / pu_q, "engine_flow_pu": op.engine_flow_m3s / pu_q,
        "eccentricity_pu": op.eccentricity_m / pump.geometry.max_eccentricity,
        "valve_opening_pu": op.valve_opening_m / pump.valve.hole_diameter,
    }
    # the window law's validity: mean velocity Q / A and its ratio to sqrt(2 dP_valve / rho)
    cols["valve_window_velocity_ms"] = op.valve_window_velocity_ms
    cols["valve_window_bernoulli_ratio"] = op.valve_window_bernoulli_ratio
    for name in ("leakage_flow_m3s", "relief_flow_m3s", "volumetric_efficiency", "oil_viscosity_m2s",
                 "gallery_inflow_m3s"):
        cols[name] = getattr(op, name)
    # one 2-D block: a frame of 20 separate columns would be consolidated again by pandas, each run
    block = np.empty((len(states), len(cols)), order="F")   # column-major: each column contiguous
    for j, v in enumerate(cols.values()):
        block[:, j] = v
    return pd.DataFrame(block, columns=list(cols), copy=False)

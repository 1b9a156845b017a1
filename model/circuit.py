"""Engine gallery and oil-filter-cooler (OFCA) pressure characteristics (thesis Figs 2.5, 2.7)."""
from __future__ import annotations

import numpy as np

from .params import Circuit

__all__ = ["gallery_pressure", "ofca_pressure_drop", "outlet_pressure", "outlet_pressure_slope"]


def _poly(coefficients, q):
    """c0 + c1 q + c2 q^2 + ... (Horner)."""
    out = np.zeros_like(np.asarray(q, dtype=float))
    for c in reversed(coefficients):
        out = out * q + c
    return out


def _dpoly(coefficients, q):
    out = np.zeros_like(np.asarray(q, dtype=float))
    for i in range(len(coefficients) - 1, 0, -1):
        out = out * q + i * coefficients[i]
    return out


def gallery_pressure(engine_flow_m3s, circuit: Circuit):
    """Main gallery pressure P_g = max(0, poly(Q_engine)) [Pa] (lube-survey fit, Fig 2.5)."""
    return np.maximum(0.0, _poly(circuit.gallery_coefficients, engine_flow_m3s))


def ofca_pressure_drop(engine_flow_m3s, circuit: Circuit):
    """OFCA pressure drop dP = poly(Q_engine) [Pa] (rig fit, Fig 2.7; quadratic in the thesis)."""
    return _poly(circuit.ofca_coefficients, engine_flow_m3s)


def outlet_pressure(engine_flow_m3s, circuit: Circuit):
    """Pump outlet pressure P1 = P_g + dP_ofca [Pa]."""
    return gallery_pressure(engine_flow_m3s, circuit) + ofca_pressure_drop(engine_flow_m3s, circuit)


def outlet_pressure_slope(engine_flow_m3s, circuit: Circuit):
    """dP1/dQ_engine [Pa s/m3] (used by the control-flow Newton solve)."""
    q = np.asarray(engine_flow_m3s, dtype=float)
    g = np.where(_poly(circuit.gallery_coefficients, q) > 0.0, _dpoly(circuit.gallery_coefficients, q), 0.0)
    return g + _dpoly(circuit.ofca_coefficients, q)

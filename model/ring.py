"""Control ring force balance (thesis eq 2.1)."""
from __future__ import annotations

import numpy as np

from .params import Pump

__all__ = ["ring_force", "eccentricity"]


def ring_force(outlet_pressure_pa, spring_chamber_pressure_pa, ring_position_m, ring_velocity_ms, pump: Pump):
    """Net force on the ring towards the spring [N] (eq 2.1).

    F = P1 A1 - P2 A2 - k_r (x_r0 + x_r) - b_r v_r; the preload is k_r x_r0. x_r = 0 is the
    maximum-eccentricity stop.
    """
    r = pump.ring
    return (np.asarray(outlet_pressure_pa) * r.pilot_area - np.asarray(spring_chamber_pressure_pa) * r.spring_area
            - r.spring_rate * (r.precompression + np.asarray(ring_position_m))
            - pump.ring_damping * np.asarray(ring_velocity_ms))


def eccentricity(ring_position_m, pump: Pump):
    """e = e_max - x_r [m]."""
    return pump.geometry.max_eccentricity - np.asarray(ring_position_m)

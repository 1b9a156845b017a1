"""Kinematic pump flow from rotor/ring geometry and eccentricity (thesis §2.2, eqs 2.2-2.5).

References
----------
.. [1] E. Celebi, "Modeling and simulation of variable displacement vane pump in diesel engine
   lubrication system", M.Sc. thesis, Istanbul Technical University, 2013.
"""
from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np

from . import kernels
from .params import Geometry

__all__ = ["ring_distance", "ring_distance_cosine_law", "chamber_area", "displacement_integrated",
           "displacement_closed_form", "DisplacementTable", "displacement_table"]


def ring_distance(theta, eccentricity_m, ring_radius_m):
    """Distance from the rotor centre to the ring, rho(theta) [m] (eq 2.2).

    rho = e cos(theta) + sqrt(R^2 - e^2 sin^2(theta)); theta measured from the direction of
    the eccentricity. This is the triangle of eq 2.2 [1]_ solved for the side opposite the ring
    centre.
    """
    theta = np.asarray(theta, dtype=float)
    e = np.asarray(eccentricity_m, dtype=float)
    return e * np.cos(theta) + np.sqrt(ring_radius_m ** 2 - (e * np.sin(theta)) ** 2)


def ring_distance_cosine_law(theta, eccentricity_m, ring_radius_m):
    """The thesis' printed form of eq 2.2 [m], with its own angle convention.

    rho^2 = R^2 + e^2 - 2 R e cos(theta - asin(e sin(theta) / R)): the law of cosines in the
    triangle rotor centre / ring centre / vane tip, with theta measured from the side opposite
    the eccentricity.  Hence ``ring_distance_cosine_law(theta) == ring_distance(pi - theta)``.
    """
    theta = np.asarray(theta, dtype=float)
    phi = theta - np.arcsin(eccentricity_m * np.sin(theta) / ring_radius_m)
    return np.sqrt(ring_radius_m ** 2 + eccentricity_m ** 2
                   - 2.0 * ring_radius_m * eccentricity_m * np.cos(phi))


def chamber_area(centre_angle, eccentricity_m, geom: Geometry, n_steps: int = 400):
    """Area between two adjacent vanes whose mid-line is at ``centre_angle`` [m2] (eq 2.3).

    Discretised integration of 1/2 (rho^2 - r^2) dtheta over one pitch 2 pi / z (midpoint rule
    with ``n_steps`` slices, as the thesis' sum), minus the half vane thickness of each bounding
    vane over its exposed length rho - r.
    """
    centre = np.asarray(centre_angle, dtype=float)[..., None]
    pitch = 2.0 * np.pi / geom.vanes
    frac = (np.arange(n_steps) + 0.5) / n_steps - 0.5
    theta = centre + pitch * frac
    rho = ring_distance(theta, eccentricity_m, geom.ring_radius)
    swept = 0.5 * np.sum(rho ** 2 - geom.rotor_radius ** 2, axis=-1) * (pitch / n_steps)
    edges = ring_distance(centre + np.array([-0.5, 0.5]) * pitch, eccentricity_m, geom.ring_radius)
    vanes = 0.5 * geom.vane_thickness * np.sum(edges - geom.rotor_radius, axis=-1)
    return swept - vanes


def displacement_integrated(eccentricity_m, geom: Geometry, n_steps: int = 400):
    """Displacement per revolution D(e) = z H (A_max - A_min) [m3/rev] by eq 2.3 integration.

    The chamber is largest with its mid-line on the eccentricity direction and smallest opposite;
    the difference is what each chamber delivers per revolution (the thesis' "subtract the
    portion carried back", replacing eq 2.5; see docs/model.md, "Equations").
    """
    e = np.atleast_1d(np.asarray(eccentricity_m, dtype=float))
    a_max = chamber_area(0.0, e[:, None], geom, n_steps)
    a_min = chamber_area(np.pi, e[:, None], geom, n_steps)
    out = geom.vanes * geom.height * (a_max - a_min)
    return out if np.ndim(eccentricity_m) else float(out[0])


def displacement_closed_form(eccentricity_m, geom: Geometry):
    """D = 2 z e H [2 R sin(pi/z) - t cos(pi/z)] [m3/rev] (first order in e/R; docs/model.md, "Equations")."""
    z = geom.vanes
    return 2.0 * z * np.asarray(eccentricity_m) * geom.height * (
        2.0 * geom.ring_radius * np.sin(np.pi / z) - geom.vane_thickness * np.cos(np.pi / z))


class DisplacementTable:
    """D(e) tabulated once per pump by :func:`displacement_integrated`, linear in between."""

    def __init__(self, geom: Geometry, n_points: int = 129, n_steps: int = 400):
        self.eccentricity_m = np.linspace(0.0, geom.max_eccentricity, n_points)
        self.displacement_m3 = displacement_integrated(self.eccentricity_m, geom, n_steps)

    def __call__(self, eccentricity_m):
        """D(e) [m3/rev] by ``kernels.displacement``: the one interpolation of the table, the one
        the integrators evaluate (scalar in, float out; arrays elementwise)."""
        spacing = _Spacing(self.eccentricity_m[-1] / (len(self.eccentricity_m) - 1))
        table = self.displacement_m3
        values = [kernels.displacement(float(e), table, spacing) for e in np.ravel(eccentricity_m)]
        return float(values[0]) if np.ndim(eccentricity_m) == 0 else np.reshape(values, np.shape(eccentricity_m))


class _Spacing(NamedTuple):
    """The one field of kernels.Constants that kernels.displacement reads."""

    de_table: float


@lru_cache(maxsize=64)
def displacement_table(geometry: Geometry) -> DisplacementTable:
    """One table per geometry: the runs of a study that vary only the control side share it."""
    table = DisplacementTable(geometry)
    table.eccentricity_m.flags.writeable = table.displacement_m3.flags.writeable = False
    return table

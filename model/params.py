"""Pump parameters: frozen, typed dataclasses per component, checked on creation.

A pump file (``configs/pumps/*.yaml``) has one section per component (the reference set and where
its values come from: ``docs/model.md``, "Calibration to the thesis"), all values in SI.
:func:`load_pump` reads one safely (numbers such as
``4.566e8`` that YAML 1.1 leaves as strings are converted and validated explicitly) and every
problem is reported as one :class:`ParameterError` naming the file, the dotted key, the value
and what is allowed.  Variations are made with :func:`with_overrides`, never by mutation.
"""
from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from .kernels import oil_density, walther_viscosity

__all__ = [
    "ParameterError", "Geometry", "Oil", "Circuit", "Spool", "Valve", "Orifice", "Ring",
    "PerUnit", "Leakage", "Relief", "Chamber", "Gallery", "Pump", "FLOW_LAWS", "CD_MODELS", "pump_from_dict", "load_pump", "with_overrides",
    "get_value", "numeric_keys", "to_dict", "section_dict", "unit_of",
]

FLOW_LAWS = ("poiseuille", "orifice", "combined")
CD_MODELS = ("constant", "wuest")


class ParameterError(ValueError):
    """A parameter is missing, unknown, non-numeric or outside its physical range."""

    def __init__(self, key: str, message: str, source: str | None = None):
        self.key, self.source, self.detail = key, source, message
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{key}: {message}")

    def in_file(self, source: str) -> "ParameterError":
        return ParameterError(self.key, self.detail, source)


# The upper bounds of the fields are physically generous on purpose (any oil pump, a scooter's to a
# ship's: metres, tonnes, 1e9 N/m springs): they refuse a slip of the keyboard such as 1e30, not an
# unusual design, whose validity the model's warnings judge (model.simulate.WARNINGS).
def _num(lo=None, hi=None, *, lo_open=False, hi_open=False, integer=False, optional=False,
         default=dataclasses.MISSING, unit=""):
    """Field with a numeric range used by :func:`_check`."""
    meta = dict(lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, integer=integer,
                optional=optional, unit=unit)
    return field(default=default, metadata=meta)


def _describe_range(m: Mapping[str, Any]) -> str:
    lo, hi = m["lo"], m["hi"]
    parts = []
    if lo is not None:
        parts.append(f"{'>' if m['lo_open'] else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"{'<' if m['hi_open'] else '<='} {hi:g}")
    kind = "an integer" if m["integer"] else "a number"
    rng = " and ".join(parts)
    unit = f" [{m['unit']}]" if m["unit"] else ""
    return f"{kind}{' ' + rng if rng else ''}{unit}" + (" or null" if m["optional"] else "")


def _coerce_number(key: str, value: Any, meta: Mapping[str, Any]):
    if value is None and meta["optional"]:
        return None
    if isinstance(value, bool) or value is None:
        raise ParameterError(key, f"got {value!r}; allowed: {_describe_range(meta)}")
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            raise ParameterError(key, f"got {value!r}, not a number; allowed: {_describe_range(meta)}") from None
    if not isinstance(value, (int, float)):
        raise ParameterError(key, f"got {value!r}, not a number; allowed: {_describe_range(meta)}")
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(key, f"got {value!r}; allowed: {_describe_range(meta)}")
    if meta["integer"]:
        if value != int(value):
            raise ParameterError(key, f"got {value!r}; allowed: {_describe_range(meta)}")
        value = int(value)
    lo, hi = meta["lo"], meta["hi"]
    bad_lo = lo is not None and (value <= lo if meta["lo_open"] else value < lo)
    bad_hi = hi is not None and (value >= hi if meta["hi_open"] else value > hi)
    if bad_lo or bad_hi:
        raise ParameterError(key, f"got {value:g}; allowed: {_describe_range(meta)}")
    return value


@functools.cache
def _checked_fields(cls: type) -> tuple[tuple[str, str, Mapping[str, Any]], ...]:
    """(name, dotted key, range) of each numeric field of a section class, worked out once (a
    study's expansion checks a section for each of its thousands of runs)."""
    return tuple((f.name, f"{cls._section}.{f.name}", f.metadata) for f in dataclasses.fields(cls) if "lo" in f.metadata)


class _Checked:
    """Mixin: coerce and range-check every numeric field on creation."""

    _section = ""

    def __post_init__(self):
        for name, key, meta in _checked_fields(type(self)):
            object.__setattr__(self, name, _coerce_number(key, getattr(self, name), meta))


@dataclass(frozen=True, kw_only=True)
class Geometry(_Checked):
    """Rotor, ring and vanes (Fig 2.4)."""

    _section = "geometry"
    ring_radius: float = _num(0.0, 1.0, lo_open=True, unit="m")
    rotor_radius: float = _num(0.0, 1.0, lo_open=True, unit="m")
    height: float = _num(0.0, 1.0, lo_open=True, unit="m")
    vanes: int = _num(2, 64, integer=True)
    vane_thickness: float = _num(0.0, 0.1, unit="m")
    max_eccentricity: float = _num(0.0, 0.5, lo_open=True, unit="m")
    speed_ratio: float = _num(0.0, 100.0, lo_open=True, default=1.0)
    # pump shaft speed up to which the inlet fills the chambers; the model has no inlet, so above
    # it it would go on regulating as if it did (model.steady.characteristic warns, simulate says so)
    max_speed_rpm: float = _num(0.0, 1e5, lo_open=True, default=6000.0, unit="rpm")

    def __post_init__(self):
        super().__post_init__()
        if self.rotor_radius + self.max_eccentricity >= self.ring_radius:
            raise ParameterError(
                "geometry.max_eccentricity",
                f"got {self.max_eccentricity:g}; rotor_radius + max_eccentricity must be < ring_radius "
                f"({self.rotor_radius:g} + {self.max_eccentricity:g} >= {self.ring_radius:g}); "
                f"allowed: < {self.ring_radius - self.rotor_radius:g} [m]")
        pitch = 2.0 * math.pi * self.rotor_radius / self.vanes
        if self.vane_thickness >= pitch:
            raise ParameterError("geometry.vane_thickness",
                                 f"got {self.vane_thickness:g}; allowed: < rotor pitch {pitch:g} [m]")


@dataclass(frozen=True, kw_only=True)
class Oil(_Checked):
    """Oil properties; with ``temperature_c`` set, nu(T) by Walther and rho(T) (docs/model.md, "Equations").

    Walther / ASTM D341: log10 log10(nu + 0.7) = A - B log10(T), nu in cSt, T in K (5W-30:
    A = 7.9999, B = 3.1077).  rho(T) = rho_15 (1 - 6.5e-4 (T - 15)) from ``density_15c``.  Give
    either ``density`` and ``kinematic_viscosity`` (at the operating temperature), or
    ``temperature_c`` and ``density_15c``: a ``density`` next to ``temperature_c`` is refused, since
    it would be used uncorrected at a temperature it was not measured at.
    """

    _section = "oil"
    density: float | None = _num(0.0, 3000.0, lo_open=True, optional=True, default=None, unit="kg/m3")
    kinematic_viscosity: float | None = _num(0.0, 1.0, lo_open=True, optional=True, default=None, unit="m2/s")
    bulk_modulus: float = _num(0.0, 1e12, lo_open=True, default=1.0e9, unit="Pa")
    temperature_c: float | None = _num(-40.0, 200.0, optional=True, default=None, unit="degC")
    walther_a: float = _num(0.0, 100.0, lo_open=True, default=7.9999)
    walther_b: float = _num(0.0, 100.0, lo_open=True, default=3.1077)
    density_15c: float | None = _num(0.0, 3000.0, lo_open=True, optional=True, default=None, unit="kg/m3")

    def __post_init__(self):
        super().__post_init__()
        if self.temperature_c is None:
            for key in ("density", "kinematic_viscosity"):
                if getattr(self, key) is None:
                    raise ParameterError(f"oil.{key}", "missing; allowed: a number > 0 (or set oil.temperature_c)")
            return
        if self.kinematic_viscosity is not None:
            raise ParameterError("oil.kinematic_viscosity", f"got {self.kinematic_viscosity:g} together with "
                                 "oil.temperature_c; allowed: one of the two (null this one)")
        if self.density is not None:
            raise ParameterError("oil.density", f"got {self.density:g} together with oil.temperature_c; allowed: "
                                 "oil.density_15c (the 15 C density, corrected to oil.temperature_c) instead "
                                 "(null this one)")
        if self.density_15c is None:
            raise ParameterError("oil.density_15c", "missing; allowed: a number > 0 [kg/m3] (the 15 C density) "
                                 "with oil.temperature_c")

    @property
    def density_kgm3(self) -> float:
        """rho [kg/m3] at the oil temperature (the linear rho(T) above when temperature_c is set)."""
        if self.temperature_c is not None:
            return self.density_at(self.temperature_c)
        return self.density

    @property
    def viscosity_m2s(self) -> float:
        """nu [m2/s]: given, or Walther's nu(T)."""
        if self.temperature_c is None:
            return self.kinematic_viscosity
        return self.viscosity_at(self.temperature_c)

    @property
    def follows_temperature(self) -> bool:
        """Whether nu and rho are laws of the temperature (Walther, linear rho(T)), not fixed values."""
        return self.temperature_c is not None

    def viscosity_at(self, temperature_c: float) -> float:
        """nu [m2/s] at a temperature by Walther's equation (kernels.walther_viscosity)."""
        return walther_viscosity(float(temperature_c), self.walther_a, self.walther_b)

    def density_at(self, temperature_c: float) -> float:
        """rho [kg/m3] at a temperature, rho_15 (1 - 6.5e-4 (T - 15 C)) (kernels.oil_density)."""
        return oil_density(float(temperature_c), self.density_15c)

    @property
    def dynamic_viscosity(self) -> float:
        """mu = nu * rho [Pa s]."""
        return self.viscosity_m2s * self.density_kgm3


# the circuit polynomials the kernels evaluate: c0 + c1 Q + c2 Q^2 + c3 Q^3 at most
MAX_COEFFICIENTS = 4


def _coefficients(key: str, value: Any, n_min: int) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or not n_min <= len(value) <= MAX_COEFFICIENTS:
        raise ParameterError(key, f"got {value!r}; allowed: a list of {n_min} to {MAX_COEFFICIENTS} numbers "
                                  f"(c0, c1, ...: polynomials up to degree {MAX_COEFFICIENTS - 1})")
    meta = dict(lo=None, hi=None, lo_open=False, hi_open=False, integer=False, optional=False, unit="")
    return tuple(_coerce_number(f"{key}[{i}]", v, meta) for i, v in enumerate(value))


@dataclass(frozen=True, kw_only=True)
class Circuit:
    """Engine gallery (Fig 2.5) and OFCA (Fig 2.7) characteristics, polynomials in Q [m3/s]."""

    gallery_coefficients: tuple[float, ...]
    ofca_coefficients: tuple[float, ...]
    control_flow_to_engine: bool = True
    # the oil temperature at which both laws were measured; set, they follow the oil: the linear
    # (laminar) term scales with mu(T)/mu(T_ref), the higher ones with rho(T)/rho(T_ref)
    # (kernels.circuit_at_temperature; docs/model.md, "Oil temperature"); null: fixed laws
    reference_temperature_c: float | None = field(default=None, metadata={"unit": "degC"})

    def __post_init__(self):
        g = _coefficients("circuit.gallery_coefficients", self.gallery_coefficients, 2)
        o = _coefficients("circuit.ofca_coefficients", self.ofca_coefficients, 1)
        if g[1] <= 0:
            raise ParameterError("circuit.gallery_coefficients[1]",
                                 f"got {g[1]:g}; allowed: > 0 (gallery pressure must rise with flow)")
        if any(c < 0 for c in o[1:]):
            raise ParameterError("circuit.ofca_coefficients",
                                 f"got {list(o)}; allowed: c1.. >= 0 (OFCA drop must not fall with flow)")
        if not isinstance(self.control_flow_to_engine, bool):
            raise ParameterError("circuit.control_flow_to_engine",
                                 f"got {self.control_flow_to_engine!r}; allowed: true or false")
        object.__setattr__(self, "gallery_coefficients", g)
        object.__setattr__(self, "ofca_coefficients", o)
        if self.reference_temperature_c is not None:
            meta = dict(lo=-40.0, hi=200.0, lo_open=False, hi_open=False, integer=False, optional=True, unit="degC")
            object.__setattr__(self, "reference_temperature_c",
                               _coerce_number("circuit.reference_temperature_c", self.reference_temperature_c, meta))


@dataclass(frozen=True, kw_only=True)
class Leakage(_Checked):
    """Internal leakage of the pump, outlet to inlet: Wilson's lumped slip (docs/model.md, "Leakage").

    Q_leak = C_s D_rad P1 / mu, D_rad = D(e_max) / (2 pi) [m3/rad] the largest displacement per
    radian of the pump shaft (the clearances do not shrink with the eccentricity), P1 the outlet
    pressure over the inlet at 0 gauge.  ``slip_coefficient`` C_s is dimensionless; 0 (default)
    is no leakage.
    """

    _section = "leakage"
    slip_coefficient: float = _num(0.0, 1e-5, default=0.0)


@dataclass(frozen=True, kw_only=True)
class Relief(_Checked):
    """Pressure-relief valve at the pump outlet to the sump (docs/model.md, "Relief valve").

    Q_relief = G (P1 - P_crack) above the cracking pressure, 0 below; ``cracking_pressure`` null
    (default) is no valve.
    """

    _section = "relief"
    cracking_pressure: float | None = _num(0.0, 1e9, lo_open=True, optional=True, default=None, unit="Pa")
    flow_gain: float = _num(0.0, 1e-3, lo_open=True, default=1.0e-8, unit="m3/(s Pa)")


@dataclass(frozen=True, kw_only=True)
class Spool(_Checked):
    """Pilot spool valve (eq 2.6)."""

    _section = "spool"
    diameter: float = _num(0.0, 0.5, lo_open=True, unit="m")
    mass: float = _num(0.0, 100.0, lo_open=True, unit="kg")
    spring_rate: float = _num(0.0, 1e9, lo_open=True, unit="N/m")
    precompression: float = _num(0.0, 1.0, default=0.0, unit="m")
    overlap: float = _num(0.0, 0.1, default=0.0, unit="m")
    contact_length: float = _num(0.0, 1.0, lo_open=True, unit="m")
    clearance: float = _num(0.0, 0.01, lo_open=True, unit="m")
    damping: float | None = _num(0.0, 1e7, optional=True, default=None, unit="N s/m")

    @property
    def area(self) -> float:
        """Pressure face pi d^2 / 4 [m2]."""
        return math.pi * self.diameter ** 2 / 4.0


@dataclass(frozen=True, kw_only=True)
class Valve(_Checked):
    """Round opening hole uncovered by the spool (eqs 2.7-2.10).

    ``flow_law``: ``combined`` (default; laminar eq 2.10 and an orifice loss in series, which
    keeps the window velocity below the Bernoulli limit), ``poiseuille`` (the thesis' eq 2.10
    alone, "thesis mode") or ``orifice``; docs/model.md, "Valve window flow law", says why.
    """

    hole_diameter: float = _num(0.0, 0.1, lo_open=True, unit="m")
    wall_thickness: float = _num(0.0, 0.1, lo_open=True, unit="m")
    flow_law: str = "combined"
    discharge_coefficient: float = _num(0.0, 1.0, lo_open=True, default=0.611)

    def __post_init__(self):
        super().__post_init__()
        if self.flow_law not in FLOW_LAWS:
            raise ParameterError("valve.flow_law", f"got {self.flow_law!r}; allowed: {', '.join(FLOW_LAWS)}"
                                 + did_you_mean(str(self.flow_law), FLOW_LAWS))

    _section = "valve"


@dataclass(frozen=True, kw_only=True)
class Orifice(_Checked):
    """Restrictor (jet) between pump outlet and spring chamber (eq 2.11)."""

    diameter: float = _num(0.0, 0.1, lo_open=True, unit="m")
    discharge_coefficient: float = _num(0.0, 1.0, lo_open=True, default=0.611)
    cd_model: str = "constant"
    wuest_delta: float = _num(0.0, 100.0, lo_open=True, default=0.2)

    _section = "orifice"

    def __post_init__(self):
        super().__post_init__()
        if self.cd_model not in CD_MODELS:
            raise ParameterError("orifice.cd_model", f"got {self.cd_model!r}; allowed: {', '.join(CD_MODELS)}"
                                 + did_you_mean(str(self.cd_model), CD_MODELS))

    @property
    def area(self) -> float:
        return math.pi * self.diameter ** 2 / 4.0


@dataclass(frozen=True, kw_only=True)
class Ring(_Checked):
    """Translational control ring (eq 2.1)."""

    _section = "ring"
    mass: float = _num(0.0, 1000.0, lo_open=True, unit="kg")
    pilot_area: float = _num(0.0, 1.0, lo_open=True, unit="m2")
    spring_area: float = _num(0.0, 1.0, lo_open=True, unit="m2")
    spring_rate: float = _num(0.0, 1e9, lo_open=True, unit="N/m")
    precompression: float = _num(0.0, 1.0, default=0.0, unit="m")
    contact_area: float = _num(0.0, 1.0, lo_open=True, unit="m2")
    clearance: float = _num(0.0, 0.01, lo_open=True, unit="m")
    damping: float | None = _num(0.0, 1e7, optional=True, default=None, unit="N s/m")


@dataclass(frozen=True, kw_only=True)
class PerUnit(_Checked):
    _section = "per_unit"
    pressure: float = _num(0.0, 1e9, lo_open=True, default=3.0e5, unit="Pa")
    flow: float = _num(0.0, 10.0, lo_open=True, default=7.23e-4, unit="m3/s")


@dataclass(frozen=True, kw_only=True)
class Chamber(_Checked):
    """Spring-chamber compressibility (docs/model.md, "Equations", row 16a); off by default.

    ``compressible: true`` makes the spring-chamber pressure P2 a state with its own continuity
    equation, dP2/dt = beta / V2 (Q_orifice - Q_window + A2 v_r) with V2 = ``volume`` - A2 x_r
    (the ring moving against its spring shrinks the chamber); off, P2 is the algebraic split of
    eqs 2.12-2.13, as in the thesis.  ``volume`` [m3] is the chamber's oil volume at maximum
    eccentricity (x_r = 0), the hose and drillings to the spool included; it must exceed A2 e_max.
    ``bulk_modulus`` [Pa] is the effective bulk modulus of the chamber's oil (entrained air and
    compliant walls make it far lower than the pure oil's); null takes ``oil.bulk_modulus``.
    """

    _section = "chamber"
    compressible: bool = False
    volume: float | None = _num(0.0, 10.0, lo_open=True, optional=True, default=None, unit="m3")
    bulk_modulus: float | None = _num(0.0, 1e12, lo_open=True, optional=True, default=None, unit="Pa")

    def __post_init__(self):
        super().__post_init__()
        if not isinstance(self.compressible, bool):
            raise ParameterError("chamber.compressible", f"got {self.compressible!r}; allowed: true or false")
        if self.compressible and self.volume is None:
            raise ParameterError("chamber.volume", "missing with chamber.compressible: true; allowed: a number "
                                 "> 0 [m3] (the spring chamber's oil volume at maximum eccentricity)")


@dataclass(frozen=True, kw_only=True)
class Gallery(_Checked):
    """The oil volume of the gallery, filter, cooler and lines (docs/model.md, rows 8a-8d); off by default.

    ``volume`` [m3] given makes the gallery pressure P_g a state with its own continuity equation,
    dP_g/dt = K / V_g (Q_in - Q_engine(P_g)): Q_in the flow that the OFCA passes into the volume
    (the pump flow less control flow, leakage and relief at the outlet pressure P1 = P_g +
    dP_OFCA(Q_in)), Q_engine(P_g) the gallery law (Fig 2.5) solved for the flow.  null (default):
    P_g is algebraic, the gallery law at the engine flow, as in the thesis.  ``bulk_modulus`` [Pa]
    is the effective bulk modulus K of that oil, the compliance of the filter can, hoses and
    entrained air included; null takes ``oil.bulk_modulus``.
    """

    _section = "gallery"
    volume: float | None = _num(0.0, 10.0, lo_open=True, optional=True, default=None, unit="m3")
    bulk_modulus: float | None = _num(0.0, 1e12, lo_open=True, optional=True, default=None, unit="Pa")


@dataclass(frozen=True, kw_only=True)
class Pump:
    """A complete pump + circuit parameter set."""

    name: str
    geometry: Geometry
    oil: Oil
    circuit: Circuit
    spool: Spool
    valve: Valve
    orifice: Orifice
    ring: Ring
    per_unit: PerUnit = PerUnit()
    leakage: Leakage = Leakage()
    relief: Relief = Relief()
    chamber: Chamber = Chamber()
    gallery: Gallery = Gallery()
    description: str = ""

    def __post_init__(self):
        if self.circuit.reference_temperature_c is not None and not self.oil.follows_temperature:
            raise ParameterError("circuit.reference_temperature_c",
                                 f"got {self.circuit.reference_temperature_c:g} with an oil of fixed properties; "
                                 "allowed: null, or an oil given by oil.temperature_c and oil.density_15c")
        swept = self.ring.spring_area * self.geometry.max_eccentricity
        if self.chamber.compressible and self.chamber.volume <= swept:
            raise ParameterError("chamber.volume", f"got {self.chamber.volume:g}; allowed: > ring.spring_area x "
                                 f"geometry.max_eccentricity = {swept:g} [m3] (the chamber must keep oil at the "
                                 "ring's minimum eccentricity)")

    @property
    def chamber_bulk_modulus(self) -> float:
        """beta [Pa] of the spring chamber's oil: ``chamber.bulk_modulus``, else ``oil.bulk_modulus``."""
        if self.chamber.bulk_modulus is not None:
            return self.chamber.bulk_modulus
        return self.oil.bulk_modulus

    @property
    def gallery_bulk_modulus(self) -> float:
        """K [Pa] of the gallery volume's oil: ``gallery.bulk_modulus``, else ``oil.bulk_modulus``."""
        if self.gallery.bulk_modulus is not None:
            return self.gallery.bulk_modulus
        return self.oil.bulk_modulus

    # eq 2.14 and its ring analogue, unless an effective value is given
    @property
    def spool_damping(self) -> float:
        """b_s [N s/m]: given value, else eq 2.14 contact area * nu * rho / clearance."""
        if self.spool.damping is not None:
            return self.spool.damping
        contact_area = math.pi * self.spool.diameter * self.spool.contact_length
        return contact_area * self.oil.dynamic_viscosity / self.spool.clearance

    @property
    def ring_damping(self) -> float:
        """b_r [N s/m]: given value, else contact_area * mu / clearance (eq 2.14 form)."""
        if self.ring.damping is not None:
            return self.ring.damping
        return self.ring.contact_area * self.oil.dynamic_viscosity / self.ring.clearance

    @property
    def spool_stroke(self) -> float:
        """Upper spool stop overlap + d_h [m] (the thesis' saturation)."""
        return self.spool.overlap + self.valve.hole_diameter


SECTIONS: dict[str, type] = {
    "geometry": Geometry, "oil": Oil, "circuit": Circuit, "spool": Spool, "valve": Valve,
    "orifice": Orifice, "ring": Ring, "per_unit": PerUnit, "leakage": Leakage, "relief": Relief,
    "chamber": Chamber, "gallery": Gallery,
}
_TOP_LEVEL = ("name", "description", *SECTIONS)
_OPTIONAL_SECTIONS = ("per_unit", "leakage", "relief", "chamber", "gallery")
# keys added after model 1.2.0 with the value that keeps a pump as it was (off): to_dict leaves
# them out at these values, so a pump that does not use them hashes to the run ids it had before
ADDED_DEFAULTS = {"circuit.reference_temperature_c": None, "leakage.slip_coefficient": 0.0,
                  "relief.cracking_pressure": None, "relief.flow_gain": 1.0e-8,
                  "chamber.compressible": False, "chamber.volume": None, "chamber.bulk_modulus": None,
                  "gallery.volume": None, "gallery.bulk_modulus": None}


def did_you_mean(word: Any, options) -> str:
    """`` (did you mean 'x'?)`` for the closest of ``options`` to ``word``, or ``""`` (every error
    message of the project that lists allowed values uses this one helper)."""
    close = difflib.get_close_matches(str(word), [str(o) for o in options], n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


@functools.lru_cache(maxsize=None)
def _section_fields(cls: type) -> tuple[str, ...]:
    """The field names of a section class, in order."""
    return tuple(f.name for f in dataclasses.fields(cls))


def pump_from_dict(data: Mapping[str, Any], source: str | None = None) -> Pump:
    """Build a :class:`Pump` from a mapping with the pump-file keys (configs/pumps/reference.yaml); errors name ``source``."""
    try:
        return _pump_from_dict(data)
    except ParameterError as err:
        raise err.in_file(source) if source else err


def _pump_from_dict(data: Mapping[str, Any]) -> Pump:
    if not isinstance(data, Mapping):
        raise ParameterError("<top level>", f"expected a mapping of sections, got {type(data).__name__}")
    for key in data:
        if key not in _TOP_LEVEL:
            # a key that is no identifier is not echoed: a file given as a pump by mistake
            # (``--set pump=/etc/shadow``) must not have its first line printed
            shown = str(key) if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]{0,39}", str(key)) else "<a key that is not a name>"
            raise ParameterError(shown, "unknown section; allowed: " + ", ".join(_TOP_LEVEL)
                                 + (did_you_mean(str(key), _TOP_LEVEL) if shown == str(key) else "")
                                 + "; is this a pump file?")
    built = {}
    for name, cls in SECTIONS.items():
        if name not in data:
            if name in _OPTIONAL_SECTIONS:
                continue
            raise ParameterError(name, "missing section")
        section = data[name]
        if not isinstance(section, Mapping):
            raise ParameterError(name, f"expected a mapping of keys, got {type(section).__name__}")
        allowed = _section_fields(cls)
        for key in section:
            if key not in allowed:
                raise ParameterError(f"{name}.{key}", "unknown key; allowed: " + ", ".join(allowed)
                                     + did_you_mean(str(key), allowed))
        for f in dataclasses.fields(cls):
            required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
            if required and f.name not in section:
                meta = f.metadata
                allowed_txt = f"; allowed: {_describe_range(meta)}" if "lo" in meta else ""
                raise ParameterError(f"{name}.{f.name}", "missing" + allowed_txt)
        built[name] = cls(**dict(section))
    return Pump(name=str(data.get("name", "pump")), description=str(data.get("description", "")), **built)


MAX_YAML_NODES = 100_000   # nodes of a YAML document once its aliases are expanded


class _SafeFloatLoader(yaml.SafeLoader):
    """The one YAML loader of every file the project reads (pump, study, calibration, ``--set``).

    A SafeLoader (no object construction) that also

    * reads YAML 1.2 floats such as ``1e9`` and ``4.566e8`` as numbers (YAML 1.1 leaves them strings);
    * refuses a key given twice in one mapping (PyYAML keeps the last one silently, so a pasted
      second ``spring_rate:`` line would drop levels), naming the key and both lines (both columns
      when a flow mapping ``{a: 1, a: 2}`` repeats it on one line);
    * refuses a document that expands to more than :data:`MAX_YAML_NODES` nodes through its
      aliases (an "alias bomb": nine nested aliases of ten items each make 10**9 strings once
      anything walks them) and recursive aliases.

    Chosen over ruamel.yaml: the same checks on the loader everyone already uses, no new
    dependency and no change of the ``yaml.YAMLError`` callers catch; ruamel.yaml would refuse
    duplicate keys by itself but, like PyYAML, shares aliased objects, so the expansion bound is
    needed either way.
    """

    def compose_document(self):
        node = super().compose_document()
        if node is not None:
            _count_nodes(node, {}, set())
        return node

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen: dict[Any, tuple[int, Any]] = {}
            for i, (key_node, _) in enumerate(node.value):
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                mark = key_node.start_mark
                try:
                    at, first = seen.setdefault(key, (i, mark))
                except TypeError:      # an unhashable key: the base class reports it
                    continue
                if at != i:   # by position, not line: a flow mapping {a: 1, a: 2} repeats a key on one line
                    where = (f"at lines {first.line + 1} and {mark.line + 1}" if first.line != mark.line else
                             f"at line {mark.line + 1}, columns {first.column + 1} and {mark.column + 1}")
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {str(key)[:80]!r} {where}; allowed: each key once per mapping",
                        None)
        return super().construct_mapping(node, deep=deep)


def _count_nodes(node: Any, sizes: dict[int, int], open_: set[int]) -> int:
    """Nodes of ``node`` with every alias expanded (memoised: linear in the distinct nodes)."""
    key = id(node)
    if key in sizes:
        return sizes[key]
    if key in open_:
        raise yaml.composer.ComposerError(None, None, "recursive alias; allowed: aliases of finished nodes",
                                          node.start_mark)
    open_.add(key)
    if isinstance(node, yaml.SequenceNode):
        total = 1 + sum(_count_nodes(child, sizes, open_) for child in node.value)
    elif isinstance(node, yaml.MappingNode):
        total = 1 + sum(_count_nodes(k, sizes, open_) + _count_nodes(v, sizes, open_) for k, v in node.value)
    else:
        total = 1
    open_.discard(key)
    if total > MAX_YAML_NODES:
        raise yaml.composer.ComposerError(
            None, None, f"the document expands to more than {MAX_YAML_NODES} nodes through its aliases; "
                        "allowed: at most that many (write the values out, or fewer aliases)", node.start_mark)
    sizes[key] = total
    return total


_SafeFloatLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    __import__("re").compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+][0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""", __import__("re").X),
    list("-+0123456789."))


def load_yaml(path: str | Path) -> Any:
    """Read a YAML file safely (no object construction), with YAML 1.2 style floats."""
    with open(path, encoding="utf-8") as fh:
        return yaml.load(fh, Loader=_SafeFloatLoader)  # noqa: S506 - SafeLoader subclass


def yaml_problem(err: yaml.YAMLError) -> str:
    """What is wrong and where (line, column), without echoing the file's text (a pump given as
    ``--set pump=/etc/shadow`` must not print its first line)."""
    mark = getattr(err, "problem_mark", None)
    problem = getattr(err, "problem", None) or type(err).__name__
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    return f"{problem}{where}"


def load_pump(path: str | Path) -> Pump:
    """Load and validate a pump parameter file.

    Parameters
    ----------
    path : str or Path
        A pump file (YAML; ``configs/pumps/reference.yaml``), one section per component, every
        value in SI (docs/parameters.md lists each key with its unit and allowed range).

    Returns
    -------
    Pump
        The frozen, checked parameter set.

    Raises
    ------
    ParameterError
        One line naming the file, the dotted key, the value and what is allowed: malformed YAML,
        an unknown or missing key, a value out of its range.
    """
    path = Path(path)
    try:
        data = load_yaml(path)
    except yaml.YAMLError as err:
        raise ParameterError("<yaml>", f"malformed YAML: {yaml_problem(err)}", str(path)) from None
    except UnicodeDecodeError:
        raise ParameterError("<file>", "not a UTF-8 text file; allowed: a YAML pump file", str(path)) from None
    except OSError as err:
        raise ParameterError("<file>", f"cannot read: {err.strerror}", str(path)) from None
    return pump_from_dict(data, source=str(path))


def to_dict(pump: Pump) -> dict[str, Any]:
    """Plain mapping with the pump-file keys (configs/pumps/reference.yaml) (round-trips through :func:`pump_from_dict`).

    The keys of :data:`ADDED_DEFAULTS` are left out while they hold their "off" value (a section
    left empty too): a pump that does not use them maps, and so hashes into run ids, as before.
    """
    out: dict[str, Any] = {"name": pump.name, "description": pump.description}
    for name in SECTIONS:
        values = section_dict(pump, name)
        if values is not None:
            out[name] = values
    return out


def section_dict(pump: Pump, name: str) -> dict[str, Any] | None:
    """The mapping :func:`to_dict` gives section ``name`` of the pump, or None where it leaves the
    section out (an optional section with nothing but its "off" values)."""
    section = getattr(pump, name)
    values = {}
    for f in _section_fields(type(section)):  # sections are flat: a shallow copy (dataclasses.asdict deep-copies)
        value = getattr(section, f)
        key = f"{name}.{f}"
        if key in ADDED_DEFAULTS and value == ADDED_DEFAULTS[key]:
            continue
        values[f] = _plain(value)
    return values if values or name not in _OPTIONAL_SECTIONS else None


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def numeric_keys(pump: Pump) -> list[str]:
    """All dotted keys holding a scalar number (the ones a study may vary)."""
    keys = []
    for name in SECTIONS:
        for f in dataclasses.fields(getattr(pump, name)):
            value = getattr(getattr(pump, name), f.name)
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                keys.append(f"{name}.{f.name}")
            elif f.metadata.get("optional"):
                keys.append(f"{name}.{f.name}")
    return keys


def unit_of(key: str) -> str | None:
    """The SI unit of a dotted pump-file key, from its field's metadata (the one table of units:
    error messages, ``vdop-doe params`` and the report's axis labels read it): ``spool.spring_rate``
    -> ``"N/m"``, ``""`` for a dimensionless number (``leakage.slip_coefficient``), None for a key
    that is no numeric parameter (``valve.flow_law``, an unknown key)."""
    section, _, name = key.partition(".")
    cls = SECTIONS.get(section)
    if cls is None:
        return None
    for f in dataclasses.fields(cls):
        if f.name == name and ("lo" in f.metadata or "unit" in f.metadata):
            return f.metadata.get("unit", "")
    return None


def _split_key(pump: Pump, key: str) -> tuple[str, str]:
    parts = key.split(".")
    if len(parts) != 2 or parts[0] not in SECTIONS:
        raise ParameterError(key, "unknown parameter key; allowed: <section>.<key> with section one of "
                             + ", ".join(SECTIONS) + did_you_mean(key, numeric_keys(pump)))
    section, name = parts
    if name not in _section_fields(SECTIONS[section]):
        raise ParameterError(key, "unknown parameter key" + did_you_mean(key, numeric_keys(pump)))
    return section, name


def get_value(pump: Pump, key: str) -> Any:
    """Value at a dotted key such as ``spool.spring_rate``."""
    section, name = _split_key(pump, key)
    return getattr(getattr(pump, section), name)


def with_overrides(pump: Pump, overrides: Mapping[str, Any]) -> Pump:
    """A new pump with dotted-key values replaced (validated as on load)."""
    by_section: dict[str, dict[str, Any]] = {}
    for key, value in overrides.items():
        section, name = _split_key(pump, key)
        by_section.setdefault(section, {})[name] = value
    changes = {s: dataclasses.replace(getattr(pump, s), **kv) for s, kv in by_section.items()}
    return dataclasses.replace(pump, **changes)

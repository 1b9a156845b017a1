"""The reference of every key of a pump file and a study file, built from the code.

One row a key: its meaning, SI unit, a pump's value (the reference pump's in the docs), the
allowed range, the default and the thesis equation it enters.  ``docs/parameters.md`` is this
table written by ``docs/make_reference.py`` (a test regenerates it and fails when it is out of
date) and ``vdop-doe params [PUMP] [--key K]`` prints it (or one row).

What the code holds is read from it: the keys themselves (the pump sections' dataclass fields,
:data:`pipeline.study.STUDY_KEYS`, the profile kinds' keys, the designs' options, the solver
options), the units (:func:`model.params.unit_of`), the ranges (the fields' range metadata), the
defaults.  What it does not hold -- a key's meaning and the equation it enters -- is kept here,
one entry a key; a key of the code without an entry (or an entry for a key the code no longer
has) makes :func:`pump_rows` / :func:`study_rows` raise, so the table cannot fall behind.
The equation numbers are the thesis' as the model's docstrings cite them (``model/*.py``);
"-" where a key enters no equation of the thesis (the model's own additions: docs/model.md,
"Equations", names their rows).
"""
from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from model.params import CD_MODELS, FLOW_LAWS, MAX_COEFFICIENTS, SECTIONS, Pump, get_value, unit_of
from model.profiles import PROFILES
from model.integration import FAST_OPTIONS, SolverOptions

from . import designs, study

__all__ = ["KeyRow", "pump_rows", "study_rows", "all_rows", "find_row", "close_keys", "markdown",
           "text_table", "format_value", "REFERENCE_PUMP", "KeyNotFound"]

# the shipped reference pump (a source checkout; an installed package has no configs/)
REFERENCE_PUMP = Path(__file__).resolve().parents[1] / "configs" / "pumps" / "reference.yaml"


@dataclass(frozen=True)
class KeyRow:
    """One key of the reference: ``file`` is ``pump`` or ``study``."""

    file: str
    key: str
    meaning: str
    unit: str        # "-": dimensionless or not a number
    value: str       # the pump's value (pump keys); "" for study keys
    allowed: str
    default: str     # "required" where the file must give it
    equation: str    # the thesis equation(s) it enters, "-" where none


class KeyNotFound(LookupError):
    """A key that is neither a pump-file nor a study-file key."""


# ----------------------------------------------------------------------------- pump file
# key: (meaning, thesis equation).  Equations as cited in model/params.py, kernels.py, geometry.py.
_PUMP_DOC: dict[str, tuple[str, str]] = {
    "name": ("name of the pump set (manifest, report)", "-"),
    "description": ("one line about the pump set", "-"),
    "geometry.ring_radius": ("inner radius R of the control ring", "eqs 2.2-2.5"),
    "geometry.rotor_radius": ("rotor radius r", "eqs 2.2-2.5"),
    "geometry.height": ("axial height H of rotor and vanes", "eq 2.5"),
    "geometry.vanes": ("number of vanes z", "eqs 2.3-2.5"),
    "geometry.vane_thickness": ("vane thickness t (its area is taken off each chamber)", "eqs 2.4-2.5"),
    "geometry.max_eccentricity": ("largest eccentricity e_max of ring to rotor: the ring's stroke, the "
                                  "eccentricity per-unit base", "eqs 2.1, 2.2"),
    "geometry.speed_ratio": ("pump shaft speed over engine speed", "-"),
    "geometry.max_speed_rpm": ("pump shaft speed up to which the inlet fills the chambers; above it a "
                               "run warns (the model has no inlet)", "-"),
    "oil.density": ("oil density rho at the operating temperature (fixed-property oil)", "eqs 2.11, 2.14"),
    "oil.kinematic_viscosity": ("kinematic viscosity nu at the operating temperature (fixed-property oil)",
                                "eqs 2.10, 2.14"),
    "oil.bulk_modulus": ("bulk modulus of the oil (spring chamber and gallery volumes when they have no "
                         "own)", "-"),
    "oil.temperature_c": ("oil temperature; set, nu and rho follow it (Walther, linear rho(T))", "-"),
    "oil.walther_a": ("Walther constant A: log10 log10(nu + 0.7) = A - B log10(T), nu in cSt, T in K", "-"),
    "oil.walther_b": ("Walther constant B", "-"),
    "oil.density_15c": ("oil density at 15 C, corrected to oil.temperature_c", "-"),
    "circuit.gallery_coefficients": ("gallery law P_g = c0 + c1 Q + c2 Q^2 + c3 Q^3 (clamped >= 0), Q the "
                                     "engine flow [m3/s]", "Fig 2.5"),
    "circuit.ofca_coefficients": ("oil filter and cooler drop dP = c0 + c1 Q + c2 Q^2 + c3 Q^3", "Fig 2.7"),
    "circuit.control_flow_to_engine": ("the control flow leaves the engine's share (false: ignored, as the "
                                       "thesis)", "-"),
    "circuit.reference_temperature_c": ("oil temperature at which both circuit laws were measured; set, they "
                                        "follow mu(T) and rho(T); null: fixed laws", "-"),
    "spool.diameter": ("pilot spool diameter d_s (pressure face pi d_s^2 / 4)", "eqs 2.6, 2.14"),
    "spool.mass": ("moving mass m_s of the spool", "eq 2.6"),
    "spool.spring_rate": ("spool spring rate k_s", "eq 2.6"),
    "spool.precompression": ("spool spring preload travel x_s0", "eq 2.6"),
    "spool.overlap": ("spool travel before the hole starts to open (h = x_s - overlap)", "-"),
    "spool.contact_length": ("spool-bore contact length L (viscous damping)", "eq 2.14"),
    "spool.clearance": ("radial spool-bore clearance c_s (viscous damping)", "eq 2.14"),
    "spool.damping": ("effective spool damping b_s; null: eq 2.14, pi d_s L mu / c_s", "eqs 2.6, 2.14"),
    "valve.hole_diameter": ("diameter d_h of the round hole the spool uncovers: the spool's stroke beyond "
                            "the overlap, the valve-opening per-unit base", "eqs 2.7-2.10"),
    "valve.wall_thickness": ("wall thickness l: the length of the window's flow path", "eq 2.10"),
    "valve.flow_law": ("window flow law: combined (laminar + orifice loss in series), poiseuille (the "
                       "thesis' eq 2.10 alone) or orifice", "eq 2.10"),
    "valve.discharge_coefficient": ("discharge coefficient of the window's orifice loss (combined, orifice "
                                    "laws)", "-"),
    "orifice.diameter": ("restrictor (jet) diameter d_o, pump outlet to spring chamber", "eq 2.11"),
    "orifice.discharge_coefficient": ("restrictor discharge coefficient C_d", "eq 2.11"),
    "orifice.cd_model": ("constant C_d, or wuest: C_d(Re) = min(C_d, delta sqrt(Re))", "eq 2.11"),
    "orifice.wuest_delta": ("Wuest's delta of the laminar branch of C_d(Re)", "eq 2.11"),
    "ring.mass": ("moving mass m_r of the control ring", "eq 2.1"),
    "ring.pilot_area": ("ring face A1 under the outlet pressure P1", "eq 2.1"),
    "ring.spring_area": ("ring face A2 under the spring-chamber pressure P2", "eq 2.1"),
    "ring.spring_rate": ("ring spring rate k_r", "eq 2.1"),
    "ring.precompression": ("ring spring preload travel x_r0", "eq 2.1"),
    "ring.contact_area": ("ring contact area (viscous damping)", "eq 2.14"),
    "ring.clearance": ("ring clearance c_r (viscous damping)", "eq 2.14"),
    "ring.damping": ("effective ring damping b_r; null: contact_area mu / c_r (eq 2.14 form)", "eqs 2.1, 2.14"),
    "per_unit.pressure": ("pressure base of the pu outputs (1 pu)", "-"),
    "per_unit.flow": ("flow base of the pu outputs (1 pu)", "-"),
    "leakage.slip_coefficient": ("Wilson slip coefficient C_s: Q_leak = C_s D_rad P1 / mu; 0: no leakage", "-"),
    "relief.cracking_pressure": ("outlet pressure above which the relief valve opens; null: no valve", "-"),
    "relief.flow_gain": ("relief flow per pressure above cracking: Q = G (P1 - P_crack)", "-"),
    "chamber.compressible": ("the spring-chamber pressure P2 is a state with its own continuity equation "
                             "(false: the algebraic split, as the thesis)", "-"),
    "chamber.volume": ("spring-chamber oil volume at maximum eccentricity, hose and drillings included", "-"),
    "chamber.bulk_modulus": ("effective bulk modulus of the chamber's oil; null: oil.bulk_modulus", "-"),
    "gallery.volume": ("oil volume of gallery, filter, cooler and lines; set, P_g is a state; null: "
                       "algebraic, as the thesis", "-"),
    "gallery.bulk_modulus": ("effective bulk modulus of that oil; null: oil.bulk_modulus", "-"),
}

# keys whose allowed values are checked in code, not by range metadata
_PUMP_ALLOWED = {
    "name": "text", "description": "text",
    "circuit.gallery_coefficients": f"a list of 2 to {MAX_COEFFICIENTS} numbers, c1 > 0 [Pa, Pa s/m3, ...]",
    "circuit.ofca_coefficients": f"a list of 1 to {MAX_COEFFICIENTS} numbers, c1.. >= 0 [Pa, Pa s/m3, ...]",
    "circuit.control_flow_to_engine": "true, false",
    "circuit.reference_temperature_c": "-40 .. 200, or null (needs oil.temperature_c)",
    "valve.flow_law": ", ".join(FLOW_LAWS),
    "orifice.cd_model": ", ".join(CD_MODELS),
    "chamber.compressible": "true, false",
}
_REQUIRED = "required"


def format_value(value: Any) -> str:
    """A value as a pump or study file writes it (numbers to 12 significant digits)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, (int, float)) and abs(value) >= 1e5 or isinstance(value, float) and 0 < abs(value) < 1e-4:
        mantissa, exponent = f"{value:.11e}".split("e")       # 4.566e8, 1e9, 7.95e-6: as the files write them
        return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"
    if isinstance(value, float):
        return f"{value:.12g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    return str(value)


def _range_text(meta: Mapping[str, Any]) -> str:
    """The allowed values of a numeric field from its range metadata (model.params._num), unitless."""
    parts = []
    if meta.get("lo") is not None:
        parts.append(f"{'>' if meta.get('lo_open') else '>='} {format_value(float(meta['lo']))}")
    if meta.get("hi") is not None:
        parts.append(f"{'<' if meta.get('hi_open') else '<='} {format_value(float(meta['hi']))}")
    text = ("an integer " if meta.get("integer") else "") + " and ".join(parts)
    text = text.strip() or "a number"
    return text + (", or null" if meta.get("optional") else "")


# units of keys that are no scalar number (unit_of knows only those)
_UNITS = {"circuit.gallery_coefficients": "Pa, Pa/(m3/s), ...", "circuit.ofca_coefficients": "Pa, Pa/(m3/s), ..."}


def _unit(key: str) -> str:
    unit = unit_of(key) or _UNITS.get(key)
    return unit if unit else "-"


def _field_default(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        return format_value(f.default)
    if f.default_factory is not dataclasses.MISSING:
        return format_value(f.default_factory())
    return _REQUIRED


def _pump_keys() -> list[tuple[str, dataclasses.Field | None]]:
    keys: list[tuple[str, dataclasses.Field | None]] = [("name", None), ("description", None)]
    for section, cls in SECTIONS.items():
        keys += [(f"{section}.{f.name}", f) for f in dataclasses.fields(cls)]
    return keys


def _check_documented(keys: list[str], doc: Mapping[str, Any], what: str) -> None:
    missing = [k for k in keys if k not in doc]
    stale = [k for k in doc if k not in keys]
    if missing or stale:
        raise RuntimeError(f"pipeline/parameters.py: {what}: keys without an entry {missing}, entries for no "
                           f"key {stale}; allowed: one entry for each key of the code")


def pump_rows(pump: Pump | None = None) -> list[KeyRow]:
    """Every key of a pump file, in file order; ``value``: the key's value in ``pump`` ("" without one)."""
    keys = _pump_keys()
    _check_documented([k for k, _ in keys], _PUMP_DOC, "pump-file keys")
    rows = []
    for key, f in keys:
        meaning, equation = _PUMP_DOC[key]
        if f is None:
            value = "" if pump is None else format_value(getattr(pump, key))
            default = '"pump"' if key == "name" else '""'
            rows.append(KeyRow("pump", key, meaning, "-", value, _PUMP_ALLOWED[key], default, equation))
            continue
        if "lo" in f.metadata:
            allowed = _range_text(f.metadata)
        else:
            allowed = _PUMP_ALLOWED[key]
        value = "" if pump is None else format_value(get_value(pump, key))
        rows.append(KeyRow("pump", key, meaning, _unit(key), value, allowed, _field_default(f), equation))
    return rows


# ----------------------------------------------------------------------------- study file
# key: (meaning, unit, allowed).  Defaults are read from the code where it has them.
_STUDY_DOC: dict[str, tuple[str, str, str]] = {
    "name": ("results folder name: results/<name>/", "-", "one folder name: letters, digits, _ - ."),
    "description": ("one line about the study", "-", "text"),
    "pump": ("pump file, relative to the study file's folder", "-", "a path"),
    "scenario": ("what the runs are driven by: a speed profile and the output rate", "-", "a mapping"),
    "scenario.profile": ("the engine-speed profile: {kind: ..., ...}", "-", "a mapping with kind"),
    "scenario.profile.kind": ("profile kind", "-", "ramp, steps, table, steady"),
    "scenario.output_rate_hz": ("output samples per second of the time series", "Hz", "> 0"),
    "scenario.oil_temperature_c": ("a constant oil temperature for every run (needs a pump with "
                                   "oil.temperature_c)", "degC", "-40 .. 200"),
    "ramp.start_rpm": ("engine speed at t = 0", "rpm", "a number"),
    "ramp.end_rpm": ("engine speed at duration_s", "rpm", "a number"),
    "ramp.duration_s": ("ramp time", "s", "> 0"),
    "ramp.hold_s": ("time held at end_rpm after the ramp", "s", ">= 0"),
    "steps.times_s": ("times at which each speed level starts (the first 0)", "s",
                      "a list starting at 0, strictly increasing"),
    "steps.speeds_rpm": ("the speed levels, one per time", "rpm", "a list as long as times_s"),
    "steps.duration_s": ("end of the profile", "s", "> the last step time"),
    "steps.transition_s": ("each jump becomes a linear change over this time", "s", ">= 0"),
    "table.path": ("CSV or Parquet file with columns time_s, engine_speed_rpm[, oil_temperature_c], "
                   "relative to the study file", "-", "a .csv or .parquet path"),
    "table.times_s": ("inline times (instead of path)", "s", "a list"),
    "table.speeds_rpm": ("inline speeds, one per time", "rpm", "a list"),
    "table.temperatures_c": ("inline oil temperatures, one per time (needs a pump with "
                             "oil.temperature_c)", "degC", "a list"),
    "steady.speeds_rpm": ("speeds solved as static equilibria (no time axis)", "rpm",
                          "a non-empty list of finite speeds >= 0"),
    "factors": ("the varied pump keys: {<pump key>: {scale|values|range|scale_range: [...]}}", "-",
                "a mapping of numeric pump keys"),
    "factors.<key>.scale": ("levels as multipliers of the pump's value (level designs)", "-",
                            "a list of distinct numbers"),
    "factors.<key>.values": ("levels as absolute values (level designs)", "the key's", "a list of distinct numbers"),
    "factors.<key>.range": ("sampled designs: bounds [lo, hi] in the key's unit", "the key's", "[lo, hi], lo < hi"),
    "factors.<key>.scale_range": ("sampled designs: bounds as multipliers of the pump's value", "-",
                                  "[lo, hi], lo < hi"),
    "design": ("the design: a name, or {name: <design>, <option>: <value>}", "-",
               "one_at_a_time, full_factorial, latin_hypercube, sobol, halton, morris, saltelli, list, csv"),
    "design.samples": ("sample count (latin_hypercube, halton; sobol and saltelli: a power of 2)", "-",
                       "an integer >= 1"),
    "design.scramble": ("scrambled sequence (latin_hypercube, sobol, halton)", "-", "true, false"),
    "design.trajectories": ("Morris trajectories", "-", "an integer >= 1"),
    "design.num_levels": ("Morris grid levels", "-", "an integer >= 1"),
    "design.second_order": ("Saltelli: also the second-order indices (2k + 2 runs a sample, else k + 2)", "-",
                            "true, false"),
    "design.cases": ("list design: the runs, each a mapping of pump keys (and label)", "-",
                     "a list of mappings"),
    "design.path": ("csv design: a CSV of pump-key columns (and label), one row a run, relative to the "
                    "study file", "-", "a path"),
    "seed": ("seed of the sampled designs (and analyze's bootstrap)", "-", "an integer >= 0"),
    "jobs": ("parallel workers", "-", "an integer >= 1, or -1 for all cores"),
    "solver": ("integrator: reference (scipy) or fast (numba Radau IIA)", "-", "reference, fast"),
    "solver_options": ("tolerances over the chosen solver's own defaults", "-", "a mapping"),
    "solver_options.rtol": ("relative tolerance", "-", "0 < rtol < 1"),
    "solver_options.atol_pu": ("absolute tolerance per unit of each body's stroke (velocities per stroke per "
                               "millisecond)", "pu", "> 0"),
    "solver_options.max_step_s": ("largest solver step", "s", "> 0"),
    "solver_options.method": ("scipy method of the reference solver (the fast solver is always Radau IIA)",
                              "-", "Radau, BDF, LSODA"),
    "solver_options.max_events": ("most stop events of a run before it fails as chattering", "-",
                                  "an integer >= 1"),
    "solver_options.max_zero_length_restarts": ("most restarts without progress after an event", "-",
                                                "an integer >= 0"),
    "timeout_s": ("wall-time limit of a run; a run past it is a row with status timeout", "s",
                  "> 0, or null (no limit)"),
    "measured": ("CSV of a measured gallery pressure (time_s + gallery_pressure_pa or gallery_pressure_bar): "
                 "rmse_pa, max_error_pa", "-", "a path, or null"),
    "rrd_per_run": ("one Rerun recording per run (null: for small studies only)", "-", "true, false, null"),
}
_STUDY_DEFAULTS = {"description": '""', "factors": "{}", "scenario.output_rate_hz": "10",
                   "scenario.oil_temperature_c": "null", "ramp.hold_s": "0", "steps.transition_s": "0",
                   "seed": "0", "jobs": "1", "timeout_s": "null", "measured": "null", "rrd_per_run": "null",
                   "solver_options": "{}"}


def _study_keys() -> list[tuple[str, str]]:
    """(key, default) of every study-file key the code knows, in file order."""
    keys: list[tuple[str, str]] = []
    required = ("name", "pump", "scenario", "design")
    for top in study.STUDY_KEYS:
        default = _REQUIRED if top in required else _STUDY_DEFAULTS.get(top, "-")
        if top == "solver":
            default = study.DEFAULT_SOLVER
        keys.append((top, default))
        if top == "scenario":
            for sub in study.SCENARIO_KEYS:
                keys.append((f"scenario.{sub}", _REQUIRED if sub == "profile" else _STUDY_DEFAULTS[f"scenario.{sub}"]))
                if sub == "profile":
                    keys.append(("scenario.profile.kind", _REQUIRED))
                    for kind, (_, req, opt) in PROFILES.items():
                        keys += [(f"{kind}.{k}", _REQUIRED if k in req else _STUDY_DEFAULTS.get(f"{kind}.{k}", "-"))
                                 for k in req + opt]
        elif top == "factors":
            keys += [(f"factors.<key>.{kind}", "-") for kind in study.FACTOR_KINDS]
        elif top == "design":
            options: dict[str, Any] = {}
            for d in designs.DESIGNS.values():
                for name, (_, default) in d.options.items():
                    options.setdefault(name, default)
            keys += [(f"design.{name}", _REQUIRED if default is None else format_value(default))
                     for name, default in options.items()]
        elif top == "solver_options":
            fields = [f for f in dataclasses.fields(SolverOptions) if f.name != "wall_time_limit_s"]
            for f in fields:
                default = format_value(f.default)
                if getattr(FAST_OPTIONS, f.name) != f.default:     # the fast solver's own default differs
                    default = f"reference {default}, fast {format_value(getattr(FAST_OPTIONS, f.name))}"
                keys.append((f"solver_options.{f.name}", default))
    return keys


def study_rows() -> list[KeyRow]:
    """Every key of a study file, in file order (profile keys as ``<kind>.<key>``, design options as
    ``design.<option>``: each design takes some of them)."""
    keys = _study_keys()
    _check_documented([k for k, _ in keys], _STUDY_DOC, "study-file keys")
    rows = []
    for key, default in keys:
        meaning, unit, allowed = _STUDY_DOC[key]
        rows.append(KeyRow("study", key, meaning, unit, "", allowed, default, "-"))
    return rows


def all_rows(pump: Pump | None = None) -> list[KeyRow]:
    return pump_rows(pump) + study_rows()


def close_keys(key: str, rows: list[KeyRow], n: int = 3) -> list[str]:
    """The keys nearest to ``key`` (difflib), a section-qualified key matched on its last part too."""
    names = [r.key for r in rows]
    close = difflib.get_close_matches(key, names, n=n, cutoff=0.6)
    if not close:
        tail = key.rpartition(".")[2]
        close = [k for k in names if k.rpartition(".")[2] == tail][:n]
    return close


def find_row(key: str, rows: list[KeyRow]) -> list[KeyRow]:
    """The rows of ``key`` (a pump key, or a study key; a study key's profile keys also as
    ``scenario.profile.<key>``); raises :class:`KeyNotFound` naming close matches."""
    wanted = key.strip()
    if wanted.startswith("scenario.profile.") and wanted != "scenario.profile.kind":
        tail = wanted[len("scenario.profile."):]
        found = [r for r in rows if r.file == "study" and r.key.endswith("." + tail) and "." in r.key
                 and r.key.split(".")[0] in ("ramp", "steps", "table", "steady")]
    else:
        found = [r for r in rows if r.key == wanted]
    if not found:
        raise KeyNotFound(wanted)
    return found


# ----------------------------------------------------------------------------- rendering

_COLUMNS = ("key", "meaning", "unit", "value", "allowed", "default", "equation")


def _cell(text: str) -> str:
    return text.replace("|", "\\|") if text else ""


def _md_table(rows: list[KeyRow], value_title: str | None) -> list[str]:
    titles = ["key", "meaning", "unit"] + ([value_title] if value_title else []) + ["allowed", "default", "thesis eq"]
    out = ["| " + " | ".join(titles) + " |", "|" + "---|" * len(titles)]
    for r in rows:
        cells = [f"`{r.key}`", r.meaning, r.unit] + ([r.value] if value_title else []) + [r.allowed, r.default,
                                                                                           r.equation]
        out.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return out


def markdown(pump: Pump, pump_label: str = "configs/pumps/reference.yaml") -> str:
    """docs/parameters.md: the pump-file keys section by section with ``pump``'s values, then the
    study-file keys."""
    lines = [
        "# Parameters: every key of a pump file and a study file",
        "",
        "<!-- Generated by docs/make_reference.py from the code (pipeline/parameters.py); do not edit by hand:",
        "     run `python docs/make_reference.py` after changing a key. -->",
        "",
        "Values are SI (degC and rpm at the edges, as the files write them); `-` in the unit column is a",
        f"dimensionless number or no number. The value column is `{pump_label}`'s. \"thesis eq\" is",
        "the equation of the thesis (Celebi 2013) the key enters, as the model's docstrings cite it; `-`",
        "where it enters none (the model's additions: [docs/model.md, \"Equations\"](model.md#equations)).",
        "`vdop-doe params [PUMP] [--key KEY]` prints the same table (or one key) for any pump file.",
        "",
        "## Pump file",
        "",
    ]
    rows = pump_rows(pump)
    top = [r for r in rows if "." not in r.key]
    lines += _md_table(top, "value")
    for section in SECTIONS:
        lines += ["", f"### `{section}`", ""]
        lines += _md_table([r for r in rows if r.key.split(".")[0] == section], "value")
    lines += ["", "## Study file", "",
              "Profile keys are written under `scenario.profile` (`<kind>.<key>` names the kind they belong",
              "to); design options under `design` (`{name: sobol, samples: 1024}`), each design taking",
              "some of them.", ""]
    lines += _md_table(study_rows(), None)
    return "\n".join(lines) + "\n"


def text_table(rows: list[KeyRow], width: int | None = None) -> str:
    """Plain-text columns for the terminal: key, unit, value, allowed, default, equation, meaning;
    ``width``: the longest value and allowed cell (longer ones cut with "..."), None: whole."""
    def cut(text: str) -> str:
        return text if width is None or len(text) <= width else text[: width - 3] + "..."

    titles = ("key", "unit", "value", "allowed", "default", "eq", "meaning")
    table = [titles] + [(r.key, r.unit, cut(r.value or "-"), cut(r.allowed), r.default, r.equation, r.meaning)
                        for r in rows]
    widths = [max(len(row[i]) for row in table) for i in range(len(titles) - 1)]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(row[:-1], widths)) + "  " + row[-1] for row in table)

"""What the commands print: the text of ``show``, ``clean``, ``verify`` and ``calibrate``.

Kept apart from the CLI so that the commands stay thin (parse, call, map errors to exit codes)
and the wording is tested without a subprocess.  SI inside; pressures become bar only here.
"""
from __future__ import annotations

import pandas as pd

from model.params import did_you_mean
from model.stops import Status

from . import store

__all__ = ["SHOW_COLUMNS", "SHOW_MAX_ROWS", "STATUSES", "ShowError", "show_text", "clean_line", "verify_lines",
           "calibration_lines"]

SHOW_COLUMNS = ("label", "status", "n_warnings", "warnings", "cracking_speed_rpm", "onset_speed_rpm", "regulated_pressure_pa",
                "max_gallery_pressure_pa", "min_eccentricity_pu", "max_valve_opening_pu", "oscillating",
                "stable", "unstable_from_rpm", "least_damped_frequency_hz",   # steady studies only
                "energy_saved_j", "wall_time_s")
VERIFY_LISTED = 20      # broken runs named one by one; the rest counted
SHOW_MAX_ROWS = 200     # above this, show prints a summary unless asked for rows
SHOW_SUMMARY_ROWS = 10  # the first rows a summary shows
# the statuses a run may have (model.stops.Status, and a combination the parameter checks refuse)
STATUSES = tuple(s.label for s in Status) + ("invalid",)
WARNINGS_FILTER = "warnings"   # --status warnings: the runs with warnings, whatever their status
_SORT_EXAMPLES = ("regulated_pressure_bar", "max_gallery_pressure_bar", "wall_time_s")


class ShowError(ValueError):
    """An option of ``show`` names a column or status the table does not have (one line)."""


def show_text(table: pd.DataFrame, *, all_columns: bool = False, all_runs: bool = False, head: int | None = None,
              sort: str | None = None, status: str | None = None, all_rows: bool = False, folder=None) -> str:
    """The metrics table: every column in SI units (``all_columns``), else SHOW_COLUMNS with the
    pressures in bar (``_pa`` columns renamed ``_bar``); ``all_runs`` puts run id and in_design first.

    ``status`` keeps the runs of one status (or ``warnings``: those with warnings), ``sort`` orders
    by a column (``-COL`` descending; a ``_bar`` name sorts by its ``_pa`` column; missing values
    last), ``head`` keeps the first rows.  A table of more than :data:`SHOW_MAX_ROWS` rows becomes
    a summary (counts by status and warning, then the first rows) unless ``head``, ``status`` or
    ``all_rows`` is given.  A table from before the warnings columns shows 0 and "" there.
    """
    table = store.with_warning_columns(table)
    total = len(table)
    if status is not None:
        table = _with_status(table, status)
    if sort is not None:
        table = _sorted(table, sort)
    shown = table if head is None else table.head(head)
    if head is None and status is None and not all_rows and len(table) > SHOW_MAX_ROWS:
        return _summary(table, _columns(table.head(SHOW_SUMMARY_ROWS), all_columns, all_runs), total, folder)
    if shown.empty and total:
        return f"no run {'with warnings' if status == WARNINGS_FILTER else f'with status {status}'} (of {total})" \
            if status is not None else f"no run shown (of {total})"
    return _render(_columns(shown, all_columns, all_runs))


def _columns(table: pd.DataFrame, all_columns: bool, all_runs: bool) -> pd.DataFrame:
    if all_columns:
        return table
    first = ("run_id", "in_design") if all_runs else ()
    table = table[[c for c in first + SHOW_COLUMNS if c in table.columns]].copy()
    pressures = [c for c in table.columns if c.endswith("_pa")]
    table[pressures] = table[pressures] * 1e-5
    return table.rename(columns={c: c.removesuffix("_pa") + "_bar" for c in pressures})


def _render(table: pd.DataFrame) -> str:
    with pd.option_context("display.max_rows", None, "display.max_columns", None, "display.width", 250,
                           "display.float_format", "{:.6g}".format):
        return table.to_string(index=False)


def _with_status(table: pd.DataFrame, status: str) -> pd.DataFrame:
    allowed = list(dict.fromkeys([*STATUSES, *table["status"].dropna().astype(str), WARNINGS_FILTER]))
    if status not in allowed:
        raise ShowError(f"--status: got {status!r}; allowed: {', '.join(allowed)}" + did_you_mean(status, allowed))
    if status == WARNINGS_FILTER:
        return table[table["n_warnings"] > 0]
    return table[table["status"] == status]


def _sorted(table: pd.DataFrame, sort: str) -> pd.DataFrame:
    descending = sort.startswith("-")
    name = sort[1:] if descending else sort
    column = name.removesuffix("_bar") + "_pa" if name.endswith("_bar") and name not in table.columns else name
    if column not in table.columns:
        shown = [*table.columns, *(c.removesuffix("_pa") + "_bar" for c in table.columns if c.endswith("_pa"))]
        raise ShowError(f"--sort: got {sort!r}; allowed: a column of the table (-COL: descending), e.g. "
                        f"{', '.join(c for c in _SORT_EXAMPLES if c in shown)}" + did_you_mean(name, shown))
    return table.sort_values(column, ascending=not descending, na_position="last", kind="stable")


def _summary(table: pd.DataFrame, first: pd.DataFrame, total: int, folder) -> str:
    """Counts of a big table by status and warning code, then its first rows, and how to see more."""
    by_status = table["status"].astype(str).value_counts()
    lines = [f"{total} run(s): " + ", ".join(f"{n} {s}" for s, n in by_status.items())
             + f"; {int((table['n_warnings'] > 0).sum())} with warnings"]
    counts = store.warning_counts(table)
    if counts:
        lines.append("warnings: " + ", ".join(f"{n} {code}" for code, n in counts.items()))
    where = f"vdop-doe show {folder}" if folder is not None else "show"
    lines += [f"first {len(first)} row(s):", _render(first),
              f"more than {SHOW_MAX_ROWS} rows: {where} --head N, --status STATUS (or warnings), --sort COL, "
              "or --all-rows for every row"]
    return "\n".join(lines)


def clean_line(root, done, *, keep_current: bool) -> str:
    """One line: what ``store.clean`` removed and how much it freed."""
    what = "archived run(s)" if keep_current else "run(s), the tables, manifest and recordings"
    return (f"{root}: removed {done.runs} {what}: {done.files} file(s), {store.format_size(done.bytes)} freed"
            + (f"; left alone {done.kept_foreign} file(s) vdop-doe did not write" if done.kept_foreign else ""))


def verify_lines(root, found, *, repaired: bool = True) -> tuple[list[str], bool]:
    """(lines, sound) of ``store.verify``'s findings: each broken run (the first VERIFY_LISTED) and
    study file, then a summary; ``repaired`` False: checked without repairing (a read-only folder)."""
    lines = [f"  broken: {'file' if run_id.endswith('.parquet') else 'run'} {run_id}: {reason}"
             for run_id, reason in found.broken[:VERIFY_LISTED]]
    if len(found.broken) > VERIFY_LISTED:
        lines.append(f"  ... {len(found.broken) - VERIFY_LISTED} more")
    lines += [f"  broken: {path.name} {reason}" for path, reason in found.files]
    if not found.broken and not found.files:
        return lines + [f"{root}: {found.checked} run(s) verified, every file sound"], True
    if not repaired:
        lines.append(f"{root}: {found.checked} run(s) checked, {len(found.broken)} broken, {len(found.files)} study "
                     "file(s) broken; nothing repaired (the folder cannot be written here): `vdop-doe verify` "
                     "where it can be written takes them out, and the next `vdop-doe run` redoes them")
        return lines, False
    lines.append(f"{root}: {found.checked} run(s) checked, {len(found.broken)} broken (taken out of the store), "
                 f"{len(found.files)} study file(s) broken; the next `vdop-doe run` of the study redoes and "
                 "rewrites them")
    return lines, False


def calibration_lines(cal, result, paths: dict) -> list[str]:
    """The fit in a few lines: starts, evaluations, cost, Jacobian rank; each parameter (bounds hit
    flagged), each target with its residual; the notes; where the pump file and report went."""
    lines = [f"{cal.name}: {len(result.starts)} start(s), {result.evaluations} point(s), "
             f"{result.runs_executed} run(s) executed now; cost {result.cost:.4g}; Jacobian rank "
             f"{result.rank}/{len(cal.parameters)}; {result.wall_s:.1f} s"]
    lines += [f"  {row.parameter} = {row.value:.6g}" + (f"  (at its {row.bound_hit} bound)" if row.bound_hit else "")
              for row in result.parameters.itertuples(index=False)]
    lines += [f"  {row.target}: {row.model:.5g} {row.unit} (target {row.value:.5g}), residual {row.residual:+.3g}"
              for row in result.targets.itertuples(index=False)]
    lines += [f"note: {note}" for note in result.notes]
    lines.append(f"fitted pump: {paths['pump']}" + (f" and {paths['pump_copy']}" if "pump_copy" in paths else ""))
    lines.append(f"report: {paths['report']}")
    return lines

"""Events of the compiled Radau: the event functions of the current modes, their roots on a step's
dense output, and the stop transitions (snap, hold, release) of :mod:`model.stops`.

As :mod:`model.compiled.radau`, the functions that call the layout-dependent ones are templates
compiled once per state layout (:func:`model.compiled.driver._solver_namespace`).
"""
from __future__ import annotations

import numpy as np

from ..stops import CRACK_CLOSE, CRACK_OPEN, FREE, LOWER, UPPER
from .kernels_jit import (_event_code, _jit, _release_event_value, _release_margin, _settled_mode,
                          _stop_event_value, _transition_kind)
from .radau import _EPS, _at, _dense, _static


@_jit
def _event_value(kind, body, t, y, seg, lower, upper, overlap, table, kc):
    """Value of one event function: 0 lower stop, 1 upper stop, 2 / 4 release from the lower / upper
    stop (static force beyond PumpSystem.release_margin), 3 crack."""
    if kind == 0 or kind == 1:
        return _stop_event_value(kind == 1, y[2 * body], lower[body], upper[body])
    if kind == 2 or kind == 4:
        f_s, f_r = _static(seg[1] + seg[2] * (t - seg[0]), y, table, _at(seg, t, kc))
        margin = _release_margin(kc.k_s if body == 0 else kc.k_r, upper[body])
        return _release_event_value(f_s if body == 0 else f_r, LOWER if kind == 2 else UPPER, margin)
    return y[0] - overlap


@_jit
def _active_events(mode, overlap, y, ev_kind, ev_body, ev_dir):
    """The event functions of the current modes (solver._event_functions); returns their count.

    The crack event is one-way, as in the reference: only the crossing back from the side the spool
    is on (beyond the overlap, or on it and opening), since after a restart on its root the event
    function is ~0 -- exactly 0 when the root lands on the overlap -- and a two-way event would
    fire again at the same instant until the run ends 'chattering'.
    """
    m = 0
    for body in range(2):
        if mode[body] == FREE:
            ev_kind[m], ev_body[m], ev_dir[m] = 0, body, -1.0
            ev_kind[m + 1], ev_body[m + 1], ev_dir[m + 1] = 1, body, 1.0
            m += 2
        else:
            ev_kind[m], ev_body[m] = (2 if mode[body] == LOWER else 4), body
            ev_dir[m] = 1.0 if mode[body] == LOWER else -1.0
            m += 1
    if overlap > 0.0 and mode[0] == FREE:
        cracked = y[0] > overlap or (y[0] == overlap and y[1] > 0.0)
        ev_kind[m], ev_body[m], ev_dir[m] = 3, 0, (-1.0 if cracked else 1.0)
        m += 1
    return m


@_jit
def _crossed(g_old, g_new, direction):
    """scipy's find_active_events for one event."""
    up = g_old <= 0.0 and g_new >= 0.0
    down = g_old >= 0.0 and g_new <= 0.0
    return (up and direction > 0.0) or (down and direction < 0.0) or ((up or down) and direction == 0.0)


@_jit
def _event_root(kind, body, ta, ga, tb, gb, h, y_old, q, seg, lower, upper, overlap, table, kc, yw):
    """Illinois root of an event function on the dense output of the step [ta, ta + h].

    Returns the bracket end on the far side of the crossing, so that after the transition the
    event function has its new sign (a released body's force points away from the stop).
    """
    if ga == 0.0:
        return ta
    t0 = ta
    a, fa, b, fb = ta, ga, tb, gb
    side = 0
    for _ in range(200):
        if b - a <= 4.0 * _EPS * max(abs(a), abs(b), 1.0):
            break
        c = b if fb == fa else (a * fb - b * fa) / (fb - fa)
        if not (a < c < b):
            c = 0.5 * (a + b)
        _dense(c, t0, h, y_old, q, yw)
        fc = _event_value(kind, body, c, yw, seg, lower, upper, overlap, table, kc)
        if fc == 0.0:
            return c
        if fc * fb > 0.0:
            b, fb = c, fc
            if side == -1:
                fa *= 0.5
            side = -1
        else:
            a, fa = c, fc
            if side == 1:
                fb *= 0.5
            side = 1
    return b


@_jit
def _push_event(ev_t, ev_c, nev, t, code):
    if nev == len(ev_t):
        new_t = np.empty(2 * len(ev_t))
        new_c = np.empty(2 * len(ev_c), dtype=np.int64)
        new_t[:nev] = ev_t
        new_c[:nev] = ev_c
        ev_t, ev_c = new_t, new_c
    ev_t[nev] = t
    ev_c[nev] = code
    return ev_t, ev_c, nev + 1


@_jit
def _settle(n_rpm, y, t, mode, skip, lower, upper, table, kc, ev_t, ev_c, nev):
    """solver._Modes.settle: hold a body at a stop while its force pushes into it; log changes."""
    f_s, f_r = _static(n_rpm, y, table, kc)
    changed = False
    for body in range(2):
        if skip[body]:
            continue
        force = f_s if body == 0 else f_r
        old = mode[body]
        new = _settled_mode(y[2 * body], y[2 * body + 1], force, lower[body], upper[body])
        if new != old:
            mode[body] = new
            ev_t, ev_c, nev = _push_event(ev_t, ev_c, nev, t, _event_code(body, _transition_kind(old, new)))
            changed = True
    return changed, ev_t, ev_c, nev


@_jit
def _transition(y, t, n_rpm, mode, fired, m_ev, ev_kind, ev_body, skip, lower, upper, table, kc,
                ev_t, ev_c, nev):
    """solver._at_event: snap bodies that reached a stop, release those whose force reversed, settle."""
    skip[0] = skip[1] = False
    for e in range(m_ev):
        if fired[e]:
            body = ev_body[e]
            if ev_kind[e] == 0:
                y[2 * body], y[2 * body + 1] = lower[body], 0.0
            elif ev_kind[e] == 1:
                y[2 * body], y[2 * body + 1] = upper[body], 0.0
            elif ev_kind[e] == 2 or ev_kind[e] == 4:
                skip[body] = True
    for e in range(m_ev):
        if fired[e] and ev_kind[e] == 3:
            ev_t, ev_c, nev = _push_event(ev_t, ev_c, nev, t, _event_code(0, CRACK_OPEN if y[1] > 0.0 else CRACK_CLOSE))
    for body in range(2):
        if skip[body]:
            kind = _transition_kind(mode[body], FREE)
            mode[body] = FREE
            ev_t, ev_c, nev = _push_event(ev_t, ev_c, nev, t, _event_code(body, kind))
    _, ev_t, ev_c, nev = _settle(n_rpm, y, t, mode, skip, lower, upper, table, kc, ev_t, ev_c, nev)
    return ev_t, ev_c, nev

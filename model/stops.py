"""The end stops, defined once: modes, events, statuses, the hold/release rule and the stability cap.

Both integrators (:mod:`model.solver` in plain Python, :mod:`model.compiled` compiled by numba) call
the functions of this module, so "held", "released", which event a transition is and how a step
is capped cannot differ between them.

* A body is **free** (both its states integrate) or **held** at its lower or upper stop (position
  fixed, velocity zero).  A free body that reaches a stop is stopped there and held while its
  static force pushes into the stop (:func:`settled_mode`).
* A held body is **released** when its static force points away from the stop by more than
  :func:`release_margin` (the spring force of RELEASE_STROKES of its stroke), so a body held with
  exactly zero force stays held instead of looping between hit and release.
* The stop events fire EVENT_EPS strokes beyond a stop; with a spool overlap, the spool's crossing
  of it is an event too (the valve cracks open / closes).
* Radau is L-stable: a step long against an unstable mode damps it, so both integrators cap the
  step at STABILITY_CAP / |lambda| over the Jacobian's unstable eigenvalues (:func:`stability_cap`).

Events are typed: an :class:`Event` is a code ``body * 8 + kind`` with one table of names (the
compiled solver logs the codes); statuses likewise (:class:`Status`).  Nothing parses their text.
"""
from __future__ import annotations

import math
from enum import IntEnum

import numpy as np

__all__ = ["FREE", "LOWER", "UPPER", "SPOOL", "RING", "BODY_NAMES", "HIT_LOWER", "HIT_UPPER", "LEAVE_LOWER",
           "LEAVE_UPPER", "CRACK_OPEN", "CRACK_CLOSE", "Event", "Status", "EVENT_EPS", "RELEASE_STROKES",
           "STABILITY_CAP", "event_code", "settled_mode", "transition_kind", "stop_event_value",
           "release_event_value", "release_margin", "stability_cap"]

FREE, LOWER, UPPER = 0, 1, 2
SPOOL, RING = 0, 1
BODY_NAMES = ("spool", "ring")
# event kinds; an event's code is body * 8 + kind
HIT_LOWER, HIT_UPPER, LEAVE_LOWER, LEAVE_UPPER, CRACK_OPEN, CRACK_CLOSE = range(6)
_KIND_TEXT = ("hits lower stop", "hits upper stop", "leaves lower stop", "leaves upper stop", "cracks open",
              "closes")
EVENT_EPS = 1e-12        # [strokes] the stop events fire this far beyond a stop
RELEASE_STROKES = 1e-12  # [strokes of spring force] by which a held body's force must point away to release it
STABILITY_CAP = 0.5      # h |lambda| limit for unstable modes


class Event(IntEnum):
    """A stop event (the code the compiled solver logs: body * 8 + kind)."""

    SPOOL_HITS_LOWER_STOP = 0
    SPOOL_HITS_UPPER_STOP = 1
    SPOOL_LEAVES_LOWER_STOP = 2
    SPOOL_LEAVES_UPPER_STOP = 3
    SPOOL_CRACKS_OPEN = 4
    SPOOL_CLOSES = 5
    RING_HITS_LOWER_STOP = 8
    RING_HITS_UPPER_STOP = 9
    RING_LEAVES_LOWER_STOP = 10
    RING_LEAVES_UPPER_STOP = 11

    @property
    def body(self) -> int:
        return int(self) // 8

    @property
    def kind(self) -> int:
        return int(self) % 8

    @property
    def label(self) -> str:
        """The event in words, e.g. 'spool hits lower stop' (for people; no code reads it)."""
        return f"{BODY_NAMES[self.body]} {_KIND_TEXT[self.kind]}"

    @property
    def is_hit(self) -> bool:
        return self.kind in (HIT_LOWER, HIT_UPPER)

    @classmethod
    def of(cls, body: int, kind: int) -> "Event":
        return cls(event_code(body, kind))

    def __str__(self) -> str:
        return self.label


class Status(IntEnum):
    """How an integration ended; ``label`` is the status stored with a run."""

    OK = 0
    FAILED = -1
    TIMEOUT = -2
    CHATTER = -3

    @property
    def label(self) -> str:
        return _STATUS_LABELS[self]

    def __str__(self) -> str:
        return self.label


_STATUS_LABELS = {Status.OK: "ok", Status.FAILED: "failed", Status.TIMEOUT: "timeout", Status.CHATTER: "chattering"}


# -- the rules, as scalar functions that numba compiles unchanged -------------------------------------
def event_code(body, kind):
    """The code of an event: body * 8 + kind."""
    return body * 8 + kind


def settled_mode(x, v, force, lower, upper):
    """The mode of a body at rest-or-moving state (x, v) with static force ``force``.

    Held at a stop while it is on (or beyond) it, not moving away, and its force pushes into it;
    free otherwise.
    """
    if x <= lower and v <= 0.0 and force <= 0.0:
        return LOWER
    if x >= upper and v >= 0.0 and force >= 0.0:
        return UPPER
    return FREE


def transition_kind(old, new):
    """The event kind of a change of mode old -> new (old != new)."""
    if new == LOWER:
        return HIT_LOWER
    if new == UPPER:
        return HIT_UPPER
    return LEAVE_LOWER if old == LOWER else LEAVE_UPPER


def stop_event_value(upper_side, x, lower, upper):
    """The event function of reaching a stop: zero EVENT_EPS strokes beyond the lower stop
    (``upper_side`` False, falling through it) or the upper one (True, rising through it)."""
    if upper_side:
        return x - upper - EVENT_EPS * upper
    return x - lower + EVENT_EPS * upper


def release_event_value(force, held_at, margin):
    """The event function of a release: zero where the held body's static force points away from
    its stop (held_at LOWER or UPPER) by the margin (rising through it at the lower stop)."""
    return force + (-margin if held_at == LOWER else margin)


def release_margin(spring_rate, stroke):
    """[N] by which a held body's static force must point away from its stop to release it."""
    return RELEASE_STROKES * spring_rate * stroke


def stability_cap(jac, held):
    """Largest step h with h |lambda| <= STABILITY_CAP over the unstable eigenvalues of the 4x4
    Jacobian (inf if none); a 5x5 one (the chamber's P2
    the fifth state): the eigenvalues of its free block.

    Radau IIA(5) damps a mode by ~4e-4 (h|lambda|)^6 per step, so at h|lambda| = 0.5 only growth
    rates below ~1e-2/s of a 250 Hz mode would be lost.  A held body's rows are zero, so its
    eigenvalues are 0 and the free body's 2x2 block decides; with both free the Routh-Hurwitz
    test screens out the (usual) stable case before any eigenvalue is computed.
    """
    if jac.shape[0] != 4:
        # with the chamber's P2 (5 states): it is never held, a held body's two states drop out,
        # and the eigenvalues of the free block decide
        if not np.isfinite(jac).all():
            return np.inf
        n5 = jac.shape[0]
        idx = np.empty(n5, dtype=np.int64)
        m5 = 0
        for i in range(n5):
            if i >= 4 or not held[i // 2]:
                idx[m5] = i
                m5 += 1
        sub = np.empty((m5, m5), dtype=np.complex128)
        for i in range(m5):
            for j in range(m5):
                sub[i, j] = jac[idx[i], idx[j]]
        lam5 = np.linalg.eigvals(sub)
        cap5 = np.inf
        for i in range(len(lam5)):
            if lam5[i].real > 0.0:
                cap5 = min(cap5, STABILITY_CAP / abs(lam5[i]))
        return cap5
    if (held[0] and held[1]) or not np.isfinite(jac).all():  # non-finite: Newton fails on its own
        return np.inf
    if held[0] or held[1]:
        i = 2 if held[0] else 0
        tr = jac[i, i] + jac[i + 1, i + 1]
        det = jac[i, i] * jac[i + 1, i + 1] - jac[i, i + 1] * jac[i + 1, i]
        if tr < 0.0 and det > 0.0:
            return np.inf
        disc = 0.25 * tr * tr - det
        if disc < 0.0:  # complex pair tr/2 +- i*sqrt(-disc), |lambda| = sqrt(det)
            return STABILITY_CAP / math.sqrt(det) if tr > 0.0 else np.inf
        big = 0.5 * tr + math.sqrt(disc)
        return STABILITY_CAP / big if big > 0.0 else np.inf
    # characteristic polynomial l^4 + a1 l^3 + a2 l^2 + a3 l + a4 (Faddeev-LeVerrier)
    n = 4
    m = np.eye(n)
    am = np.zeros((n, n))
    a = np.zeros(n + 1)
    for k in range(1, n + 1):
        for i in range(n):  # am = jac @ m, by loops: no BLAS, no thread-count dependence
            for j in range(n):
                acc = 0.0
                for q in range(n):
                    acc += jac[i, q] * m[q, j]
                am[i, j] = acc
        a[k] = -np.trace(am) / k
        m[:, :] = am
        for i in range(n):
            m[i, i] += a[k]
    a1, a2, a3, a4 = a[1], a[2], a[3], a[4]
    if a1 > 0.0 and a2 > 0.0 and a3 > 0.0 and a4 > 0.0 and a1 * a2 > a3 and a3 * (a1 * a2 - a3) > a1 * a1 * a4:
        return np.inf
    lam = np.linalg.eigvals(jac.astype(np.complex128))
    cap = np.inf
    for i in range(len(lam)):
        if lam[i].real > 0.0:
            cap = min(cap, STABILITY_CAP / abs(lam[i]))
    return cap


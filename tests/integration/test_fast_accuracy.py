"""The fast solver (model/fast.py) against tight reference solutions, run by run.

Where the expected values come from: ``tests/data/fast_reference.npz``, written by
``tests/data/make_fast_reference.py`` (its docstring says exactly how): the reference solver
(scipy Radau, plain-Python right-hand side, rtol 1e-9, atol 1e-12 strokes) through
``model.simulate.simulate`` for the shipped reference pump (configs/pumps/reference.yaml) and the
first 35 designs of a 100-point Latin hypercube around it (springs, areas, diameters x0.5..1.5;
damping x0.01..1.5, so that some runs develop the 200-250 Hz limit cycle of docs/model.md, "Known
behaviour of the reference set"), each on the dyno-like cycle and on the thesis ramp 700 -> 4000
rpm, in 60 s (the 600 s of the thesis cost the Python reference hours on its limit cycles): 72 runs.  A fifth of the designs is integrated a second time by a different
integrator family, scipy's LSODA (Adams/BDF), at the same tolerances, so the fast solver (a port of
Radau) is also judged against a solution that shares none of its method.  Three runs are
recomputed live on a 60 s excerpt, series and every metric, so the fixture cannot go stale
silently; its provenance (model version, pump hash, profiles, a behavioural fingerprint of the
kernels) is checked too, and the source hashes of every model module name what changed when it
does.  The fast solver runs with its defaults (``solver="fast"``, no options), as a study would.

Every test runs on a second fixture too, ``tests/data/fast_reference_physics.npz`` (the same
generator, ``--sample physics``): the physics beyond the thesis, i.e. the compressible spring
chamber (``configs/pumps/reference_chamber.yaml``, P2 a state, the thesis damping: unstable from
~3100 rpm) and Wilson slip leakage (``configs/pumps/reference_leakage.yaml``), each with designs
around it (the chamber's also varying its volume and bulk modulus, the leakage pump's its slip
coefficient), on the same two profiles (but the chamber pump's own dyno run, which the reference
cannot finish: make_fast_reference.PHYSICS), with the same windows and tolerances; it stores two more
series, the spring-chamber pressure P2 / per_unit.pressure and the leakage flow Q_leak /
per_unit.flow, held to the same 0.005 pu.  Its runs' ids carry the family (``chamber-ref-ramp``,
``leakage-2-dyno``); the main fixture's keep theirs (``ref-dyno``, ``12-ramp``).

What is compared, and why these tolerances:

* **Series** P_g/per_unit.pressure, e/e_max, h/d_h on the 10 Hz grid: max abs difference <= 0.005
  pu (the 0.5 % accuracy target) over the compared window, which the references choose:
  - it ends where the loop first turns unstable (an eigenvalue of the loop linearised at the static
    equilibrium of the profile's speed with a positive real part, ``unstable_start``) or where
    either reference's first sustained oscillation starts (``lc_start``: reversals of P_g by more
    than 0.0025 pu, read from its dense samples, at >= 5 Hz for >= 1 s), whichever is first.  From
    there on a perturbation grows as e^(sigma t): an oscillation grows out of each solver's own
    error, and two correct solutions part by that error times the growth (Radau and LSODA by
    4e-3 pu).  Every sustained oscillation of the sample starts 0.4-6 s after the onset, which a
    test checks.  A limit cycle is then compared by what does not depend on its phase (next item).
  - it leaves out where the stop contacts of the fast solver and the reference part
    (``parted_contacts``): a grazing contact, which one solution touches and the other misses by
    less than a tolerance, puts the two on different branches until the loop has settled (12-ramp:
    a nearly undamped ring, zeta 0.011, bouncing on its stop at start-up).  The reference's events
    up to the window's end are stored; the parted intervals are few, which a test checks.
  Where the fast solver oscillates, the runs are stored as excerpts (up to 4 s past its oscillation
  start; the fast solver only chooses how far the references integrate, never what is compared).
* **Metrics**, every run: the ``oscillating`` flag identical; ripple within 5 % or 0.005 pu; max/min
  gallery pressure, min eccentricity and max valve opening within 0.005 pu or, in a limit
  cycle (extremes of the cycle), 5 %; cracking and onset speed within 0.5 %; cycle and
  fixed-pump energy within 0.5 %, energy saved within 0.5 % of the fixed-pump energy.  These
  are properties of the continuous solution (model/metrics.py samples it densely, so a solver's
  step pattern does not enter them).  The regulated pressure is a mean over the 10 Hz grid, which
  samples a limit cycle at arbitrary phases, so it is compared only on runs without one.
* **The two references** (Radau, LSODA) agree with each other to 1e-4 pu over the window and in
  the oscillation flag, and in speeds and energies to 1e-4 relative (2e-3 for energy over an
  excerpt with a sustained oscillation, whose onset grows out of round-off): the fixture's own
  error bar, 50 x (2.5 x) below the tolerance.
"""
from __future__ import annotations

import importlib.util
import json
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from model import MODEL_VERSION
from model.simulate import Scenario, simulate

DATA = Path(__file__).resolve().parents[1] / "data"
TOL_PU = 0.005
RIPPLE_REL = 0.05
LIVE_EXCERPT_S = 60.0
REFERENCES_PU = 1e-4    # Radau against LSODA, both at rtol 1e-9
REFERENCES_REL = 1e-4   # their speeds and energies, relative
REFERENCES_CYCLE_REL = 2e-3  # energy over an excerpt holding a sustained oscillation (see the cross test)
EVENT_TIME_TOL_S = 1e-3  # the same stop contact in two solutions: matched contacts of the sample lie <= 6e-4 s
                         # apart (a release where the force turns slowly), and 1e-3 s is well below the
                         # shortest interval between two contacts (12 ms: 12-ramp's ring bouncing)
RECOVERY_S = 1.0         # after contacts part: ten decay times of the sample's least damped mode

_spec = importlib.util.spec_from_file_location("make_fast_reference", DATA / "make_fast_reference.py")
gen = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(gen)

# the fixtures, one per sample of the generator: "main" (tests/data/fast_reference.npz) and "physics"
# (tests/data/fast_reference_physics.npz: the spring chamber and leakage); every test below runs on both
SAMPLES = tuple(gen.SAMPLES)
FIXTURE = gen.MAIN.out


def _hint(name: str) -> str:
    return f"python tests/data/make_fast_reference.py --jobs 2 --sample {name}"


@lru_cache(maxsize=None)
def fixture(name: str = "main") -> dict:
    sample = gen.SAMPLES[name]
    if not sample.out.is_file():
        pytest.fail(f"{sample.out} is missing: {_hint(name)}")
    return gen.load(sample.out, sample)


def n_runs(name: str = "main") -> int:
    return len(fixture(name)["design"]) if gen.SAMPLES[name].out.is_file() else 0


def runs() -> list[tuple[str, int]]:
    """(sample, run index) of every stored run of every fixture there is."""
    return [(name, i) for name in SAMPLES for i in range(n_runs(name))]


def run_id(name: str, i: int) -> str:
    fx = fixture(name)
    return gen.SAMPLES[name].run_id(str(fx["family"][i]), int(fx["design"][i]), str(fx["profile"][i]))


def ids(name: str = "main") -> list[str]:
    return [run_id(name, i) for i in range(n_runs(name))]


def _family(name: str, i: int):
    return gen.SAMPLES[name].family(str(fixture(name)["family"][i]))


@lru_cache(maxsize=None)
def case(name: str, i: int):
    """(pump, excerpt profile) of run i of a fixture."""
    fx = fixture(name)
    family = _family(name, i)
    pump = family.design_pump(int(fx["design"][i]), fx["families"][family.name]["design_matrix"])
    return pump, gen.excerpt(gen.profiles()[str(fx["profile"][i])], float(fx["t_end"][i]))


@lru_cache(maxsize=None)
def fast_run(name: str, i: int):
    """(pu series, metrics, (n, 2) [time, code] events) of the fast solver on run i, with its
    defaults as a study runs it."""
    pump, prof = case(name, i)
    result = simulate(pump, Scenario(prof, gen.OUTPUT_RATE_HZ), solver="fast")
    assert result.success, result.message
    events = np.array([[t, int(code)] for t, code in result.events], dtype=float).reshape(-1, 2)
    return gen.pu_series(pump, result.timeseries, gen.SAMPLES[name]), result.metrics, events


def parted_contacts(ref: np.ndarray, got: np.ndarray) -> list[tuple[float, float]]:
    """Intervals [start, end] where the stop contacts of two solutions part.

    ``ref`` and ``got`` are (n, 2) [time s, Event code] lists.  Events are matched in order (same
    code, times within EVENT_TIME_TOL_S); at the first that does not match, one solution touches
    a stop the other misses -- a grazing contact, decided by less than a solver's tolerance -- and
    the two follow different branches.  The interval runs from there until neither solution has
    had an event for RECOVERY_S (the stable loop forgets the difference meanwhile: 1 s is ten decay
    times of the least damped mode of the sample, sigma ~ 10 /s); matching then resumes.
    """
    out, i, j = [], 0, 0
    while i < len(ref) or j < len(got):
        if i < len(ref) and j < len(got) and ref[i, 1] == got[j, 1] and abs(ref[i, 0] - got[j, 0]) <= EVENT_TIME_TOL_S:
            i, j = i + 1, j + 1
            continue
        start = min(ref[i, 0] if i < len(ref) else np.inf, got[j, 0] if j < len(got) else np.inf)
        times = np.sort(np.concatenate((ref[i:, 0], got[j:, 0])))
        quiet = np.flatnonzero(np.diff(times) > RECOVERY_S)
        last = times[quiet[0]] if len(quiet) else times[-1]
        out.append((float(start), float(last + RECOVERY_S)))
        i = int(np.searchsorted(ref[:, 0], last, side="right"))
        j = int(np.searchsorted(got[:, 0], last, side="right"))
    return out


def window(name: str, i: int) -> np.ndarray:
    """The compared samples of run i, chosen by the references: before the loop first turns
    unstable (``unstable_start``: an eigenvalue of the loop linearised at the static equilibrium
    of the profile's speed has a positive real part) and before the first sustained oscillation of
    either reference (Radau, LSODA) -- past the first of these, perturbations grow as e^(sigma t),
    so two correct solutions part by their own errors times that growth -- less the intervals
    where the fast solver's stop contacts part from the reference's (:func:`parted_contacts`)."""
    fx = fixture(name)
    start = min(fx["lc_start"][i], fx["unstable_start"][i])
    k = np.flatnonzero(fx["cross_index"] == i)
    if len(k):
        start = min(start, fx["cross_start"][k[0]])
    t = np.arange(fx["series"][i].shape[1]) / gen.OUTPUT_RATE_HZ
    keep = t < start
    for a, b in parted(name, i):
        keep &= (t < a) | (t > b)
    return keep


def parted(name: str, i: int) -> list[tuple[float, float]]:
    """Where the fast solver's contacts part from the reference's within run i's window."""
    fx = fixture(name)
    ref = fx["window_events"][i]
    got = fast_run(name, i)[2]
    end = fx["window_end"][i]
    return parted_contacts(ref[ref[:, 0] < end], got[got[:, 0] < end])


def matched_events(name: str, i: int) -> int:
    """The reference's window events that the fast solver matches (outside the parted intervals)."""
    fx = fixture(name)
    ref = fx["window_events"][i]
    ref = ref[ref[:, 0] < fx["window_end"][i]]
    keep = np.ones(len(ref), bool)
    for a, b in parted(name, i):
        keep &= (ref[:, 0] < a) | (ref[:, 0] > b)
    return int(keep.sum())


def series_error(name: str, i: int, ref: np.ndarray | None = None) -> np.ndarray:
    """Max abs difference per series [pu] over the compared window of run i."""
    fx = fixture(name)
    got, ref = fast_run(name, i)[0], fx["series"][i] if ref is None else ref
    assert got.shape == ref.shape
    return np.abs(got - ref)[:, window(name, i)].max(axis=1, initial=0.0)


RUNS = runs()
RUN_IDS = [run_id(*r) for r in RUNS]


# -- provenance -------------------------------------------------------------------------------
@pytest.mark.parametrize("name", SAMPLES)
def test_fixture_matches_this_model(name):
    """A fixture made for another model/pump/profile is stale: regenerate, do not loosen tolerances."""
    fx = fixture(name)
    sample = gen.SAMPLES[name]
    hint = f"fixture is stale: {_hint(name)}"
    # a later model version counts only if the generator lists it as keeping the fixtures' physics --
    # which the fingerprint below and the live runs check
    assert MODEL_VERSION in gen.PHYSICS_COMPATIBLE_VERSIONS, hint
    assert str(fx["model_version"]) in gen.PHYSICS_COMPATIBLE_VERSIONS, hint
    assert str(fx["profiles_hash"]) == gen.profiles_hash(), hint
    assert sorted(fx["families"]) == sorted(f.name for f in sample.families), hint
    for family in sample.families:
        stored = fx["families"][family.name]
        assert str(stored["pump_hash"]) == gen.pump_hash(family.pump(), family.keys_added_since), (family.name, hint)
        assert tuple(stored["factors"]) == family.factor_names, (family.name, hint)
        np.testing.assert_allclose(gen.physics_fingerprint(stored["design_matrix"], family), stored["fingerprint"],
                                   rtol=1e-12, atol=0,
                                   err_msg=f"{family.name}: {hint}; modules changed since: {changed_modules(name)}")
    assert float(fx["tight_rtol"]) <= 1e-9 and float(fx["tight_atol_pu"]) <= 1e-12
    assert (fx["status"] == "ok").all(), "a reference run did not finish"
    assert (fx["cross_status"] == "ok").all(), "a cross-check run did not finish"


def changed_modules(name: str = "main") -> list[str]:
    """The model modules whose source differs from the fixture's (information for a failure message)."""
    stored = json.loads(str(fixture(name)["source_hashes"]))
    now = json.loads(gen.source_hashes())
    return sorted(m for m in set(stored) | set(now) if stored.get(m) != now.get(m))


@pytest.mark.parametrize("name", SAMPLES)
def test_sample_covers_limit_cycles_and_oscillation(name):
    fx = fixture(name)
    sample = gen.SAMPLES[name]
    want = sample.coverage
    n = n_runs(name)
    assert n == len(sample.cases())
    osc = fx["metrics"][:, list(fx["metric_names"]).index("oscillating")]
    assert np.isfinite(fx["lc_start"]).sum() >= want["sustained"]      # sustained oscillations, by the reference
    assert (osc == 1).sum() >= want["oscillating"] and (osc == 0).sum() >= want["steady"]
    # no vacuous comparison: every run has at least 2 s of compared samples
    assert min(window(name, i).sum() for i in range(n)) >= 2 * gen.OUTPUT_RATE_HZ
    # the cross-checked subset holds sustained oscillations too (where the sample has them)
    assert np.isfinite(fx["lc_start"][fx["cross_index"]]).sum() >= want["cross_sustained"]
    # stop contacts are compared: most runs have some in their window, and most match throughout
    assert sum(len(e) > 2 for e in fx["window_events"]) >= n // 2
    assert sum(not parted(name, i) for i in range(n)) >= n - want["parted"]
    for key in want.get("unstable_runs", ()):      # runs whose window the instability onset ends
        i = ids(name).index(key)
        assert np.isfinite(fx["unstable_start"][i]) and fx["window_end"][i] <= fx["unstable_start"][i], key


@pytest.mark.parametrize("name", SAMPLES)
def test_every_sustained_oscillation_follows_an_instability(name):
    """The window's physical premise: each reference's sustained oscillation starts after the loop,
    linearised at the static equilibrium of the profile's speed, has turned unstable (by less than
    LC_EXCERPT_S), and a run whose loop stays stable has none."""
    fx = fixture(name)
    for i in range(n_runs(name)):
        starts = [fx["lc_start"][i]]
        k = np.flatnonzero(fx["cross_index"] == i)
        if len(k):
            starts.append(fx["cross_start"][k[0]])
        for start in starts:
            if np.isfinite(start):
                assert fx["unstable_start"][i] < start < fx["unstable_start"][i] + gen.LC_EXCERPT_S + 4.0, run_id(name, i)
            else:
                assert not np.isfinite(fx["unstable_start"][i]) or fx["unstable_start"][i] > fx["t_end"][i] - 4.0, \
                    run_id(name, i)


def unstable_ramps() -> list[tuple[str, int]]:
    return [(name, i) for name, i in RUNS
            if fixture(name)["profile"][i] == "ramp" and np.isfinite(fixture(name)["unstable_start"][i])]


@pytest.mark.parametrize("name,i", unstable_ramps(), ids=[run_id(*r) for r in unstable_ramps()])
def test_stored_instability_onset_is_recomputed(name, i):
    """unstable_start is what the stability analysis gives now (the ramps with one)."""
    fx = fixture(name)
    pump, _ = case(name, i)
    got = gen.instability_start(pump, gen.profiles()[str(fx["profile"][i])], float(fx["t_end"][i]))
    assert np.isfinite(got) and got == pytest.approx(float(fx["unstable_start"][i]), abs=1e-9)


# -- run by run ---------------------------------------------------------------------------------
@pytest.mark.parametrize("name,i", RUNS, ids=RUN_IDS)
def test_series_within_half_a_percent(name, i):
    err = series_error(name, i)
    assert err.max() <= TOL_PU, dict(zip(gen.SAMPLES[name].series_names, err))


def _close(got, want, tol):
    if want is None or (isinstance(want, float) and np.isnan(want)):
        return got is None or np.isnan(got)
    return abs(got - want) <= tol


@pytest.mark.parametrize("name,i", RUNS, ids=RUN_IDS)
def test_metrics_agree(name, i):
    fx = fixture(name)
    pump, _ = case(name, i)
    ref = dict(zip(fx["metric_names"], fx["metrics"][i]))
    got = fast_run(name, i)[1]
    base = pump.per_unit.pressure
    limit_cycle = np.isfinite(fx["lc_start"][i])
    bad = []

    def check(metric, tol):
        want = float(ref[metric])
        value = got[metric]
        value = np.nan if value is None else float(value)
        if not _close(value, want, tol(want)):
            bad.append(f"{metric}: fast {value:.6g}, reference {want:.6g}")

    assert bool(got["oscillating"]) == bool(ref["oscillating"]), (got["ripple_pa"], ref["ripple_pa"])
    check("ripple_pa", lambda w: max(RIPPLE_REL * abs(w), TOL_PU * base))
    for metric in ("cracking_speed_rpm", "onset_speed_rpm"):
        check(metric, lambda w: TOL_PU * abs(w))
    for metric, unit in (("max_gallery_pressure_pa", base), ("min_gallery_pressure_pa", base),
                         ("min_eccentricity_pu", 1.0), ("max_valve_opening_pu", 1.0)):
        check(metric, lambda w, unit=unit: max(RIPPLE_REL * abs(w), TOL_PU * unit) if limit_cycle else TOL_PU * unit)
    for metric in ("cycle_energy_j", "fixed_pump_energy_j"):
        check(metric, lambda w: TOL_PU * abs(w))
    check("energy_saved_j", lambda w: TOL_PU * abs(float(ref["fixed_pump_energy_j"])))
    # the delivered share of the displaced flow (1 without leakage or relief): the 0.5 % target (the
    # main fixture predates the metric)
    if "volumetric_efficiency" in ref:
        check("volumetric_efficiency", lambda w: TOL_PU)
    if not limit_cycle:
        check("regulated_pressure_pa", lambda w: TOL_PU * base)
    assert not bad, bad


@pytest.mark.parametrize("name", SAMPLES)
def test_worst_case_over_the_sample(name):
    """One line per series with the largest error over all runs, and the stop events matched (shown
    with pytest -s)."""
    n = n_runs(name)
    errs = np.array([series_error(name, i) for i in range(n)])
    worst = errs.max(axis=0)
    names = gen.SAMPLES[name].series_names
    fx = fixture(name)
    in_window = sum(int((e[:, 0] < end).sum()) for e, end in zip(fx["window_events"], fx["window_end"]))
    print(f"\n{name}: fast vs tight reference, max abs error over the sample [pu]:",
          ", ".join(f"{s} {w:.2e} (run {ids(name)[k]})" for s, w, k in zip(names, worst, errs.argmax(axis=0))),
          f"; stop events matched {sum(matched_events(name, i) for i in range(n))} of {in_window}")
    assert worst.max() <= TOL_PU


# -- a second integrator family -------------------------------------------------------------------
def cross_runs() -> list[tuple[str, int]]:
    return [(name, k) for name in SAMPLES if gen.SAMPLES[name].out.is_file()
            for k in range(len(fixture(name)["cross_index"]))]


def cross_ids() -> list[str]:
    return [run_id(name, int(fixture(name)["cross_index"][k])) for name, k in cross_runs()]


@pytest.mark.parametrize("name,k", cross_runs(), ids=cross_ids())
def test_second_reference_agrees_and_fast_is_within_tolerance_of_it(name, k):
    """LSODA (Adams/BDF) against Radau: two integrator families, one solution; fast against both."""
    fx = fixture(name)
    i = int(fx["cross_index"][k])
    cross, ref = fx["cross_series"][k], fx["series"][i]
    names = list(fx["metric_names"])
    osc = names.index("oscillating")
    assert fx["cross_metrics"][k][osc] == fx["metrics"][i][osc]
    both = window(name, i) & (np.arange(ref.shape[1]) / gen.OUTPUT_RATE_HZ < fx["cross_start"][k])
    assert both.sum() >= 2 * gen.OUTPUT_RATE_HZ
    assert np.abs(cross - ref)[:, both].max() <= REFERENCES_PU
    assert series_error(name, i, cross).max() <= TOL_PU + REFERENCES_PU
    # a sustained oscillation in the excerpt grows out of round-off, so its onset differs between
    # the two (by 0.14 s on 24-ramp, 0.6 s on the physics fixture's chamber-ref-ramp, whose spool mode
    # grows slowly) and so does the energy the cycle draws meanwhile (7e-4 and 1.1e-3): there the
    # references' error bar on energy is REFERENCES_CYCLE_REL, still 2.5 x below the tolerance
    oscillates = np.isfinite(fx["lc_start"][i]) or np.isfinite(fx["cross_start"][k])
    for metric in ("cracking_speed_rpm", "onset_speed_rpm", "cycle_energy_j"):
        a, b = fx["cross_metrics"][k][names.index(metric)], fx["metrics"][i][names.index(metric)]
        rel = REFERENCES_CYCLE_REL if oscillates and metric == "cycle_energy_j" else REFERENCES_REL
        assert (np.isnan(a) and np.isnan(b)) or abs(a - b) <= rel * abs(b), (metric, a, b)


# -- live: the fixture is not stale --------------------------------------------------------------
def live_cases(name: str = "main") -> list[int]:
    """The runs the generator picked for live recomputation (make_fast_reference.live_cases)."""
    picked = [int(i) for i in fixture(name)["live_index"]]
    sample = gen.SAMPLES[name]
    assert len(picked) == len(sample.families) * (1 + sample.live_designs)
    return picked


def live_runs() -> list[tuple[str, int]]:
    return [(name, k) for name in SAMPLES if gen.SAMPLES[name].out.is_file()
            for k in range(len(fixture(name)["live_index"]))]


@pytest.mark.slow
@pytest.mark.parametrize("name,k", live_runs(), ids=[f"{n}-{k}" for n, k in live_runs()])
def test_live_reference_matches_fixture_and_fast(name, k):
    """Recompute with the reference now: series within 1e-5 pu of the stored run (two tight solutions),
    every metric of the 60-s excerpt as stored, and the fast solver within tolerance."""
    i = live_cases(name)[k]
    fx = fixture(name)
    sample, family = gen.SAMPLES[name], _family(name, i)
    pump, live = gen.live_run(int(fx["design"][i]), family=family)
    _, fast = gen.live_run(int(fx["design"][i]), solver="fast", family=family)
    live_pu, fast_pu = gen.pu_series(pump, live.timeseries, sample), gen.pu_series(pump, fast.timeseries, sample)
    stored = fx["series"][i][:, : live_pu.shape[1]]
    hint = f"fixture is stale: regenerate it (modules changed since: {changed_modules(name)})"
    assert np.abs(live_pu - stored).max() <= 1e-5, hint
    for metric, want in zip(fx["metric_names"], fx["live_metrics"][k]):
        got = gen._metric(live.metrics, str(metric))
        assert (np.isnan(got) and np.isnan(want)) or abs(got - want) <= 1e-6 * max(abs(want), 1.0), (metric, hint)
    assert np.abs(fast_pu - live_pu).max() <= TOL_PU

"""End-to-end throughput of a 4000-run Latin-hypercube dyno-cycle study with the fast solver.

Writes a study YAML into a temporary folder (the reference pump; six control-side parameters
+-30 % as in configs/lhs.yaml; the 600 s dyno-like cycle at 10 Hz; ``solver: fast``) and runs

    vdop-doe run STUDY.yaml --jobs 2 --out DIR [--no-rrd]

without Rerun recordings (``--rrd``: also with them).  Parquet output is always written.
Measured from outside the CLI process: wall time and runs/s, the time to the first stored result
(worker start, imports and loading the compiled solver from numba's cache included), the disk
per run and the files per run, and each worker's resident memory -- its peak (VmHWM) and its size
after 10 %, 50 % and 100 % of the runs, to show that it does not grow with the number of runs.
A warm-up run first fills numba's cache, so the study measures what every study after the first
pays.

``--baseline DIR``: the same study, in the same invocation, with the code of another checkout
(e.g. ``git worktree add /tmp/base <commit>``), run first; the ratios compare the two.
``--rtol R [R ...]``: the same study with this code once more for each ``solver_options: {rtol:
R}`` (the fast solver's other defaults under it), run last; the ratios compare each with the
default tolerance (what a looser tolerance costs in accuracy: benchmarks/bench_tolerance.py).

    python benchmarks/bench_study.py [--runs 4000] [--jobs 2] [--rrd] [--baseline DIR] [--rtol R ...] [--keep DIR]
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil
import yaml

REPO = Path(__file__).resolve().parents[1]

FACTORS = {key: {"scale_range": [0.7, 1.3]} for key in (   # +-30 % around the reference values (configs/lhs.yaml)
    "spool.spring_rate", "spool.precompression", "ring.spring_rate", "ring.precompression", "orifice.diameter",
    "valve.hole_diameter")}


def study_yaml(folder: Path, name: str, runs: int, jobs: int, rtol: float | None = None) -> Path:
    study = {
        "name": name,
        "description": "benchmark: LHS on the dyno-like cycle with the fast solver",
        "pump": str(REPO / "configs" / "pumps" / "reference.yaml"),
        "scenario": {"profile": {"kind": "table", "path": str(REPO / "configs" / "profiles" / "dyno_like_speed.csv")},
                     "output_rate_hz": 10},
        "factors": FACTORS,
        "design": {"name": "latin_hypercube", "samples": runs},
        "seed": 20240605,
        "jobs": jobs,
        "solver": "fast",
        "timeout_s": 120,
    }
    if rtol is not None:
        study["solver_options"] = {"rtol": rtol}
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(study, sort_keys=False))
    return path


def warm_cache(tree: Path = REPO) -> float:
    """Compile (or load) the fast solver once, in a separate interpreter, so its cache is filled."""
    code = ("from model.params import load_pump; from model.profiles import ramp; "
            "from model.simulate import simulate, Scenario; "
            "simulate(load_pump('configs/pumps/reference.yaml'), Scenario(ramp(700, 4000, 60)), solver='fast')")
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], cwd=tree, check=True, env=_env(tree))
    return time.perf_counter() - t0


def _env(tree: Path) -> dict:
    return {**os.environ, "PYTHONPATH": str(tree)}


def _hwm_kib(proc: psutil.Process) -> int | None:
    try:
        for line in Path(f"/proc/{proc.pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def _any_stored(folder: Path) -> bool:
    """Whether a first run is stored: a batch file under its final name (written atomically), or a
    per-run record (code before batch files).  Names only, so that the probe, polling every 20 ms
    until then, neither imports pyarrow nor reads a file while the study starts on the same cores."""
    for sub, prefix, suffix in (("timeseries", "batch-", ".parquet"), ("records", "", ".json")):
        try:
            with os.scandir(folder / sub) as it:
                if any(e.name.startswith(prefix) and e.name.endswith(suffix) and not e.name.startswith(".")
                       for e in it):
                    return True
        except OSError:
            pass
    return False


def _count_done(folder: Path) -> int:
    """Runs stored so far: per-run records (code before batch files), or the runs of each batch
    file (read from its footer; files already counted are remembered)."""
    records = folder / "records"
    if records.is_dir():
        try:
            with os.scandir(records) as it:
                n = sum(1 for e in it if e.name.endswith(".json") and not e.name.startswith("."))
            if n:
                return n
        except OSError:
            pass
    import pyarrow.parquet as pq

    n = 0
    try:
        names = [e.name for e in os.scandir(folder / "timeseries") if e.name.startswith("batch-")]
    except OSError:
        return 0
    for name in names:
        if name not in _SEEN:
            try:
                _SEEN[name] = pq.read_metadata(folder / "timeseries" / name).num_row_groups
            except Exception:   # noqa: BLE001 - a file being replaced: counted next time
                continue
        n += _SEEN[name]
    return n


_SEEN: dict[str, int] = {}


def run_once(study: Path, out: Path, runs: int, jobs: int, rrd: bool, tree: Path = REPO) -> dict:
    name = study.stem
    folder = out / name
    _SEEN.clear()
    cmd = [sys.executable, "-m", "pipeline.cli", "run", str(study), "--jobs", str(jobs), "--out", str(out)]
    if not rrd:
        cmd.append("--no-rrd")
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=tree, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=_env(tree))
    parent = psutil.Process(proc.pid)
    first = None
    peak_kib: dict[int, int] = {}
    rss_at: dict[int, dict[int, float]] = {}     # milestone -> pid -> MiB
    milestones = [max(1, runs // 10), runs // 2, runs]
    last_done = 0
    while proc.poll() is None:
        if first is None:
            if _any_stored(folder):
                first = time.perf_counter() - t0
            else:
                time.sleep(0.02)
                continue
        done = _count_done(folder)
        workers = _workers(parent)
        for w in workers:
            hwm = _hwm_kib(w)
            if hwm:
                peak_kib[w.pid] = max(peak_kib.get(w.pid, 0), hwm)
        for m in milestones:
            if last_done < m <= done:
                snap = {}
                for w in workers:
                    try:
                        snap[w.pid] = w.memory_info().rss / 2 ** 20
                    except psutil.Error:
                        pass
                rss_at[m] = snap
        last_done = done
        time.sleep(0.5)       # the probe shares the cores with the study: it polled fast until the first result
    wall = time.perf_counter() - t0
    output = proc.stdout.read()
    done = _count_done(folder)
    run_files = [f for sub in ("records", "timeseries", "recordings") if (folder / sub).is_dir()
                 for f in (folder / sub).iterdir() if f.is_file()]
    return {"wall_s": wall, "first_s": first, "done": done, "rc": proc.returncode, "output": output,
            "peak_mib": {pid: kib / 1024 for pid, kib in peak_kib.items()}, "rss_at": rss_at,
            "parquet_mib": sum(f.stat().st_size for f in folder.rglob("*.parquet")) / 2 ** 20,
            "rrd_mib": sum(f.stat().st_size for f in folder.rglob("*.rrd")) / 2 ** 20,
            "run_mb": sum(f.stat().st_size for f in run_files) / 1e6 / max(runs, 1),
            "files_per_run": len(run_files) / max(runs, 1)}


def _workers(parent: psutil.Process) -> list[psutil.Process]:
    """The study's worker processes: its Python descendants but the resource trackers and the
    zygote (the forkserver the workers are forked from, pipeline.zygote: a direct child)."""
    try:
        found = []
        for p in parent.children(recursive=True):
            if "python" not in p.name().lower():
                continue
            cmd = " ".join(p.cmdline())
            if "resource_tracker" in cmd or ("forkserver" in cmd and p.ppid() == parent.pid):
                continue
            found.append(p)
        return found
    except psutil.Error:
        return []


def report(label: str, res: dict, runs: int) -> None:
    print(f"\n== {label}")
    if res["rc"] != 0 or res["done"] != runs:
        print(f"   FAILED: exit code {res['rc']}, {res['done']}/{runs} records\n{res['output'][-3000:]}")
        return
    steady = (runs - 1) / (res["wall_s"] - res["first_s"]) if res["first_s"] else float("nan")
    print(f"   {runs} runs in {res['wall_s']:.1f} s: {runs / res['wall_s']:.1f} runs/s overall, "
          f"{steady:.1f} runs/s after the first result")
    print(f"   time to first result: {res['first_s']:.2f} s")
    biggest = sorted(res["peak_mib"].items(), key=lambda kv: -kv[1])
    print("   peak RSS per worker (VmHWM): " + ", ".join(f"{mib:.0f} MiB" for _, mib in biggest[:6]))
    for m, snap in sorted(res["rss_at"].items()):
        print(f"   RSS after {m:5d} runs: " + (", ".join(f"{v:.0f} MiB" for v in sorted(snap.values(), reverse=True))
                                              or "(the workers had ended)"))
    print(f"   output: {res['parquet_mib']:.1f} MiB Parquet, {res['rrd_mib']:.1f} MiB .rrd; "
          f"{res['run_mb']:.3f} MB and {res['files_per_run']:.3f} files per run (records, series, recordings)")
    print("   " + "\n   ".join(res["output"].strip().splitlines()[-3:]))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=4000)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--rrd", action="store_true", help="also the same study with .rrd recordings")
    parser.add_argument("--baseline", type=Path, default=None, help="a checkout of other code to compare with")
    parser.add_argument("--keep", type=Path, default=None, help="keep the results here instead of a temp dir")
    parser.add_argument("--rtol", type=float, nargs="+", default=[], help="also with solver_options: {rtol: R}")
    args = parser.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="bench_study_"))
    out = args.keep or tmp / "results"
    trees = ([("baseline", args.baseline.resolve())] if args.baseline else []) + [("this code", REPO)]
    results = {}
    try:
        print(f"machine: {os.cpu_count()} cores; NUMBA_CACHE_DIR={os.environ.get('NUMBA_CACHE_DIR', '(numba default)')}")
        for label, tree in trees:
            print(f"warm-up of {label} ({tree}; fills the numba cache if empty): {warm_cache(tree):.1f} s")
        for rrd in (False, True) if args.rrd else (False,):
            for label, tree in trees:
                name = ("bench_rrd" if rrd else "bench_parquet") + ("_base" if tree != REPO else "")
                study = study_yaml(tmp, name, args.runs, args.jobs)
                res = run_once(study, out, args.runs, args.jobs, rrd, tree)
                results[(label, rrd)] = res
                report(f"{label}: {args.runs}-run LHS, dyno cycle, solver fast, --jobs {args.jobs}, Parquet"
                       + (" + .rrd" if rrd else " (--no-rrd)"), res, args.runs)
        for k, rtol in enumerate(args.rtol):
            study = study_yaml(tmp, f"bench_parquet_rtol{k}", args.runs, args.jobs, rtol)
            res = run_once(study, out, args.runs, args.jobs, False, REPO)
            results[("rtol", rtol)] = res
            report(f"this code, solver_options rtol {rtol:g}: {args.runs}-run LHS, dyno cycle, solver fast, "
                   f"--jobs {args.jobs}, Parquet (--no-rrd)", res, args.runs)
            new, old = res, results[("this code", False)]
            print(f"\n== rtol {rtol:g} / the default tolerance: {old['wall_s'] / new['wall_s']:.2f}x the runs/s")
        if args.baseline:
            for rrd in (False, True) if args.rrd else (False,):
                new, old = results[("this code", rrd)], results[("baseline", rrd)]
                print(f"\n== this code / baseline{' (with .rrd)' if rrd else ''}: "
                      f"{old['wall_s'] / new['wall_s']:.2f}x the runs/s, first result "
                      f"{new['first_s']:.2f} s vs {old['first_s']:.2f} s, {new['run_mb'] / old['run_mb']:.3f}x the disk "
                      f"per run, {new['files_per_run']:.3f} vs {old['files_per_run']:.3f} files per run")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()

"""Time and memory of reading a large study back: the rebuild of runs.parquet, ``vdop-doe show``,
``vdop-doe analyze`` and ``vdop-doe report``.

Runs an N-run (default 20 000) Latin hypercube on the 600 s dyno-like cycle with the fast solver
(six control-side parameters, +-10 % of the reference pump's values) into a folder (``--keep``
reuses one run before), then, each in a fresh process, measured from outside: the rebuild
of runs.parquet from the batch files' records (``vdop-doe run`` again: nothing to run, so its
time is planning, the rebuild and the manifest), the same with study.rrd written (what a plain
``vdop-doe run`` does at its end when the runs changed: the first 200 runs overlaid, the bands
read from every run), the same once more with study.rrd up to date (it is not rewritten),
``vdop-doe show``, ``vdop-doe analyze`` (PRCC with bootstrap CIs, the convergence study and the
time-resolved indices) and ``vdop-doe report
--no-analyze`` (every figure, the runs table), with their wall time and peak resident memory
(sampled every 50 ms).  The numbers are absolute; run it on an idle machine.

    python benchmarks/bench_report.py [--runs 20000] [--jobs 2] [--keep DIR]
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil
import yaml

REPO = Path(__file__).resolve().parents[1]
KEYS = ("spool.spring_rate", "spool.precompression", "ring.spring_rate", "ring.precompression",
        "orifice.diameter", "valve.hole_diameter")


def study_yaml(folder: Path, runs: int, jobs: int) -> Path:
    sys.path.insert(0, str(REPO))
    from model.params import get_value, load_pump

    pump_file = REPO / "configs" / "pumps" / "reference.yaml"
    pump = load_pump(pump_file)
    study = {
        "name": "bench_report", "description": "benchmark: LHS on the dyno-like cycle (fast solver)",
        "pump": str(pump_file),
        "scenario": {"profile": {"kind": "table", "path": str(REPO / "configs" / "profiles" / "dyno_like_speed.csv")},
                     "output_rate_hz": 10},
        "factors": {k: {"range": [0.9 * get_value(pump, k), 1.1 * get_value(pump, k)]} for k in KEYS},
        "design": {"name": "latin_hypercube", "samples": runs}, "seed": 4000, "jobs": jobs, "solver": "fast",
    }
    path = folder / "bench_report.yaml"
    path.write_text(yaml.safe_dump(study, sort_keys=False))
    return path


def measured(args: list[str], cwd: Path, ok_codes=(0,)) -> tuple[float, float, str]:
    """(wall s, peak RSS MiB over the process tree, stdout) of ``vdop-doe ARGS``."""
    t0 = time.perf_counter()
    sink = tempfile.TemporaryFile("w+")          # not a pipe: a long output would fill it and block the process
    proc = subprocess.Popen([sys.executable, "-m", "pipeline.cli", *args], cwd=cwd, stdout=sink,
                            stderr=subprocess.STDOUT, text=True)
    ps = psutil.Process(proc.pid)
    peak = 0
    while proc.poll() is None:
        try:
            peak = max(peak, sum(p.memory_info().rss for p in [ps, *ps.children(recursive=True)]))
        except psutil.Error:
            pass
        time.sleep(0.05)
    wall = time.perf_counter() - t0
    sink.seek(0)
    out = sink.read()
    sink.close()
    if proc.returncode not in ok_codes:
        raise SystemExit(f"vdop-doe {' '.join(args)} exited {proc.returncode}:\n{out[-2000:]}")
    return wall, peak / 2 ** 20, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20000)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--keep", type=Path, default=None, help="results folder to keep (default: a temporary one)")
    args = parser.parse_args()
    work = args.keep or Path(tempfile.mkdtemp(prefix="bench_report_"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        study = study_yaml(work, args.runs, args.jobs)
        run = ["run", str(study), "--no-rrd", "--out", str(work / "results")]
        wall, _, out = measured(run, work, (0, 1))
        summary = next((line for line in out.splitlines() if " run(s): " in line), "")
        print(f"run: {wall:.1f} s; {summary}")
        # failed runs are data; the analysis refuses them (it needs every run), the report says so
        folder = work / "results" / "bench_report"
        files = sum(1 for _ in (folder / "timeseries").iterdir())
        print(f"stored: {files} files in timeseries/")
        overview = [a for a in run if a != "--no-rrd"]
        stale = folder / ".study.rrd.key"     # without it study.rrd is written again
        for label, cmd, rewrite in (
                ("rebuild (run again, nothing to run)", run, False),
                ("rebuild and study.rrd (the same, with the overview: 200 runs overlaid, bands over all)", overview,
                 True),
                ("rebuild, study.rrd up to date (the same again: not rewritten)", overview, False),
                ("show", ["show", str(folder)], False),
                ("analyze", ["analyze", str(folder)], False),
                ("report", ["report", str(folder), "--no-analyze"], False)):
            if rewrite:
                stale.unlink(missing_ok=True)
            wall, peak, out = measured(cmd, work, (0, 1, 2) if label != "show" else (0,))
            rrd = next((line for line in out.splitlines() if line.startswith("study.rrd")), "")
            print(f"{label}: {wall:.1f} s, peak RSS {peak:.0f} MiB" + (f"; {rrd}" if rrd else ""))
        size = (folder / "report.html").stat().st_size / 2 ** 20
        print(f"report.html: {size:.1f} MiB")
    finally:
        if args.keep is None:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()

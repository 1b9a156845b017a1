"""Write docs/thesis-comparison.md from real runs of the shipped studies.

    python docs/make_thesis_comparison.py                 # as shipped (reference solver), results/ reused
    python docs/make_thesis_comparison.py --solver fast   # the compiled solver (seconds)

Runs ``configs/thesis_ramp.yaml``, ``dyno.yaml``, ``springs.yaml`` and ``orifices.yaml`` through
the study machinery (finished runs under the results folder are reused by run id) and tabulates
every statement of the thesis' chapter 3 beside the model's number (:mod:`pipeline.comparison`).
"""
from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from model import MODEL_VERSION  # noqa: E402
from model.params import load_pump  # noqa: E402
from pipeline.comparison import markdown, run_shipped, statements  # noqa: E402


def _git() -> str:
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + (" (with uncommitted changes)" if dirty else "")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--solver", choices=("reference", "fast"), default=None,
                        help="solver for every study (default: as each study file says)")
    parser.add_argument("--results", type=Path, default=REPO / "results", help="results root (default: results/)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--output", type=Path, default=REPO / "docs" / "thesis-comparison.md")
    args = parser.parse_args(argv)
    runs = run_shipped(REPO / "configs", args.results, solver=args.solver, jobs=args.jobs)
    pump = load_pump(REPO / "configs" / "pumps" / "reference.yaml")
    items = statements(runs)
    meta = {"solver": args.solver or "as shipped (reference)", "model_version": MODEL_VERSION, "git": _git(),
            "pressure_pu_bar": f"{pump.per_unit.pressure / 1e5:g}"}
    args.output.write_text(markdown(items, meta), encoding="utf-8")
    agree = sum(s.agrees for s in items)
    print(f"{args.output}: {agree}/{len(items)} statements agree")
    for s in items:
        if not s.agrees:
            print(f"  {s.id}: {s.verdict}: {s.model} -- {s.why}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

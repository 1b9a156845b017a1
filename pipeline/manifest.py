"""What a study's ``manifest.json`` records besides its runs: the resolved study, the hashes of
the files it reads, the versions and git commit of the code, and how it was executed.
"""
from __future__ import annotations

import platform
import subprocess
import sys
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

from model import MODEL_VERSION

from .designs import file_digest
from .store import StudyLayout
from .study import Study

__all__ = ["build_manifest", "study_hashes", "utc_now"]


def utc_now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def git_commit() -> dict[str, Any]:
    repo = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=repo,
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    return {"commit": head, "dirty": bool(dirty)}


def package_versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {"python": platform.python_version(), "model": MODEL_VERSION}
    for dist in ("vdop-doe", "numpy", "scipy", "pandas", "pyarrow", "joblib", "SALib", "rerun-sdk", "numba",
                 "llvmlite", "PyYAML"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def study_hashes(study: Study) -> dict[str, str]:
    """sha256 of the files the study reads: study, pump, speed table and measured trace."""
    hashes = {"study_file": file_digest(study.source), "pump_file": file_digest(study.pump_path)}
    context = study.hash_context()
    hashes.update({k: v for k, v in context.items() if k == "measured_sha256" and v})
    profile_hash = context["scenario"]["profile"].get("file_sha256")
    if profile_hash:
        hashes["profile_file"] = profile_hash
    return hashes


def build_manifest(study: Study, layout: StudyLayout, started_at: str, argv: list[str] | None, backend: str,
                   jobs: int) -> dict[str, Any]:
    return {
        "study": study.resolved(), "seed": study.seed, "hashes": study_hashes(study),
        "solver_options_used": study.solver_options_used(), "versions": package_versions(),
        "git": git_commit(), "started_at": started_at, "argv": argv or sys.argv,
        "execution": {"backend": backend, "jobs": jobs, "host": platform.node()},
        "layout": {"runs": "runs.parquet", "design": "design.parquet", "timeseries": "timeseries/",
                   "records": "records/", "recordings": "recordings/", "study_recording": "study.rrd"},
    }


"""Render ``report_springs.png``: the top of ``vdop-doe report`` on the real ``configs/springs.yaml``.

Runs the study into a temporary results folder with the CLI, writes its report and screenshots the
page headless.  From the repository root::

    python docs/img/make_report_screenshot.py     # needs Debian's chromium and Pillow
"""
from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "docs" / "img" / "report_springs.png"
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync")


def main() -> None:
    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from make_screenshot import shrink_png   # same folder

    with tempfile.TemporaryDirectory() as tmp:
        cli = [sys.executable, "-m", "pipeline.cli"]
        subprocess.run([*cli, "run", "configs/springs.yaml", "--out", tmp, "--no-rrd"], cwd=ROOT, check=True)
        subprocess.run([*cli, "report", str(Path(tmp) / "springs")], cwd=ROOT, check=True)
        page = Path(tmp) / "springs" / "report.html"
        subprocess.run(["chromium", *CHROMIUM_FLAGS, f"--user-data-dir={tmp}/chromium", f"--screenshot={OUT}",
                        "--window-size=1200,2000", page.as_uri()], check=True, timeout=120)
    shrink_png(OUT, width_px=1200)


if __name__ == "__main__":
    main()

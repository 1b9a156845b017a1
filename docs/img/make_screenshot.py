"""Render ``viewer_springs.png``: the Rerun viewer on the real ``configs/springs.yaml`` study.

Runs the study into a temporary results folder with the CLI, then screenshots its ``study.rrd``
headless.  From the repository root::

    python docs/img/make_screenshot.py        # needs xvfb-run + mesa-vulkan-drivers (Debian) and Pillow
"""
from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "docs" / "img" / "viewer_springs.png"


def shrink_png(path: Path, width_px: int = 1600, colours: int = 256) -> None:
    """Downscale (the viewer renders at 2x) and palette-quantise the PNG to keep it < 500 KB."""
    from PIL import Image  # only this doc script needs Pillow

    with Image.open(path) as image:
        small = image.convert("RGB").resize((width_px, round(image.height * width_px / image.width)), Image.LANCZOS)
    small.quantize(colours, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)


def main() -> None:
    sys.path.insert(0, str(ROOT))
    from pipeline.recording import rerun_cli

    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([sys.executable, "-m", "pipeline.cli", "run", "configs/springs.yaml", "--out", tmp],
                       cwd=ROOT, check=True)
        rrd = Path(tmp) / "springs" / "study.rrd"
        subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 1600x1000x24", *rerun_cli(), "--window-size",
                        "1600x1000", "--screenshot-to", str(OUT), str(rrd)], check=True, timeout=300)
    shrink_png(OUT)


if __name__ == "__main__":
    main()

"""Write docs/parameters.md and docs/outputs.md from the code.

    python docs/make_reference.py            # write both
    python docs/make_reference.py --check    # exit 1 if either is out of date

docs/parameters.md is :func:`pipeline.parameters.markdown` of configs/pumps/reference.yaml (the
table `vdop-doe params` prints), docs/outputs.md :func:`pipeline.outputs.markdown`;
tests/unit/test_parameters_doc.py fails when the committed files differ from what this writes.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from model.params import load_pump  # noqa: E402
from pipeline import outputs, parameters  # noqa: E402


def documents() -> dict[Path, str]:
    """path -> the text it should hold."""
    pump = load_pump(parameters.REFERENCE_PUMP)
    return {REPO / "docs" / "parameters.md": parameters.markdown(pump),
            REPO / "docs" / "outputs.md": outputs.markdown()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only report files that are out of date")
    args = parser.parse_args()
    stale = 0
    for path, text in documents().items():
        current = path.read_text(encoding="utf-8") if path.is_file() else None
        if current == text:
            continue
        if args.check:
            print(f"{path.relative_to(REPO)}: out of date; run python docs/make_reference.py")
            stale += 1
        else:
            path.write_text(text, encoding="utf-8")
            print(f"wrote {path.relative_to(REPO)}")
    return 1 if stale else 0


if __name__ == "__main__":
    raise SystemExit(main())

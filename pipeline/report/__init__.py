"""``vdop-doe report``: one self-contained HTML page of a study (figures drawn with matplotlib
from the stored Parquet data)."""
from .page import build_report

__all__ = ["build_report"]

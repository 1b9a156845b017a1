"""Sensitivity analysis of finished studies (``vdop-doe analyze``): estimators, the study driver,
convergence and time-resolved indices.  Reads only the stored Parquet, never a worker's memory."""
from .study import Analysis, AnalysisError, AnalysisOptions, analyze_study

__all__ = ["Analysis", "AnalysisError", "AnalysisOptions", "analyze_study"]

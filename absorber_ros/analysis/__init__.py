"""Offline analysis of recordings: reconstruction of the run, figures, one-page HTML report, offline replay.

(`compare_figures.py` belongs to the controller comparison, not to this package's API.)
"""

from .reconstruct import Reconstruction, analyze_file, reconstruct

__all__ = ["Reconstruction", "analyze_file", "reconstruct"]

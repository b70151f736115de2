"""Analysis of runs (no ROS): reconstruction of a run from its recording, figures, one-page HTML report,
offline replay through a controller; `compare_figures` for controller comparisons."""

from .reconstruct import Reconstruction, analyze_file, reconstruct

__all__ = ["Reconstruction", "analyze_file", "reconstruct"]

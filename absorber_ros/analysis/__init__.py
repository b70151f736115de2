"""Analysis of runs: plots and reports (no ROS)."""

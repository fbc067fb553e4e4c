"""Whole experiments (demo, plane report, calibration study, paper experiments, turbidity study, error budget)."""

"""The paper's mobile-mapping and navigation figures (Tables V-VIII, Fig. 8), as printed.

Our experiments (:mod:`bsl.experiments`) print their figures next to these.
Source: ``rov_scanner_parameters.yaml`` (``results``) transcribed from the
paper; units as in the variable names.
"""
from __future__ import annotations

__all__ = ["PAPER_FIG8_MEAN_POSITION_ERROR_M", "PAPER_TABLE_V", "PAPER_TABLE_VI", "PAPER_TABLE_VII_RMSE_M",
           "PAPER_TABLE_VIII_MAE_M"]

PAPER_TABLE_V = {
    # mobile mapping of a plane in linear motion: max / mean distance to the static scan (m), fitted plane angle (deg)
    "only_imu": {"max_distance_m": 0.179, "mean_distance_m": 0.093, "plane_angle_deg": 65.30},
    "fusion_physical_extrinsics": {"max_distance_m": 0.041, "mean_distance_m": 0.015, "plane_angle_deg": 20.25},
    "fusion_calibrated_extrinsics": {"max_distance_m": 0.019, "mean_distance_m": 0.004, "plane_angle_deg": 2.85},
}

PAPER_TABLE_VI = {
    # curved surface (a bottle) in rotary motion: projected surface (m^2), RMSE and mean distance after ICP (cm)
    "ground_truth": {"surface_m2": 0.038},
    "palomer_low_rate_dead_reckoning": {"surface_m2": 0.045, "rmse_cm": 0.70, "mean_distance_cm": 0.43},
    "multi_rate_fusion": {"surface_m2": 0.037, "rmse_cm": 0.27, "mean_distance_cm": 0.15},
}

PAPER_TABLE_VII_RMSE_M = {
    # trajectory RMSE per axis (X, Y, Z), m: dead reckoning ("dr") and the paper's fusion
    "free_motion": {"dr": (0.029, 0.043, 0.089), "fusion": (0.037, 0.034, 0.016)},
    "target_cruising": {"dr": (0.065, 0.055, 0.119), "fusion": (0.059, 0.053, 0.046)},
    "obstacle_avoid": {"dr": (0.036, 0.063, 0.056), "fusion": (0.035, 0.039, 0.005)},
}

PAPER_TABLE_VIII_MAE_M = {
    "free_motion": {"dr": (0.020, 0.032, 0.069), "fusion": (0.023, 0.022, 0.012)},
    "target_cruising": {"dr": (0.049, 0.039, 0.095), "fusion": (0.047, 0.037, 0.029)},
    "obstacle_avoid": {"dr": (0.028, 0.040, 0.043), "fusion": (0.025, 0.026, 0.004)},
}

PAPER_FIG8_MEAN_POSITION_ERROR_M = {"physical_measurement": 0.016, "calibrated": 0.007}
"""Fig. 8: mean position error of DR mapped into the BSL frame on held-out data."""

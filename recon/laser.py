"""Galvanometer-steered laser sheet (geometry only).

Frames: ``G`` is the mirror frame (``T_L_G`` in the rig). At mechanical angle
0 the sheet contains G's z axis (forward) and y axis (the fan direction); its
normal is G's x axis. The mirror turns about G's y axis and the reflected sheet
turns by twice the mechanical angle; positive angles turn z towards +x.
The sheet frame ``Sh`` at angle a is ``T_L_Sh = T_L_G @ Ry(2 a)``; the sheet is
the plane x = 0 of ``Sh`` and its rays leave the origin of ``Sh``.

Idealisation: the beam meets the mirror on its rotation axis, so all sheets
share one centre; a real galvo's mirror offset moves the centre by a fraction
of a millimetre.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from recon.se3 import check_transform, rotation_about_axis


@dataclass(frozen=True)
class GalvoLaser:
    """A line laser on a galvo mirror, in the left camera frame L.

    Parameters
    ----------
    T_L_G : (4, 4) mirror frame in L.
    fan_angle_rad : full fan angle of the line, rad.
    sheet_sigma_rad : Gaussian 1-sigma thickness of the sheet, rad.
    power_w : optical power, W.
    wavelength_m : wavelength, m.
    mechanical_range_rad : largest |mechanical angle| the mirror reaches, rad.
    """

    T_L_G: np.ndarray
    fan_angle_rad: float
    sheet_sigma_rad: float
    power_w: float
    wavelength_m: float
    mechanical_range_rad: float

    def __post_init__(self):
        object.__setattr__(self, "T_L_G", check_transform(self.T_L_G, "T_L_G"))

    def T_L_sheet(self, mirror_angle_rad: float) -> np.ndarray:
        """(4, 4) sheet frame at a mechanical mirror angle (rad)."""
        if abs(mirror_angle_rad) > self.mechanical_range_rad + 1e-12:
            raise ValueError(f"mirror angle {np.rad2deg(mirror_angle_rad):.3f} deg is beyond the galvo range "
                             f"+-{np.rad2deg(self.mechanical_range_rad):.3f} deg")
        T = np.eye(4)
        T[:3, :3] = rotation_about_axis((0.0, 1.0, 0.0), 2.0 * mirror_angle_rad)
        return self.T_L_G @ T

    def sheet_plane(self, mirror_angle_rad: float) -> tuple[np.ndarray, float]:
        """Sheet plane in L as (unit normal (3,), offset m) with n . p = offset."""
        T = self.T_L_sheet(mirror_angle_rad)
        n = T[:3, 0].copy()
        return n, float(n @ T[:3, 3])

    def fan_directions(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``n`` unit ray directions across the fan, in the sheet frame.

        Returns (angles (n,) rad from the sheet's z axis, directions (n, 3))."""
        phi = np.linspace(-self.fan_angle_rad / 2, self.fan_angle_rad / 2, n)
        d = np.stack([np.zeros_like(phi), np.sin(phi), np.cos(phi)], axis=1)
        return phi, d

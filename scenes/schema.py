"""Scene and rig schema (pydantic v2).

Every model forbids unknown keys; ranges are checked where they are declared.
Units are SI unless the field name carries another (``power_mw``,
``fan_angle_deg``). Poses are ``T_A_B`` matrices (DESIGN.md): a target's
``pose`` is ``T_W_target``, the rig's ``pose`` is ``T_W_L``.
"""
from __future__ import annotations

from typing import Annotated, Literal, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator

from scenes.water import WATER_PRESETS

PosFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = tuple[Finite, Finite, Finite]
Vec2Pos = tuple[PosFloat, PosFloat]
Vec3Pos = tuple[PosFloat, PosFloat, PosFloat]
Index = Annotated[float, Field(ge=1.0, le=3.0, allow_inf_nan=False)]

ORTHO_TOL = 5e-3
"""Largest |R^T R - I| accepted for a matrix given with rounded entries; such a
matrix is re-orthonormalised (nearest rotation, SVD) when loaded."""


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


def _nearest_rotation(R: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(R)
    D = np.diag([1.0, 1.0, np.linalg.det(U @ Vt)])
    return U @ D @ Vt


class Pose(Strict):
    """A rigid transform, given either as ``matrix`` (4x4, rows) or as
    ``position_m`` plus ``rotation_deg`` (extrinsic x-y-z Euler angles, the
    convention of scipy's ``Rotation.from_euler('xyz', ..., degrees=True)``).

    A matrix whose rotation is orthonormal only to rounding (as printed in a
    paper table) is re-orthonormalised; larger errors are rejected.
    """

    position_m: Vec3 | None = None
    rotation_deg: Vec3 | None = None
    matrix: tuple[tuple[Finite, Finite, Finite, Finite], ...] | None = None

    @model_validator(mode="after")
    def _check(self) -> "Pose":
        if self.matrix is not None:
            if self.position_m is not None or self.rotation_deg is not None:
                raise ValueError("give either 'matrix' or 'position_m'/'rotation_deg', not both")
            M = np.asarray(self.matrix, dtype=float)
            if M.shape != (4, 4):
                raise ValueError(f"'matrix' must be 4x4, got {len(self.matrix)} rows")
            if not np.allclose(M[3], [0, 0, 0, 1]):
                raise ValueError("'matrix' last row must be [0, 0, 0, 1]")
            err = np.abs(M[:3, :3].T @ M[:3, :3] - np.eye(3)).max()
            if err > ORTHO_TOL or np.linalg.det(M[:3, :3]) <= 0:
                raise ValueError(
                    f"'matrix' rotation is not a rotation (|R^T R - I| = {err:.2g}, "
                    f"det = {np.linalg.det(M[:3, :3]):.3g}); expected orthonormal with det +1")
        return self

    def as_matrix(self) -> np.ndarray:
        """The transform as a float64 (4, 4) array (re-orthonormalised)."""
        T = np.eye(4)
        if self.matrix is not None:
            M = np.asarray(self.matrix, dtype=float)
            T[:3, :3] = _nearest_rotation(M[:3, :3])
            T[:3, 3] = M[:3, 3]
            return T
        from scipy.spatial.transform import Rotation

        if self.rotation_deg is not None:
            T[:3, :3] = Rotation.from_euler("xyz", self.rotation_deg, degrees=True).as_matrix()
        if self.position_m is not None:
            T[:3, 3] = self.position_m
        return T


IDENTITY = Pose()


# --------------------------------------------------------------------- rig
class PortSpec(Strict):
    """Flat port of one camera, in that camera's frame (DESIGN.md)."""

    normal: Vec3 = (0.0, 0.0, 1.0)
    distance_m: Annotated[float, Field(gt=0, le=0.5, allow_inf_nan=False)] = 0.02
    thickness_m: Annotated[float, Field(gt=0, le=0.1, allow_inf_nan=False)] = 0.01
    n_air: Index = 1.0
    n_glass: Index = 1.52
    n_water: Index = 1.337

    @field_validator("normal")
    @classmethod
    def _unit(cls, v):
        n = np.asarray(v, float)
        norm = np.linalg.norm(n)
        if norm < 1e-9:
            raise ValueError("port normal must be a non-zero vector")
        n = n / norm
        if n[2] <= 0.5:
            raise ValueError("port normal must point forward, into the water (z > 0.5 after normalising)")
        return tuple(float(x) for x in n)


class SensorSpec(Strict):
    """Physical sensor of one camera (radiometry and noise)."""

    exposure_s: Annotated[float, Field(gt=0, le=10, allow_inf_nan=False)] = 1e-4
    f_number: Annotated[float, Field(ge=0.5, le=64, allow_inf_nan=False)] = 8.0
    pixel_pitch_um: Annotated[float, Field(gt=0, le=100, allow_inf_nan=False)] = 4.8
    quantum_efficiency: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = 0.6
    read_noise_e: NonNegFloat = 2.5
    dark_current_e_per_s: NonNegFloat = 5.0
    full_well_e: PosFloat = 10500.0
    bit_depth: Annotated[int, Field(ge=8, le=16)] = 12
    gain_dn_per_e: PosFloat | None = None
    black_level_dn: Annotated[int, Field(ge=0, le=4096)] = 0


class CameraSpec(Strict):
    """Intrinsics (OpenCV convention, pixel centres at integers), port, sensor."""

    width: Annotated[int, Field(ge=8, le=16384)] = 1280
    height: Annotated[int, Field(ge=8, le=16384)] = 1024
    fx_px: PosFloat = 1250.0
    fy_px: PosFloat = 1250.0
    cx_px: Finite = 639.5
    cy_px: Finite = 511.5
    distortion: tuple[Finite, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    port: PortSpec = PortSpec()
    sensor: SensorSpec = SensorSpec()

    @field_validator("distortion")
    @classmethod
    def _dist(cls, v):
        if len(v) not in (4, 5, 8):
            raise ValueError("distortion takes 4, 5 or 8 OpenCV coefficients (k1 k2 p1 p2 [k3 [k4 k5 k6]])")
        return v

    @model_validator(mode="after")
    def _pp_inside(self) -> "CameraSpec":
        if not (0 <= self.cx_px < self.width and 0 <= self.cy_px < self.height):
            raise ValueError(f"principal point ({self.cx_px}, {self.cy_px}) lies outside the {self.width}x{self.height} image")
        return self

    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix."""
        return np.array([[self.fx_px, 0, self.cx_px], [0, self.fy_px, self.cy_px], [0, 0, 1.0]])


class GalvoSpec(Strict):
    mechanical_range_deg: Annotated[float, Field(gt=0, le=45)] = 20.0


class LaserSpec(Strict):
    """Line laser reflected by a galvanometer mirror.

    ``pose`` is ``T_L_G``: the mirror frame G in the left camera frame. At
    mechanical angle 0 the sheet contains G's z axis (forward) and y axis (the
    fan), its normal is G's x axis. The mirror turns about G's y axis and the
    sheet turns by twice the mechanical angle (positive turns z towards +x).
    """

    wavelength_nm: Annotated[float, Field(ge=350, le=1100)] = 450.0
    power_mw: Annotated[float, Field(gt=0, le=1e5)] = 400.0
    fan_angle_deg: Annotated[float, Field(gt=0, lt=120)] = 35.0
    sheet_sigma_mrad: Annotated[float, Field(gt=0.01, le=20)] = 0.7
    mount: Literal["water"] = "water"
    pose: Pose = Pose(position_m=(0.0687, 0.0, 0.05))
    galvo: GalvoSpec = GalvoSpec()


class RigSpec(Strict):
    """A stereo laser scanner: two cameras, their extrinsics and the laser."""

    name: str = "rig"
    source: str = ""
    left: CameraSpec = CameraSpec()
    right: CameraSpec = CameraSpec()
    T_L_R: Pose = Pose(position_m=(0.1373, 0.0, 0.0))
    laser: LaserSpec = LaserSpec()


# ------------------------------------------------------------------- water
class WaterSpec(Strict):
    """Homogeneous water: absorption and scattering (1/m), HG asymmetry."""

    preset: str | None = None
    absorption_per_m: NonNegFloat = 0.0
    scattering_per_m: NonNegFloat = 0.0
    hg_g: Annotated[float, Field(gt=-1, lt=1)] = 0.0

    @model_validator(mode="before")
    @classmethod
    def _expand_preset(cls, data):
        if isinstance(data, str):
            data = {"preset": data}
        if isinstance(data, dict) and data.get("preset") is not None:
            name = data["preset"]
            if name not in WATER_PRESETS:
                raise ValueError(f"unknown water preset {name!r}; expected one of {', '.join(WATER_PRESETS)}")
            data = {**WATER_PRESETS[name], **data}
        return data

    @property
    def extinction_per_m(self) -> float:
        return self.absorption_per_m + self.scattering_per_m


# ----------------------------------------------------------------- targets
class _Target(Strict):
    name: str | None = None
    albedo: Annotated[float, Field(ge=0, le=1)] = 0.5
    pose: Pose = IDENTITY


class PlaneTarget(_Target):
    """Rectangle in its local xy plane, centred, normal along local +z."""

    type: Literal["plane"]
    size_m: Vec2Pos


class BoxTarget(_Target):
    type: Literal["box"]
    size_m: Vec3Pos


class SphereTarget(_Target):
    type: Literal["sphere"]
    radius_m: PosFloat
    subdivisions: Annotated[int, Field(ge=1, le=7)] = 5


class CylinderTarget(_Target):
    """Cylinder along local z, centred."""

    type: Literal["cylinder"]
    radius_m: PosFloat
    length_m: PosFloat
    sections: Annotated[int, Field(ge=8, le=4096)] = 256


class MeshTarget(_Target):
    """Any mesh file trimesh reads; ``file`` relative to the scene file."""

    type: Literal["mesh"]
    file: str
    scale: PosFloat = 1.0


class TankTarget(_Target):
    """Open-topped tank, walls facing inward; local origin at the centre of
    the tank volume, local -y up is the open side (camera frame style: y down)."""

    type: Literal["tank"]
    size_m: Vec3Pos
    open_top: bool = True


Target = Annotated[
    Union[PlaneTarget, BoxTarget, SphereTarget, CylinderTarget, MeshTarget, TankTarget],
    Field(discriminator="type"),
]


# ---------------------------------------------------------------- sequence
class SineDrive(Strict):
    """Mechanical mirror angle(t) = offset + amplitude * sin(2 pi f t + phase)."""

    amplitude_deg: Annotated[float, Field(ge=0, le=45)] = 20.0
    frequency_hz: PosFloat = 10.0
    frame_rate_hz: PosFloat = 100.0
    phase_deg: Finite = 0.0
    offset_deg: Finite = 0.0


class SequenceSpec(Strict):
    """Frames to render: explicit mechanical galvo angles or a sine drive."""

    galvo_angles_deg: tuple[Finite, ...] | None = None
    sine: SineDrive | None = None
    frames: Annotated[int, Field(ge=1, le=1_000_000)] | None = None

    @model_validator(mode="after")
    def _one_way(self) -> "SequenceSpec":
        if (self.galvo_angles_deg is None) == (self.sine is None):
            raise ValueError("give exactly one of 'galvo_angles_deg' or 'sine'")
        if self.sine is not None and self.frames is None:
            raise ValueError("a sine drive needs 'frames'")
        if self.galvo_angles_deg is not None:
            if len(self.galvo_angles_deg) == 0:
                raise ValueError("'galvo_angles_deg' is empty")
            if self.frames is not None and self.frames != len(self.galvo_angles_deg):
                raise ValueError("'frames' disagrees with the number of 'galvo_angles_deg'")
        return self

    def n_frames(self) -> int:
        return len(self.galvo_angles_deg) if self.galvo_angles_deg is not None else int(self.frames)

    def times_s(self) -> np.ndarray:
        """(F,) frame timestamps in seconds (explicit angles: 0, 1/100 s, ...)."""
        rate = self.sine.frame_rate_hz if self.sine is not None else 100.0
        return np.arange(self.n_frames()) / rate

    def mirror_angles_rad(self) -> np.ndarray:
        """(F,) mechanical mirror angles in radians."""
        if self.galvo_angles_deg is not None:
            return np.deg2rad(np.asarray(self.galvo_angles_deg, float))
        s = self.sine
        t = self.times_s()
        return np.deg2rad(s.offset_deg + s.amplitude_deg * np.sin(2 * np.pi * s.frequency_hz * t + np.deg2rad(s.phase_deg)))


# ------------------------------------------------------------------ render
class RenderSpec(Strict):
    """Render settings (command-line flags override them)."""

    spp: Annotated[int, Field(ge=1, le=65536)] = 16
    resolution_scale: Annotated[float, Field(gt=0, le=1)] = 1.0
    max_depth: Annotated[int, Field(ge=4, le=64)] = 8
    variant: Literal["auto", "llvm_ad_mono", "cuda_ad_mono", "scalar_rgb"] = "auto"
    threads: Annotated[int, Field(ge=0, le=1024)] = 0
    noise: bool = True
    exr: bool = False
    ambient_radiance: NonNegFloat = 0.0


class SceneSpec(Strict):
    """A scene: rig (inline or a file), water, targets, sequence, render."""

    name: str = "scene"
    seed: Annotated[int, Field(ge=0, lt=2**32)] = 0
    rig: RigSpec
    rig_pose: Pose = IDENTITY
    water: WaterSpec | None = WaterSpec(preset="clear")
    targets: tuple[Target, ...] = ()
    sequence: SequenceSpec
    render: RenderSpec = RenderSpec()

    @field_validator("sequence")
    @classmethod
    def _galvo_range(cls, seq: SequenceSpec, info: ValidationInfo) -> SequenceSpec:
        # a field validator (not a model validator) so the error names the key 'sequence'
        rig = info.data.get("rig")
        if rig is None:  # the rig itself is invalid; that error is reported
            return seq
        rng = rig.laser.galvo.mechanical_range_deg
        a = np.rad2deg(np.abs(seq.mirror_angles_rad())).max()
        if a > rng + 1e-9:
            raise ValueError(f"sequence drives the mirror to {a:.2f} deg, beyond the galvo's +-{rng} deg range "
                             f"(rig.laser.galvo.mechanical_range_deg)")
        return seq

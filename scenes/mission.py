"""Mission files (``*.mission.yaml``, beside a pool scene): the vehicle's start,
the target areas, timeouts and an optional seeded obstacle layout.

The schema of :func:`scenes.loader.load_mission`; the scene schema has no
place for target areas or a start pose. Positions in W (z up), m; headings
in degrees from W's x, counter-clockwise. The cruise itself is
:mod:`nav.cruise`.
"""
from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import Field, field_validator

from scenes.schema import MAX_DURATION_S, Angle360, Coord, Range, Strict

__all__ = ["MissionSpec", "RandomLayoutSpec", "StartSpec", "TargetsSpec"]


class StartSpec(Strict):
    """Start pose of the vehicle frame V: position in W (m), heading (deg from W's x, counter-clockwise)."""

    position_m: tuple[Coord, Coord, Coord]
    yaw_deg: Angle360 = 0.0


class TargetsSpec(Strict):
    """Circular target areas in W's xy-plane, one radius for all."""

    radius_m: Range(0.01, 100) = 0.15
    centres_m: tuple[tuple[Coord, Coord], ...]

    @field_validator("centres_m")
    @classmethod
    def _some(cls, v):
        if len(v) == 0:
            raise ValueError("expected at least one target centre")
        return v


class RandomLayoutSpec(Strict):
    """Seeded random box obstacles (:func:`nav.layout.random_box_layout`):
    ``count`` boxes standing on the floor along the route start -> targets
    (centres up to ``corridor_m`` to either side), sides drawn in
    ``size_range_m``, height ``height_m``, kept ``keep_clear_m`` from the
    start and every target, ``gap_m`` apart (the vehicle fits between them)
    and ``wall_margin_m`` inside the walls."""

    count: Annotated[int, Field(ge=1, le=50)] = 3
    seed: Annotated[int, Field(ge=0, lt=2**32)] = 0
    size_range_m: tuple[Range(0.01, 100), Range(0.01, 100)] = (0.3, 0.5)
    height_m: Range(0.01, 100) = 0.8
    keep_clear_m: Range(gt=0, le=100) = 0.8
    gap_m: Range(gt=0, le=100) = 0.8
    wall_margin_m: Range(gt=0, le=100) = 0.6
    corridor_m: Range(0, 100) = 0.5

    @field_validator("size_range_m")
    @classmethod
    def _range(cls, v):
        if v[0] > v[1]:
            raise ValueError(f"expected [min, max] with min <= max, got {list(v)}")
        return v


class MissionSpec(Strict):
    """A mission beside a pool scene (``*.mission.yaml``).

    ``scene``: the scene file (relative to the mission file); ``start``: the
    vehicle's start pose (the scene's ``rig_pose`` must equal
    ``T_W_V(start) T_V_L``); ``cruise_z_m``: depth set point (W's z, default
    the start's); ``targets``: the target areas; ``order``; timeouts (s);
    ``speed_m_s``: horizontal speed limit of the position loop;
    ``random_layout``: optional seeded obstacles replacing the scene's boxes.
    """

    scene: str
    start: StartSpec
    cruise_z_m: Coord | None = None
    targets: TargetsSpec
    order: Literal["given", "nearest"] = "given"
    target_timeout_s: Range(gt=0, le=MAX_DURATION_S) | None = None
    timeout_s: Range(gt=0, le=MAX_DURATION_S) = 600.0
    speed_m_s: Range(gt=0, le=10) = 0.1
    """Horizontal speed limit, m/s (an ROV: up to ~2 m/s; 10 m/s at most)."""
    random_layout: RandomLayoutSpec | None = None

    def start_yaw_rad(self) -> float:
        return math.radians(self.start.yaw_deg)

    def z_m(self) -> float:
        return self.start.position_m[2] if self.cruise_z_m is None else self.cruise_z_m

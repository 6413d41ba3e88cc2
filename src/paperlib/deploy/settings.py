"""Deploy settings: one frozen dataclass, loadable from a YAML file of the same keys.

Kept apart from ``params.yaml`` (the pipeline's parameters): these describe a flight
set-up (link, autopilot, failsafe limits), not the experiment. Every key has a default;
a YAML file overrides any subset. An unknown key, a wrong type, a non-finite number or a
value out of range is a ``ValueError`` naming the key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import yaml

#: Paper Sec. III-A free-flying space 5.5 m x 5.5 m x 2.0 m, placed around the tracks of
#: Table II (x from -2.8 to 2.5 m), floor at z = 0.
PAPER_FENCE_MIN_M = (-2.9, -2.75, 0.0)
PAPER_FENCE_MAX_M = (2.6, 2.75, 2.0)

#: settings that must be > 0, and those that must be >= 0 (every float must be finite)
_POSITIVE = (
    "rate_hz",
    "connect_timeout_s",
    "heartbeat_timeout_s",
    "state_timeout_s",
    "engage_timeout_s",
    "switch_radius_m",
    "arrival_radius_m",
    "max_time_s",
    "time_scale",
    "request_period_s",
    "start_radius_m",
    "max_speed_m_s",
    "max_rate_rad_s",
)
_NON_NEGATIVE = ("prestream_s", "settle_s", "geofence_margin_m", "failsafe_stream_s")


@dataclass(frozen=True)
class DeploySettings:
    """Settings of one deploy run (SI units; frames: project world ENU, z up)."""

    url: str = "udpin:127.0.0.1:14540"  #: pymavlink URL: udpin:/udpout:HOST:PORT or /dev/tty*:BAUD
    autopilot: str = "px4"  #: px4 | ardupilot (mode and arming sequence)
    rate_hz: float = 100.0  #: controller and setpoint rate (paper: 100 Hz)
    system_id: int = 1  #: our MAVLink system id (companion of vehicle 1)
    component_id: int = 191  #: our component id (MAV_COMP_ID_ONBOARD_COMPUTER)
    vehicle_system_id: int = 0  #: vehicle to fly; 0 = the first autopilot heartbeat heard
    connect_timeout_s: float = 10.0  #: wait this long for the vehicle's first heartbeat
    heartbeat_timeout_s: float = 1.5  #: failsafe when no vehicle heartbeat for this long
    state_timeout_s: float = 0.2  #: failsafe when no fresh state for this long
    prestream_s: float = 1.0  #: stream setpoints this long before requesting offboard (PX4)
    engage_timeout_s: float = 5.0  #: failsafe if offboard + armed is not reached in this time
    request_period_s: float = 0.5  #: resend mode / arm requests this often while engaging
    delay_s: float = -1.0  #: observation delay of the net input thrust; < 0 = the checkpoint's
    strategy: str = "stop_and_go"  #: stop_and_go | transition (MINCO, paper Sec. II-E)
    switch_radius_m: float = 0.3  #: switch to the next waypoint pair within this distance
    arrival_radius_m: float = 0.2  #: the flight is done within this distance of the end
    settle_s: float = 0.5  #: ... after staying there this long
    max_time_s: float = 60.0  #: failsafe (or end of a dry run) after this flight time
    start_radius_m: float = 0.5  #: refuse to engage farther than this from the track start
    geofence_min_m: tuple[float, float, float] = PAPER_FENCE_MIN_M  #: fence lower corner
    geofence_max_m: tuple[float, float, float] = PAPER_FENCE_MAX_M  #: fence upper corner
    geofence_margin_m: float = 0.3  #: the fence is the box grown by this margin
    max_speed_m_s: float = 12.0  #: faster is an absurd state
    max_rate_rad_s: float = 35.0  #: a body rate above this is an absurd state
    hover_throttle: float = 0.6  #: normalised throttle measured at hover (thrust curve)
    max_thrust_N: float = -1.0  #: thrust at full throttle; < 0 = the vehicle's thrust_max_N
    land_thrust_fraction: float = 0.85  #: safe setpoint: level attitude, this x hover thrust
    failsafe_stream_s: float = 1.0  #: stream the safe setpoint this long before exiting
    on_complete: str = "land"  #: land | hold: what the vehicle does after the last waypoint
    time_scale: float = 1.0  #: simulated seconds per wall second (SITL tests only)
    dry_run: bool = False  #: run everything but send no setpoint, mode, arm or land command

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.type == "float" and not _finite(v):
                raise ValueError(f"deploy setting {f.name} must be a finite number, got {v!r}")
            if f.type == "int" and (isinstance(v, bool) or not isinstance(v, int)):
                raise ValueError(f"deploy setting {f.name} must be an integer, got {v!r}")
        for name, allowed in (
            ("autopilot", ("px4", "ardupilot")),
            ("strategy", ("stop_and_go", "transition")),
            ("on_complete", ("land", "hold")),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(
                    f"{name} must be {' or '.join(allowed)}, got {getattr(self, name)!r}"
                )
        for name in _POSITIVE:
            if not getattr(self, name) > 0:
                raise ValueError(f"deploy setting {name} must be > 0, got {getattr(self, name)}")
        for name in _NON_NEGATIVE:
            if not getattr(self, name) >= 0:
                raise ValueError(f"deploy setting {name} must be >= 0, got {getattr(self, name)}")
        for name in ("hover_throttle", "land_thrust_fraction"):
            if not 0 < getattr(self, name) < 1:
                raise ValueError(
                    f"deploy setting {name} must lie in (0, 1), got {getattr(self, name)}"
                )
        for name in ("geofence_min_m", "geofence_max_m"):
            v = getattr(self, name)
            if not isinstance(v, list | tuple) or len(v) != 3 or not all(map(_finite, v)):
                raise ValueError(f"deploy setting {name} must be 3 finite numbers, got {v!r}")
        if any(lo >= hi for lo, hi in zip(self.geofence_min_m, self.geofence_max_m, strict=True)):
            raise ValueError(
                f"geofence_min_m {self.geofence_min_m} must be below geofence_max_m "
                f"{self.geofence_max_m} on every axis"
            )

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


def settings_from(data: dict[str, Any] | None = None, **overrides: Any) -> DeploySettings:
    """Settings from a mapping (YAML layout) and keyword overrides; unknown keys are errors."""
    merged = {**(data or {}), **overrides}
    known = {f.name for f in fields(DeploySettings)}
    unknown = sorted(set(merged) - known)
    if unknown:
        raise ValueError(f"unknown deploy settings {unknown}; known: {sorted(known)}")
    for key in ("geofence_min_m", "geofence_max_m"):
        if key in merged and isinstance(merged[key], list | tuple):
            merged[key] = tuple(merged[key])
    return replace(DeploySettings(), **merged)


def _finite(v: object) -> bool:
    """A real number (an int or a float, not a bool or a string) that is finite."""
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def load_settings(path: str | Path | None, **overrides: Any) -> DeploySettings:
    """Settings from a YAML file (or defaults when ``path`` is None) plus overrides."""
    data = {} if path is None else yaml.safe_load(Path(path).read_text()) or {}
    if not isinstance(data, dict):
        raise ValueError(f"{path}: deploy settings must be a mapping")
    return settings_from(data, **overrides)

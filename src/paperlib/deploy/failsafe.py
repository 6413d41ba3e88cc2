"""Why a deploy run ended, its exit code, and the state checks that trigger a failsafe."""

from __future__ import annotations

from enum import Enum

import numpy as np

from paperlib import quad
from paperlib.deploy.settings import DeploySettings
from paperlib.deploy.track import Track


class EndReason(Enum):
    """How a run ended: ``(exit code, failsafe?, meaning)``; a failsafe lands the vehicle."""

    COMPLETED = (0, False, "the end point was reached and held")
    DRY_RUN_DONE = (0, False, "a dry run reached max_time_s")
    NO_VEHICLE = (10, False, "no vehicle heartbeat within connect_timeout_s")
    PREFLIGHT = (11, False, "refused to engage (start too far, ArduPilot parameter, ...)")
    STATE_TIMEOUT = (12, True, "no fresh state for state_timeout_s")
    HEARTBEAT_TIMEOUT = (13, True, "no vehicle heartbeat for heartbeat_timeout_s")
    GEOFENCE = (14, True, "position outside the fence box")
    BAD_STATE = (15, True, "NaN or absurd state")
    CONTROLLER_ERROR = (16, True, "the controller raised or fell back to its safe command")
    ENGAGE_FAILED = (17, True, "offboard / armed not reached within engage_timeout_s")
    MISSION_TIMEOUT = (18, True, "not done within max_time_s")
    LOST_CONTROL = (19, True, "the autopilot left our mode or disarmed during the flight")
    INTERRUPTED = (130, True, "Ctrl-C: landed, not dropped")

    def __init__(self, code: int, failsafe: bool, meaning: str) -> None:
        self.code, self.failsafe, self.meaning = code, failsafe, meaning

    @property
    def exit_code(self) -> int:
        return self.code


def fence_box(s: DeploySettings) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) corners of the geofence, m, world (the box grown by the margin)."""
    m = s.geofence_margin_m
    return np.asarray(s.geofence_min_m) - m, np.asarray(s.geofence_max_m) + m


def check_track(track: Track, s: DeploySettings) -> None:
    """Raise ``ValueError`` naming the first track point outside the fence's box.

    The box itself, not the fence grown by ``geofence_margin_m``: that margin is room for
    overshoot, and a target beyond the box would send the vehicle out of it.
    """
    lo, hi = np.asarray(s.geofence_min_m), np.asarray(s.geofence_max_m)
    named = [("start", track.start)]
    named += [(f"waypoint {i + 1}", w) for i, w in enumerate(track.waypoints.reshape(-1, 3))]
    for name, p in [*named, ("end", track.end)]:
        if np.any(p < lo) or np.any(p > hi):
            raise ValueError(
                f"track {name} {np.round(p, 3).tolist()} lies outside the geofence box "
                f"{list(s.geofence_min_m)}..{list(s.geofence_max_m)} (deploy settings "
                "geofence_min_m, geofence_max_m)"
            )


def check_state(x: np.ndarray, s: DeploySettings) -> tuple[EndReason, str] | None:
    """None for a sane state inside the fence, else the reason and a message."""
    x = np.asarray(x, dtype=float)
    if x.shape != (quad.NX,) or not np.all(np.isfinite(x)):
        return EndReason.BAD_STATE, f"non-finite state {np.array2string(x, precision=3)}"
    qn = np.linalg.norm(x[quad.Q])
    if abs(qn - 1.0) > 0.1:
        return EndReason.BAD_STATE, f"attitude quaternion norm {qn:.3f} is not 1"
    speed = np.linalg.norm(x[quad.V])
    if speed > s.max_speed_m_s:
        return EndReason.BAD_STATE, f"speed {speed:.2f} m/s above {s.max_speed_m_s} m/s"
    rate = np.max(np.abs(x[quad.W]))
    if rate > s.max_rate_rad_s:
        return EndReason.BAD_STATE, f"body rate {rate:.1f} rad/s above {s.max_rate_rad_s}"
    lo, hi = fence_box(s)
    p = x[quad.P]
    if np.any(p < lo) or np.any(p > hi):
        return EndReason.GEOFENCE, f"position {np.round(p, 3).tolist()} outside fence {lo}..{hi}"
    return None

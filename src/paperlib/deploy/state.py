"""Vehicle state from MAVLink messages, converted to the project frames at arrival.

LOCAL_POSITION_NED gives position and velocity, ATTITUDE_QUATERNION attitude and body
rates; ODOMETRY (MAV_FRAME_LOCAL_NED / MAV_FRAME_BODY_FRD, velocity in the body frame as
the message defines) gives everything at once. A state is complete once both halves
have arrived; its age is that of the older half.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from paperlib import quad
from paperlib.deploy.frames import NedState, state_from_ned

STATE_TYPES = ("LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "ODOMETRY")


@dataclass(frozen=True)
class StateSample:
    """A complete vehicle state.

    Attributes
    ----------
    x : (13,) state, layout of :mod:`paperlib.quad`, ENU/FLU.
    recv_s : local clock time the older half arrived, s.
    sample_s : vehicle clock time of the older half (``time_boot_ms`` / ``time_usec``), s.
    """

    x: np.ndarray
    recv_s: float
    sample_s: float


class StateAssembler:
    """Collects state messages of one vehicle and returns the latest complete state."""

    def __init__(self) -> None:
        self._pv: tuple[np.ndarray, np.ndarray, float, float] | None = None
        self._att: tuple[np.ndarray, np.ndarray, float, float] | None = None

    def feed(self, msg, now: float) -> bool:
        """Take one message (any type); True if it was a state message."""
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            pos, vel = [msg.x, msg.y, msg.z], [msg.vx, msg.vy, msg.vz]
            self._pv = (np.array(pos), np.array(vel), now, msg.time_boot_ms * 1e-3)
        elif kind == "ATTITUDE_QUATERNION":
            q = np.array([msg.q1, msg.q2, msg.q3, msg.q4])
            w = np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed])
            self._att = (q, w, now, msg.time_boot_ms * 1e-3)
        elif kind == "ODOMETRY":
            q = np.array(msg.q, dtype=float)
            v_body = np.array([msg.vx, msg.vy, msg.vz])
            v_ned = quad.quat_to_rotmat(q) @ v_body  # body FRD -> world NED
            ts = msg.time_usec * 1e-6
            self._pv = (np.array([msg.x, msg.y, msg.z]), v_ned, now, ts)
            self._att = (q, np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed]), now, ts)
        else:
            return False
        return True

    def latest(self) -> StateSample | None:
        """The newest complete state, or None before both halves arrived."""
        if self._pv is None or self._att is None:
            return None
        pos, vel, t_pv, s_pv = self._pv
        q, w, t_att, s_att = self._att
        x = state_from_ned(NedState(pos, vel, q, w))
        return StateSample(x, min(t_pv, t_att), min(s_pv, s_att))

"""The tracks of the paper's experiments, defined once (positions in m, world, z-up)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from paperlib.planning import Task

#: Paper Table II: start point, wp1..wp7 and the endpoint of the multi-waypoint flight.
TRACK7_START = np.array([-2.8, 1.0, 1.0])
TRACK7_WAYPOINTS = np.array(
    [
        [0.0, 0.4, 1.9],
        [2.5, 0.0, 1.0],
        [0.0, -1.0, 0.4],
        [-2.5, -0.6, 1.0],
        [-0.5, 1.0, 1.5],
        [2.2, 0.4, 1.0],
        [0.0, -0.4, 0.6],
    ]
)
TRACK7_END = np.array([-2.2, -1.5, 1.0])

#: Paper Table III, CPC row: t_f [s], v_max [m/s], E_max [m]; T_p was 9 min.
PAPER_TRACK7 = {
    "cpc": {"tf_s": 6.66, "vmax_m_s": 5.8, "emax_m": 0.29, "tp": "9 min"},
    "minco": {"tf_s": 8.20, "vmax_m_s": 5.0, "emax_m": 0.18, "tp": "<= 0.01 s"},
    "wncnet": {"tf_s": 7.09, "vmax_m_s": 5.6, "emax_m": 0.22, "tp": "<= 0.01 s"},
}

#: Paper Sec. III-B: mean optimal time of 1000 random two-waypoint CPC tasks.
PAPER_TASKS_MEAN_TF_S = 1.89


def track7_task() -> Task:
    """The 7-waypoint flight: hover at the start, pass wp1..wp7, hover at the endpoint."""
    return Task(TRACK7_START, np.vstack([TRACK7_WAYPOINTS, TRACK7_END]), name="track7")


#: Paper Sec. III-B real-world two-waypoint task (Fig. exp_single); used by the delay sweep.
PAPER_SINGLE_START = np.array([-2.55, 1.0, 1.0])
PAPER_SINGLE_WAYPOINTS = np.array([[0.0, 0.25, 1.4], [2.5, 1.1, 1.0]])

#: Paper Sec. III-B simulation results over 1000 tasks.
PAPER_SIM = {
    "cpc_tf_mean_s": 1.89,
    "net_tf_mean_s": 1.91,
    "cpc_wp1_err_mean_m": 0.19,
    "net_wp1_err_mean_m": 0.24,
}


def single_task() -> Task:
    """The paper's two-waypoint flight: hover at the start, pass wp1, hover at wp2."""
    return Task(PAPER_SINGLE_START, PAPER_SINGLE_WAYPOINTS, name="paper-single")


# --------------------------------------------------------------------------------------
# Paper Table I: two-waypoint flights through a waypoint moving on a circle
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MovingTrack:
    """Start and end hover points and a waypoint on a horizontal circle (paper Table I).

    The waypoint is ``centre + radius [sin(omega t + phase), cos(omega t + phase), 0]``
    with ``t`` the time since the flight started (s).

    Attributes
    ----------
    name : label.
    start, end : (3,) hover points, m, world.
    centre : (3,) centre of the circle, m.
    phase_rad : phase of the circle at ``t = 0``, rad.
    paper_emax_m : maximum error over the paper's 3 laps, m.
    radius_m, omega_rad_s : circle radius (m) and angular rate (rad/s).
    """

    name: str
    start: np.ndarray
    end: np.ndarray
    centre: np.ndarray
    phase_rad: float
    paper_emax_m: float
    radius_m: float = 0.5
    omega_rad_s: float = np.pi / 5

    def position(self, t: np.ndarray | float) -> np.ndarray:
        """Waypoint position (..., 3) at times ``t`` (...) s, m."""
        a = self.omega_rad_s * np.asarray(t, dtype=float) + self.phase_rad
        off = np.stack([np.sin(a), np.cos(a), np.zeros_like(a)], axis=-1)
        return np.asarray(self.centre) + self.radius_m * off


MOVING_FLIGHTS: tuple[MovingTrack, ...] = (
    MovingTrack("flight 1", np.array([-2.5, 1.0, 1.0]), np.array([2.5, 1.0, 1.0]),
                np.array([0.0, 1.5, 1.5]), 0.0, 0.39),
    MovingTrack("flight 2", np.array([2.5, 1.0, 1.0]), np.array([-2.5, -1.0, 1.0]),
                np.array([0.0, 0.0, 1.0]), 1.0, 0.29),
    MovingTrack("flight 3", np.array([-2.5, -1.0, 1.0]), np.array([2.5, -1.0, 1.0]),
                np.array([0.0, -1.5, 0.5]), 1.5, 0.37),
    MovingTrack("flight 4", np.array([2.5, -1.0, 1.0]), np.array([-2.5, 1.0, 1.0]),
                np.array([0.0, 0.0, 1.0]), 1.0, 0.25),
)  # fmt: skip


# --------------------------------------------------------------------------------------
# Paper Fig. flower: one lap of an 11-petal flower, 22 waypoints
# --------------------------------------------------------------------------------------

FLOWER_CENTRE = np.array([0.0, 0.0, 1.2])  #: centre of the flower, m (start and end hover)
FLOWER_R_OUT_M = 2.5  #: radius of the petal tips, m
FLOWER_R_IN_M = 1.5  #: radius of the points between the petals, m


def flower_waypoints(
    n_petals: int = 11,
    r_out: float = FLOWER_R_OUT_M,
    r_in: float = FLOWER_R_IN_M,
    centre: np.ndarray = FLOWER_CENTRE,
) -> np.ndarray:
    """(2 n_petals, 3) waypoints alternating petal tip / inner point around ``centre``.

    Point ``k`` lies at angle ``2 pi k / (2 n_petals)``, radius ``r_out`` for even ``k``
    and ``r_in`` for odd ``k``, at the centre's height (the paper gives no coordinates).
    """
    k = np.arange(2 * n_petals)
    ang = 2 * np.pi * k / (2 * n_petals)
    r = np.where(k % 2 == 0, r_out, r_in)
    c = np.asarray(centre, dtype=float)
    return np.stack([c[0] + r * np.cos(ang), c[1] + r * np.sin(ang), np.full(len(k), c[2])], 1)


def flower_task() -> Task:
    """Hover at the centre, one lap through the 22 flower waypoints, hover at the centre."""
    return Task(FLOWER_CENTRE, np.vstack([flower_waypoints(), FLOWER_CENTRE]), name="flower")

"""The tracks of the paper's experiments, defined once (positions in m, world, z-up)."""

from __future__ import annotations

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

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

"""State-control pairs with observation delay (paper eqs. 6-7).

For a controller running at period ``dt`` with delay ``d`` (both in seconds, ``d`` a
whole multiple of ``dt``), the pair at controller time ``t = j dt`` is::

    network_input(x(t - d), T(t - d), wp1, wp2)  ->  network_target(x(t + dt), T(t + dt))

(``dataset.targets: state``). With ``rate_loop`` the target is instead the command that,
held over ``[t, t + dt)``, replays the plan in :mod:`paperlib.sim`: the body-rate command
under which the simulator's rate loop moves the rate from ``omega(t)`` to
``omega(t + dt)``, and the plan's mean thrust over the period (:func:`command_targets`).

States between nodes come from re-integrating the optimal inputs
(:meth:`Trajectory.at`); before ``t = 0`` the vehicle hovers at the start (hover
thrust); after ``t_f`` it hovers at wp2 (final position and attitude, zero velocity and
rates, hover thrust) for ``hover_tail_s`` so the net learns to hold the hover. Pairs run
for ``t = 0, dt, ...`` while ``t + dt <= t_f + hover_tail_s``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from paperlib import quad
from paperlib.config import Params, SimParams
from paperlib.dataset import store
from paperlib.dataset.headings import attach
from paperlib.dataset.tasks import split_tasks
from paperlib.planning import Trajectory
from paperlib.policy import INPUT_NAMES, OUTPUT_NAMES, input_names, network_input, network_target
from paperlib.sim import rate_loop_reach, simulate

IN_COLS: tuple[str, ...] = tuple(f"in_{n}" for n in INPUT_NAMES)
OUT_COLS: tuple[str, ...] = tuple(f"out_{n}" for n in OUTPUT_NAMES)


def in_cols(heading: bool) -> tuple[str, ...]:
    """Input columns of a pairs file: :data:`IN_COLS`, or those of the heading layout."""
    return tuple(f"in_{n}" for n in input_names(heading))


@dataclass(frozen=True)
class Pairs:
    """Pairs of one trajectory.

    Attributes
    ----------
    t : (S,) controller times, s.
    inputs : (S, 12) network inputs (layout :data:`paperlib.policy.INPUT_NAMES`), or
        (S, 14) for a task with headings (:data:`paperlib.policy.HEADING_INPUT_NAMES`).
    targets : (S, 4) network targets (layout :data:`paperlib.policy.OUTPUT_NAMES`).
    """

    t: np.ndarray
    inputs: np.ndarray
    targets: np.ndarray


def delay_steps(delay_s: float, period_s: float) -> int:
    """``d`` of the paper: the delay in control periods; raise if not a whole number."""
    if period_s <= 0:
        raise ValueError(f"control period must be positive, got {period_s} s")
    n = delay_s / period_s
    if delay_s < 0 or abs(n - round(n)) > 1e-6:
        raise ValueError(
            f"delay ({delay_s} s) must be a non-negative whole multiple of the control "
            f"period ({period_s} s)"
        )
    return round(n)


def states_at(
    traj: Trajectory, times: np.ndarray, veh: quad.Vehicle
) -> tuple[np.ndarray, np.ndarray]:
    """States (S, 13) and thrust (S,) N at ``times`` (S,) s, padded with hover outside [0, t_f].

    Before 0: hover at the start (``start_yaw``), thrust m g. In [0, t_f]: re-integrated
    state and the piecewise-constant thrust. After t_f: the final node's position and
    attitude with zero velocity and rates, thrust m g.
    """
    times = np.asarray(times, dtype=float)
    x = np.empty((len(times), quad.NX))
    thrust = np.full(len(times), veh.hover_thrust_N)
    eps = 1e-9
    before, after = times < -eps, times > traj.t_final + eps
    inside = ~(before | after)
    x[before] = quad.hover_state(traj.task.start, traj.task.start_yaw)
    if np.any(inside):
        xs, us = traj.at(np.clip(times[inside], 0.0, traj.t_final), veh)
        x[inside], thrust[inside] = xs, us[:, 0]
    tail = traj.x[-1].copy()
    tail[quad.V], tail[quad.W] = 0.0, 0.0
    x[after] = tail
    return x, thrust


def mean_thrust(traj: Trajectory, t0: np.ndarray, t1: np.ndarray, veh: quad.Vehicle) -> np.ndarray:
    """Mean planned thrust (S,) over ``[t0, t1)``, N; hover thrust outside [0, t_f]."""
    # Exact integral of the piecewise-constant thrust, extended by the hover thrust.
    F = np.concatenate([[0.0], np.cumsum(traj.u[:, 0] * np.diff(traj.t))])

    def integral(t: np.ndarray) -> np.ndarray:
        outside = np.minimum(t, 0.0) + np.maximum(t - traj.t_final, 0.0)
        return np.interp(np.clip(t, 0.0, traj.t_final), traj.t, F) + veh.hover_thrust_N * outside

    return (integral(t1) - integral(t0)) / (t1 - t0)


def command_targets(
    traj: Trajectory,
    times: np.ndarray,
    veh: quad.Vehicle,
    period_s: float,
    replay: SimParams | None = None,
) -> np.ndarray:
    """Network targets (S, 4) of the commands held from ``times`` (S,) for one period.

    ``replay`` None: the plan's rate and thrust at ``t + dt`` (paper eq. 7). Otherwise the
    command under which that simulator replays the plan: ``omega(t) + (omega(t + dt) -
    omega(t)) / r`` with ``r`` of :func:`paperlib.sim.rate_loop_reach`, and the plan's mean
    thrust over the period (the simulator's thrust follows its command when
    ``thrust_tau_s`` is 0).
    """
    x1, T1 = states_at(traj, times + period_s, veh)
    if replay is None:
        return network_target(x1, T1)
    x0, _ = states_at(traj, times, veh)
    w0 = x0[:, quad.W]
    x1[:, quad.W] = w0 + (x1[:, quad.W] - w0) / rate_loop_reach(replay)
    return network_target(x1, mean_thrust(traj, times, times + period_s, veh))


def replay_window(
    traj: Trajectory,
    t0: float,
    n: int,
    veh: quad.Vehicle,
    sim: SimParams,
    replay: SimParams | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Fly the targets of ``n`` periods from the plan's state at ``t0``, open loop.

    Returns the simulated state (13,) after ``n`` periods and the plan's state then: how
    far the commands a net learns carry the vehicle off its plan without feedback.
    """
    dt = sim.control_period_s
    cmds = command_targets(traj, t0 + np.arange(n) * dt, veh, dt, replay)[:, [3, 0, 1, 2]]
    x0 = states_at(traj, np.array([t0]), veh)[0]
    T0 = mean_thrust(traj, np.array([t0 - dt]), np.array([t0]), veh)

    def ctrl(t: float, obs: np.ndarray) -> np.ndarray:
        return cmds[None, min(round(t / dt), n - 1)]

    res = simulate(x0, ctrl, veh, sim, n * dt, thrust0=T0)
    return res.x[0, -1], states_at(traj, np.array([t0 + n * dt]), veh)[0][0]


def make_pairs(
    traj: Trajectory,
    veh: quad.Vehicle,
    period_s: float,
    delay_s: float,
    hover_tail_s: float,
    replay: SimParams | None = None,
) -> Pairs:
    """Pairs of one trajectory (paper eq. 7) at controller period ``period_s``.

    Parameters
    ----------
    traj : a solved two-waypoint trajectory (waypoints [wp1, wp2]).
    veh : the vehicle (for re-integration and the hover thrust).
    period_s : control period dt, s.
    delay_s : observation delay d, s; a whole multiple of ``period_s``.
    hover_tail_s : hover appended after t_f, s.
    replay : the simulator whose commands the targets are (``dataset.targets:
        rate_loop``); None: the plan's state at t + dt (see :func:`command_targets`).
    """
    d = delay_steps(delay_s, period_s)
    n = int(np.floor((traj.t_final + hover_tail_s) / period_s + 1e-9))  # t + dt <= end
    j = np.arange(n)
    t = j * period_s
    x_in, T_in = states_at(traj, (j - d) * period_s, veh)
    wp1, wp2 = traj.task.waypoints[0], traj.task.waypoints[-1]
    hd = traj.task.headings
    inputs = network_input(x_in, T_in, wp1, wp2, None if hd is None else hd[[0, -1]])
    return Pairs(t, inputs, command_targets(traj, t, veh, period_s, replay))


def replay_sim(P: Params) -> SimParams | None:
    """The ``replay`` argument of :func:`make_pairs` that ``dataset.targets`` asks for."""
    return P.sim if P.dataset.targets == "rate_loop" else None


@dataclass(frozen=True)
class PairsResult:
    """Where the pairs went: ``train`` and ``val`` Parquet paths and their row counts."""

    train: Path
    val: Path
    n_train: int
    n_val: int
    val_tasks: list[int]


def pairs_frame(task: int, pairs: Pairs) -> pd.DataFrame:
    """One trajectory's pairs as rows: ``task``, ``t_s``, :func:`in_cols`, :data:`OUT_COLS`."""
    cols = [*in_cols(pairs.inputs.shape[1] != len(IN_COLS)), *OUT_COLS]
    df = pd.DataFrame(np.hstack([pairs.inputs, pairs.targets]), columns=cols)
    df.insert(0, "t_s", pairs.t)
    df.insert(0, "task", np.full(len(pairs.t), task, dtype=np.int64))
    return df


def build_pairs(P: Params, data_dir: str | Path) -> PairsResult:
    """Pairs of every solved trajectory, split by task (never by pair), saved as Parquet.

    Writes ``<data_dir>/pairs/train.parquet`` and ``val.parquet`` (float32 features,
    written to a temporary file and renamed).
    """
    data_dir = Path(data_dir)
    ds = store.read_dataset(data_dir)
    veh = P.vehicle.to_vehicle()
    is_val = split_tasks(P.seed, P.dataset.n_tasks, P.dataset.val_fraction)
    heading = P.dataset.heading_range_deg > 0
    frames: dict[str, list[pd.DataFrame]] = {"train": [], "val": []}
    for i, traj in attach(store.trajectories(ds), P).items():
        pairs = make_pairs(
            traj,
            veh,
            P.sim.control_period_s,
            P.dataset.delay_s,
            P.dataset.hover_tail_s,
            replay_sim(P),
        )
        frames["val" if is_val[i] else "train"].append(pairs_frame(i, pairs))
    out = data_dir / "pairs"
    out.mkdir(parents=True, exist_ok=True)
    paths, counts = {}, {}
    for name, parts in frames.items():
        df = pd.concat(parts, ignore_index=True) if parts else pairs_frame(0, _no_pairs(heading))
        cols = [*in_cols(heading), *OUT_COLS]
        df[cols] = df[cols].astype(np.float32)
        path = out / f"{name}.parquet"
        tmp = path.with_suffix(f".{os.getpid()}.part")
        df.to_parquet(tmp, index=False)
        os.replace(tmp, path)
        paths[name], counts[name] = path, len(df)
    val_tasks = sorted(int(i) for i in ds.tasks["task"] if is_val[i])
    return PairsResult(paths["train"], paths["val"], counts["train"], counts["val"], val_tasks)


def _no_pairs(heading: bool) -> Pairs:
    return Pairs(np.zeros(0), np.zeros((0, len(in_cols(heading)))), np.zeros((0, len(OUT_COLS))))

"""The deploy flight log: one row per control tick, written as Parquet, and its summary.

Columns: ``t_s`` (local clock since the loop started), ``phase``, ``late_s`` (tick start
minus its scheduled time), ``dt_s`` (since the previous tick), ``compute_s`` (controller
wall time), the state ``px..wz`` (project frames, NaN before the first state),
``state_age_s`` (now minus the arrival of the state used), ``latency_s`` (vehicle sample
time to arrival, from TIMESYNC; NaN until synchronised), the command ``cmd_T_N``,
``cmd_wx..wz`` (rad/s, FLU), ``throttle`` (0..1), ``sent``, the target pair index
``target`` and ``safe`` (the controller fell back to its safe command).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from paperlib import sim

STATE_COLS = ("px", "py", "pz", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "wx", "wy", "wz")
CMD_COLS = ("cmd_T_N", "cmd_wx", "cmd_wy", "cmd_wz")


class FlightLog:
    """Accumulates tick rows; :meth:`frame` and :meth:`summary` read them back."""

    def __init__(self) -> None:
        self.rows: list[dict[str, Any]] = []

    def add(self, **row: Any) -> None:
        self.rows.append(row)

    def frame(self) -> pd.DataFrame:
        return pd.DataFrame(self.rows)


def _stats(a: np.ndarray, prefix: str) -> dict[str, float]:
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {}
    return {
        f"{prefix}_mean_s": float(np.mean(a)),
        f"{prefix}_p95_s": float(np.percentile(a, 95)),
        f"{prefix}_max_s": float(np.max(a)),
    }


def loop_timing(df: pd.DataFrame, period_s: float) -> dict[str, float]:
    """Rate and jitter of the command loop over the ``fly`` phase (all ticks if none)."""
    fly = df[df["phase"] == "fly"] if "phase" in df and (df["phase"] == "fly").any() else df
    if len(fly) < 3:
        return {"n_ticks": len(fly)}
    t = fly["t_s"].to_numpy()
    dt = np.diff(t)
    out = {
        "n_ticks": len(fly),
        "loop_rate_hz": float((len(t) - 1) / (t[-1] - t[0])),
        "period_target_s": period_s,
        "period_mean_s": float(np.mean(dt)),
        "jitter_std_s": float(np.std(dt)),
        "jitter_p99_s": float(np.percentile(np.abs(dt - period_s), 99)),
        "late_p99_s": float(np.percentile(fly["late_s"], 99)),
        "overruns": int(np.sum(dt > 1.5 * period_s)),
    }
    out.update(_stats(fly["compute_s"].to_numpy(), "compute"))
    out.update(_stats(fly["state_age_s"].to_numpy(), "state_age"))
    out.update(_stats(fly["latency_s"].to_numpy(), "latency"))
    return out


LATE_SHARE = 0.05  #: more late ticks than this share of the flight: the loop fell behind


def behind_schedule(timing: dict[str, float]) -> str | None:
    """Why the loop fell behind its rate (more than :data:`LATE_SHARE` of the ``fly``
    ticks over 1.5 periods apart), from :func:`loop_timing`'s output; None if it kept up.

    Late ticks send each command late and fly a different flight from the simulator's.
    """
    n, late = timing.get("n_ticks", 0), timing.get("overruns", 0)
    if n < 3 or late <= LATE_SHARE * n:
        return None
    period = timing["period_target_s"]
    return (
        f"the loop fell behind its {1 / period:.0f} Hz schedule: {late} of {n} ticks late, "
        f"{timing.get('loop_rate_hz', float('nan')):.0f} Hz achieved, controller compute "
        f"mean {timing.get('compute_mean_s', float('nan')) * 1e3:.1f} ms of the "
        f"{period * 1e3:.0f} ms period (time one tick with benchmarks/deploy_tick.py; "
        f"keep other load off this computer)"
    )


def waypoint_errors(df: pd.DataFrame, points: np.ndarray) -> list[float]:
    """Closest approach (m) of the logged ``fly`` path to each point (interpolated)."""
    fly = df[(df["phase"] == "fly") & np.isfinite(df["px"])] if len(df) else df
    if len(fly) < 1:
        return [float("nan")] * len(points)
    path = fly[["px", "py", "pz"]].to_numpy()[None]
    t = fly["t_s"].to_numpy()
    return [float(sim.closest_approach(t, path, p)[0][0]) for p in points]


def write_log(df: pd.DataFrame, summary: dict[str, Any], path: str | Path) -> Path:
    """Write ``path`` (Parquet) and ``path`` with suffix ``.summary.json``; returns the latter."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    df.to_parquet(path, index=False)
    side = path.with_suffix(".summary.json")
    side.write_text(json.dumps(summary, indent=2, default=float) + "\n")
    return side

"""Track files for the deploy script and the stop-and-go waypoint switcher.

A track file is YAML in the project's world frame (ENU, z up, metres)::

    start: [-2.55, 1.0, 1.0]        # hover point the flight starts from
    waypoints:                      # passed in order (may be empty)
      - [0.0, 0.25, 1.4]
    end: [2.5, 1.1, 1.0]            # hover point the flight ends at
    headings_rad: null              # optional, one per waypoint (not used by this net)

``track7`` (paper Table II) and ``single`` (paper Fig. exp_single) are built in.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from paperlib.evaluation import tracks

_KEYS = {"start", "waypoints", "end", "headings_rad"}


@dataclass(frozen=True)
class Track:
    """Start, waypoints (K, 3) and end of a flight, m, world (ENU)."""

    start: np.ndarray
    waypoints: np.ndarray
    end: np.ndarray
    headings_rad: np.ndarray | None = None

    @property
    def points(self) -> np.ndarray:
        """(K + 1, 3) every target in order: the waypoints, then the end."""
        return np.vstack([self.waypoints.reshape(-1, 3), self.end[None]])


def _vec(value: object, key: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"track key {key!r} must be 3 finite numbers, got {value!r}")
    return arr


def parse_track(data: dict, source: str = "track") -> Track:
    """Validate a parsed YAML mapping into a :class:`Track`."""
    if not isinstance(data, dict):
        raise ValueError(f"{source}: a track must be a mapping, got {type(data).__name__}")
    problems = []
    if unknown := sorted(set(data) - _KEYS):
        problems.append(f"unknown keys {unknown}")
    if missing := sorted({"start", "end"} - set(data)):
        problems.append(f"missing {missing}")
    if problems:
        raise ValueError(f"{source}: {', '.join(problems)} (a track has {sorted(_KEYS)})")
    wps = data.get("waypoints") or []
    waypoints = np.array([_vec(w, f"waypoints[{i}]") for i, w in enumerate(wps)]).reshape(-1, 3)
    headings = data.get("headings_rad")
    if headings is not None:
        headings = np.asarray(headings, dtype=float)
        if headings.shape != (len(waypoints),):
            raise ValueError(f"{source}: headings_rad needs one value per waypoint")
    return Track(_vec(data["start"], "start"), waypoints, _vec(data["end"], "end"), headings)


def load_track(spec: str | Path) -> Track:
    """A built-in track (``track7``, ``single``) or a YAML track file."""
    if str(spec) == "track7":
        return Track(tracks.TRACK7_START, tracks.TRACK7_WAYPOINTS, tracks.TRACK7_END)
    if str(spec) == "single":
        return Track(
            tracks.PAPER_SINGLE_START,
            tracks.PAPER_SINGLE_WAYPOINTS[:1],
            tracks.PAPER_SINGLE_WAYPOINTS[1],
        )
    path = Path(spec)
    if not path.is_file():
        raise FileNotFoundError(f"track {spec!r} is neither a built-in name nor a file")
    return parse_track(yaml.safe_load(path.read_text()), str(path))


def track_dict(track: Track) -> dict:
    """Plain mapping of a track (the YAML file layout)."""
    return {
        "start": track.start.tolist(),
        "waypoints": track.waypoints.tolist(),
        "end": track.end.tolist(),
        "headings_rad": None if track.headings_rad is None else track.headings_rad.tolist(),
    }


class WaypointSwitcher:
    """Plain stop-and-go target selection for the two-waypoint net.

    The targets are the pair ``(points[k], points[k + 1])`` of :attr:`Track.points`; the
    switcher moves to the next pair when the vehicle comes within ``radius_m`` of
    ``points[k]``. The last pair ``(w_K, end)`` is kept to the end of the flight (the net
    was trained to pass wp1 and hover at wp2). A track without waypoints flies
    ``(end, end)``. The MINCO transition of the paper replaces this switcher elsewhere.

    Parameters
    ----------
    track : the flight.
    radius_m : pass radius for switching, m.
    """

    def __init__(self, track: Track, radius_m: float) -> None:
        if radius_m <= 0:
            raise ValueError(f"switch radius must be > 0, got {radius_m}")
        pts = track.points
        self.points = pts if len(pts) > 1 else np.vstack([pts, pts])
        self.radius = float(radius_m)
        self.index = 0  #: current pair index k

    @property
    def last_pair(self) -> bool:
        return self.index >= len(self.points) - 2

    def targets(self) -> tuple[np.ndarray, np.ndarray]:
        """Current ``(wp1, wp2)``, m, world."""
        return self.points[self.index], self.points[self.index + 1]

    def update(self, p: np.ndarray) -> bool:
        """Advance on a pass of the current wp1 by position ``p`` (3,); True if it switched."""
        if self.last_pair or np.linalg.norm(p - self.points[self.index]) > self.radius:
            return False
        self.index += 1
        return True

"""MAVLink deploy script and simulated vehicle (paperlib.deploy), over UDP loopback and a pty.

Flights run in real time (the SITL in a thread), a few seconds each. Measured loop rate,
jitter and failsafe reaction are printed (``pytest -s tests/test_deploy.py``).
"""

from __future__ import annotations

import contextlib
import json
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from paperlib import config, quad
from paperlib.deploy import frames
from paperlib.deploy.failsafe import EndReason, check_state
from paperlib.deploy.flightlog import CMD_COLS
from paperlib.deploy.link import LockstepClock, open_link
from paperlib.deploy.runner import Deployment, FlightOutcome
from paperlib.deploy.settings import PAPER_FENCE_MAX_M, DeploySettings, settings_from
from paperlib.deploy.sitl import SitlConfig, SitlVehicle, fly_lockstep, pty_pair
from paperlib.deploy.throttle import ThrottleCurve
from paperlib.deploy.track import Track, WaypointSwitcher, load_track, parse_track, track_dict

pytestmark = pytest.mark.realtime  # wall-clock flights: make test runs this file alone

ROOT = Path(__file__).resolve().parents[1]
P = config.load(ROOT / "params.yaml")
VEH = P.vehicle.to_vehicle()
START, WP1, WP2 = np.array([-1.0, 0.0, 1.0]), np.array([0.5, 0.8, 1.4]), np.array([1.5, -0.5, 1.0])
TASK = Track(START, WP1[None], WP2)
#: The vehicle shares this interpreter with the loop: a stall of the machine can hold back
#: its 1 Hz heartbeat past the default 1.5 s timeout (once, on this 2-core machine, in a
#: full-speed flight), so the flights allow 3 s; the heartbeat failsafe's own test flies
#: with the default.
FAST = {"failsafe_stream_s": 0.3, "connect_timeout_s": 3.0, "heartbeat_timeout_s": 3.0}
#: Wall-clock flights compared with the simulator run the simulated clock at half speed
#: (both ends), so each 10 ms tick has 20 ms of wall time: the vehicle shares this
#: interpreter (and the GIL) with the loop, and a loaded 2-core CI machine otherwise falls
#: behind the 100 Hz schedule (late ticks, not a deploy fault, change the flight). Whether
#: a machine keeps up at full speed is measured by benchmarks/deploy_tick.py, not asserted.
WALL_CLOCK = {"time_scale": 0.5}


def hover_policy(x: np.ndarray) -> np.ndarray:
    """A stand-in net that commands hover: [omega = 0, T = m g]."""
    return np.tile([0.0, 0.0, 0.0, VEH.hover_thrust_N], (len(x), 1))


@pytest.fixture(scope="module")
def tiny_net(tmp_path_factory):
    """A small WN&CNet trained on the CPC pairs of one plan of the test task (~5 s).

    It learns that one flight only: it passes wp1 but does not hold the hover at wp2 in
    closed loop (the real net comes from the train stage).
    """
    from paperlib.dataset.pairs import make_pairs
    from paperlib.planning import Task
    from paperlib.planning.multiphase import MultiPhasePlanner
    from paperlib.policy.network import NetConfig
    from paperlib.policy.train import TrainConfig, save_checkpoint, train

    pp = P.planner.model_copy(update={"codegen": False, "nodes_min": 20, "nodes_max": 20})
    mp = MultiPhasePlanner(VEH, pp, P.d_tol_m)
    pairs = make_pairs(mp.plan(Task(START, [WP1, WP2], name="deploy")), VEH, 0.01, 0.03, 0.5)
    cfg = TrainConfig(
        epochs=100, batch_size=64, lr=3e-3, lr_patience=100, patience=100, seed=0, device="cpu"
    )
    xi, yo = pairs.inputs, pairs.targets
    res = train(xi, yo, xi, yo, NetConfig(hidden=(32, 32)), cfg, progress=False)
    path = tmp_path_factory.mktemp("net") / "wncnet.ckpt"
    save_checkpoint(path, res.model, {"delay_s": 0.03})
    return path


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def sitl_running(cfg: SitlConfig, conn=None) -> Iterator[SitlVehicle]:
    sitl = SitlVehicle(cfg, VEH, P.sim, conn=conn)
    stop = threading.Event()
    th = threading.Thread(target=sitl.run, args=(stop,), daemon=True)
    th.start()
    try:
        yield sitl
    finally:
        stop.set()
        th.join(5)
        sitl.conn.close()


def fly(
    policy,
    settings: DeploySettings | None = None,
    sitl_cfg: SitlConfig | None = None,
    track: Track = TASK,
    log_path: Path | None = None,
    start: tuple[float, float, float] | None = None,
    params=None,
    lockstep: bool = False,
    **overrides,
) -> tuple[FlightOutcome, SitlVehicle]:
    """Fly ``track`` on a SITL vehicle over UDP loopback; returns (outcome, vehicle).

    ``lockstep``: both ends on one :class:`LockstepClock` (simulated time, no jitter); else
    the vehicle runs at the settings' ``time_scale`` too.
    """
    s = settings or settings_from({**FAST, **overrides})
    cfg = sitl_cfg or SitlConfig()
    start = tuple(track.start) if start is None else start
    kw = dict(delay_s=0.03, log_path=log_path, params=params)
    if lockstep:
        return fly_lockstep(s, policy, VEH, track, P.sim, replace(cfg, start=start), **kw)
    port = free_port()
    conn = open_link(f"udpin:127.0.0.1:{port}", s.system_id, s.component_id)  # bind first
    cfg = replace(cfg, url=f"udpout:127.0.0.1:{port}", start=start, time_scale=s.time_scale)
    with sitl_running(cfg) as sitl:
        out = Deployment(s, policy, VEH, track, conn=conn, **kw).run()
    conn.close()
    return out, sitl


def load_net(path: Path):
    from paperlib.policy.export import load_policy

    return load_policy(path)[0]


# ------------------------------------------------------------------------ frames
def test_ned_frd_round_trip_and_known_case() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        x = quad.hover_state(rng.uniform(-3, 3, 3), yaw=rng.uniform(-np.pi, np.pi))
        q = rng.normal(size=4)
        x[quad.Q] = q / np.linalg.norm(q)
        x[quad.V], x[quad.W] = rng.normal(size=3), rng.normal(size=3)
        back = frames.state_from_ned(frames.state_to_ned(x))
        np.testing.assert_allclose(back, x, atol=1e-12)
    # Level, facing North, 2 m up, moving North-East at 1 m/s, rolling right (FRD +x).
    ned = frames.NedState(
        np.array([1.0, 2.0, -2.0]),
        np.array([1.0, 1.0, -0.5]),
        np.array([1.0, 0, 0, 0]),
        np.array([0.3, 0.2, 0.1]),
    )
    x = frames.state_from_ned(ned)
    np.testing.assert_allclose(x[quad.P], [2.0, 1.0, 2.0])
    np.testing.assert_allclose(x[quad.V], [1.0, 1.0, 0.5])
    np.testing.assert_allclose(x[quad.W], [0.3, -0.2, -0.1])
    assert quad.quat_yaw(x[quad.Q]) == pytest.approx(np.pi / 2)  # North = project +y
    R = quad.quat_to_rotmat(x[quad.Q])
    np.testing.assert_allclose(R[:, 2], [0, 0, 1], atol=1e-12)  # thrust axis up
    assert frames.yaw_ned_from_enu(np.pi / 2) == pytest.approx(0.0)


# ------------------------------------------------------------------------ throttle
def test_throttle_curve_is_monotone_and_hits_its_calibration() -> None:
    c = ThrottleCurve(VEH.hover_thrust_N, 0.6, VEH.thrust_max_N)
    assert c.throttle(0.0) == pytest.approx(0.0)
    assert c.throttle(VEH.hover_thrust_N) == pytest.approx(0.6)
    assert c.throttle(VEH.thrust_max_N) == pytest.approx(1.0)
    T = np.linspace(0, VEH.thrust_max_N, 500)
    u = c.throttle(T)
    assert np.all(np.diff(u) > 0)
    np.testing.assert_allclose(c.thrust(u), T, atol=1e-9)
    assert c.throttle(10.0) == pytest.approx(1.0) and c.throttle(-1.0) == 0.0
    with pytest.raises(ValueError, match="non-monotone"):
        ThrottleCurve(VEH.hover_thrust_N, 0.95, VEH.thrust_max_N)
    with pytest.raises(ValueError, match="hover_throttle"):
        ThrottleCurve(VEH.hover_thrust_N, 1.2, VEH.thrust_max_N)


# ------------------------------------------------------------------------ track, checks
def test_track_file_and_stop_and_go_switcher(tmp_path) -> None:
    import yaml

    t7 = load_track("track7")
    f = tmp_path / "t.yaml"
    f.write_text(yaml.safe_dump(track_dict(t7)))
    back = load_track(f)
    np.testing.assert_allclose(back.points, t7.points)
    with pytest.raises(ValueError, match=r"unknown keys \['wp'\] \(a track has"):
        parse_track({"start": [0, 0, 1], "end": [1, 1, 1], "wp": []})
    with pytest.raises(ValueError, match=r"t.yaml: missing \['end'\] \(a track has"):
        parse_track({"start": [0, 0, 1]}, "t.yaml")
    sw = WaypointSwitcher(t7, 0.3)
    np.testing.assert_allclose(sw.targets()[0], t7.waypoints[0])
    assert not sw.update(t7.waypoints[0] + [0.0, 0.0, 0.5])
    assert sw.update(t7.waypoints[0] + [0.0, 0.0, 0.2]) and sw.index == 1
    for wp in t7.waypoints[1:]:
        sw.update(wp)
    assert sw.last_pair and np.allclose(sw.targets()[1], t7.end)
    assert not sw.update(t7.waypoints[-1])  # the last pair is kept


def test_state_checks() -> None:
    s = DeploySettings()
    x = quad.hover_state([0, 0, 1])
    assert check_state(x, s) is None
    bad = x.copy()
    bad[4] = np.nan
    assert check_state(bad, s)[0] is EndReason.BAD_STATE
    fast = x.copy()
    fast[3] = 20.0
    assert check_state(fast, s)[0] is EndReason.BAD_STATE
    spin = x.copy()
    spin[quad.W] = [0.0, 0.0, -1.01 * s.max_rate_rad_s]
    reason, message = check_state(spin, s)
    assert reason is EndReason.BAD_STATE and message.startswith("body rate ")
    skew = x.copy()
    skew[quad.Q] *= 1.2  # a broken attitude estimate
    assert check_state(skew, s) == (EndReason.BAD_STATE, "attitude quaternion norm 1.200 is not 1")
    out = x.copy()
    out[0] = 3.5
    assert check_state(out, s)[0] is EndReason.GEOFENCE
    with pytest.raises(ValueError, match="unknown deploy settings"):
        settings_from({"rate": 100})


@pytest.mark.parametrize(
    "bad, needle",
    [
        ({"rate_hz": "100"}, "rate_hz must be a finite number, got '100'"),
        ({"rate_hz": float("inf")}, "rate_hz must be a finite number, got inf"),
        ({"max_speed_m_s": -1.0}, "max_speed_m_s must be > 0"),
        ({"geofence_margin_m": -0.3}, "geofence_margin_m must be >= 0"),
        ({"hover_throttle": 1.5}, "hover_throttle must lie in (0, 1)"),
        ({"land_thrust_fraction": 1.2}, "land_thrust_fraction must lie in (0, 1)"),
        ({"geofence_max_m": [2.6, 2.75]}, "geofence_max_m must be 3 finite numbers"),
        ({"system_id": 1.5}, "system_id must be an integer"),
        ({"on_complete": "crash"}, "on_complete must be land or hold"),
    ],
)
def test_bad_deploy_settings_name_the_key(bad, needle) -> None:
    with pytest.raises(ValueError) as info:
        settings_from(bad)
    assert needle in str(info.value)


# ------------------------------------------------------------------------ end to end
def _print(name: str, summary: dict) -> None:
    keys = (
        "reason",
        "loop_rate_hz",
        "jitter_std_s",
        "jitter_p99_s",
        "overruns",
        "compute_mean_s",
        "latency_mean_s",
        "state_age_mean_s",
        "failsafe_reaction_s",
        "waypoint_error_m",
        "fly_time_s",
    )
    print(f"\n[{name}] " + json.dumps({k: summary.get(k) for k in keys}, default=str))


def test_end_to_end_udp_flight(tiny_net, tmp_path) -> None:
    out, sitl = fly(load_net(tiny_net), log_path=tmp_path / "f.parquet", max_time_s=6.0)
    s = out.summary
    _print("e2e", s)
    # every message type decoded on both sides
    for kind in (
        "HEARTBEAT",
        "LOCAL_POSITION_NED",
        "ATTITUDE_QUATERNION",
        "TIMESYNC",
        "COMMAND_ACK",
    ):
        assert s["messages_received"].get(kind, 0) > 0, kind
    for kind in ("HEARTBEAT", "SET_ATTITUDE_TARGET", "COMMAND_LONG", "TIMESYNC"):
        assert sitl.rx[kind] > 0, kind
    assert sitl.rx["SET_ATTITUDE_TARGET"] > 100
    df = pd.read_parquet(tmp_path / "f.parquet")
    assert json.loads((tmp_path / "f.summary.json").read_text())["reason"] == out.reason.name
    fly_rows = df[df["phase"] == "fly"]
    assert len(fly_rows) > 50
    p = fly_rows[["px", "py", "pz"]].to_numpy()
    d0, d_min = np.linalg.norm(p[0] - WP2), np.min(np.linalg.norm(p - WP2, axis=1))
    assert d_min < 0.5 * d0  # moved toward the goal
    assert s["waypoint_error_m"][0] < 0.5  # came near wp1
    assert 50 < s["loop_rate_hz"] < 120  # loose sanity bound only
    assert 0.02 < s["latency_mean_s"] < 0.08  # the SITL's 30 ms FIFO, seen through TIMESYNC
    # the one-flight net passes wp1 but rarely holds wp2: either it completes or a failsafe
    # the net can cause lands it; a link or engagement failsafe would be a deploy bug
    net_caused = (
        EndReason.GEOFENCE,
        EndReason.BAD_STATE,
        EndReason.MISSION_TIMEOUT,
        EndReason.CONTROLLER_ERROR,
    )
    assert out.reason is EndReason.COMPLETED or (
        out.reason in net_caused and sitl.mode == "land"
    ), out.reason


def test_noise_foreign_system_loss_and_odometry(tiny_net) -> None:
    cfg = SitlConfig(noise=True, loss_prob=0.05, odometry=True, seed=3)
    # A fence 5 m wider than the box: the tiny net's own overshoots stay inside, the
    # foreign vehicle at (100, -100, -50) m NED does not.
    out, sitl = fly(
        load_net(tiny_net),
        sitl_cfg=cfg,
        vehicle_system_id=1,
        max_time_s=6.0,
        geofence_margin_m=5.0,
    )
    _print("noise", out.summary)
    assert out.summary["messages_ignored"] > 20  # the foreign vehicle's messages
    assert out.summary["messages_received"].get("ODOMETRY", 0) > 100
    assert "LOCAL_POSITION_NED" not in out.summary["messages_received"]
    # the foreign vehicle sits far outside the fence: had it been read, the fence trips at once
    assert out.summary["fly_time_s"] > 1.0
    assert sitl.rx["SET_ATTITUDE_TARGET"] > 100


# ------------------------------------------------------------------------ failsafes
def test_link_loss_triggers_the_failsafe_within_the_timeout() -> None:
    out, sitl = fly(hover_policy, sitl_cfg=SitlConfig(mute_after_s=3.0), max_time_s=20.0)
    _print("link loss", out.summary)
    assert out.reason is EndReason.STATE_TIMEOUT and out.exit_code == 12
    s = out.summary
    assert s["failsafe_reaction_s"] <= DeploySettings().state_timeout_s + 0.1  # + a tick, loaded CI
    assert sitl.mode == "land"  # NAV_LAND got through (the uplink still works)


def test_heartbeat_loss_triggers_the_failsafe() -> None:
    timeout = DeploySettings().heartbeat_timeout_s
    mute = SitlConfig(mute_heartbeat_after_s=3.0)
    out, sitl = fly(hover_policy, sitl_cfg=mute, max_time_s=20, heartbeat_timeout_s=timeout)
    assert out.reason is EndReason.HEARTBEAT_TIMEOUT and out.exit_code == 13
    assert out.summary["failsafe_reaction_s"] <= timeout + 0.1
    assert sitl.mode == "land"


def climb_policy(x: np.ndarray) -> np.ndarray:
    """A stand-in net that climbs: zero rates, 1.3 times the hover thrust."""
    return np.tile([0.0, 0.0, 0.0, 1.3 * VEH.hover_thrust_N], (len(x), 1))


def test_geofence_and_absurd_state_failsafes(tiny_net) -> None:
    # the task lies in the paper's room; climbing at 0.3 g leaves it through the ceiling
    out, sitl = fly(climb_policy, geofence_margin_m=0.0, max_time_s=5.0)
    assert out.reason is EndReason.GEOFENCE and out.exit_code == 14, out.message
    assert "outside fence" in out.message and sitl.mode == "land"
    z_top = out.log["pz"].max()  # the last tick logged inside, a tick's climb below the ceiling
    assert PAPER_FENCE_MAX_M[2] - 0.1 < z_top <= PAPER_FENCE_MAX_M[2], z_top
    out, sitl = fly(load_net(tiny_net), max_speed_m_s=0.5, max_time_s=5.0)
    assert out.reason is EndReason.BAD_STATE and "speed" in out.message
    assert sitl.mode == "land"


def test_px4_refuses_offboard_without_the_prestream() -> None:
    """PX4 enters OFFBOARD only after about a second of setpoints; with none streamed
    first (``prestream_s: 0``) and a short ``engage_timeout_s`` the run never engages,
    ends in ENGAGE_FAILED (exit 17) and leaves the vehicle in LAND."""
    out, sitl = fly(hover_policy, prestream_s=0.0, engage_timeout_s=0.5, max_time_s=10)
    assert out.reason is EndReason.ENGAGE_FAILED and out.exit_code == 17, out.message
    assert any(e.endswith("rejected") for _, e in sitl.events) and sitl.mode == "land"
    assert not (out.log["phase"] == "fly").any()


def test_controller_exception_and_ctrl_c_land() -> None:
    def failing(exc: BaseException, after: int):
        calls = [0]

        def policy(x: np.ndarray) -> np.ndarray:
            calls[0] += 1
            if calls[0] > after:
                raise exc
            return hover_policy(x)

        return policy

    out, sitl = fly(failing(RuntimeError("boom"), 250), max_time_s=20)
    assert out.reason is EndReason.CONTROLLER_ERROR and "boom" in out.message
    assert out.exit_code == 16 and sitl.mode == "land"

    calls = [0]

    def breaks(x: np.ndarray) -> np.ndarray:  # a net whose output turns NaN in flight
        calls[0] += 1
        return np.full((len(x), 4), np.nan) if calls[0] > 250 else hover_policy(x)

    out, sitl = fly(breaks, max_time_s=20)
    assert out.reason is EndReason.CONTROLLER_ERROR and "safe command" in out.message
    assert out.exit_code == 16 and sitl.mode == "land"
    flown = out.log[out.log["phase"] == "fly"]
    assert len(flown) >= 250 and np.isfinite(flown[list(CMD_COLS)].to_numpy()).all()
    out, sitl = fly(failing(KeyboardInterrupt(), 250), max_time_s=20)
    assert out.reason is EndReason.INTERRUPTED and out.exit_code == 130
    assert sitl.mode == "land" and sitl.armed  # landing, not dropped (motors still on)
    assert out.summary["messages_sent"]["SET_ATTITUDE_TARGET"] > 250  # safe setpoints streamed


def test_a_track_outside_the_fence_is_refused_before_connecting(tmp_path, capsys) -> None:
    from paperlib.deploy.cli import main

    far = Track(START, np.array([[50.0, 0.0, 1.0]]), WP2)  # a typo: 50 m for 5.0 m
    with pytest.raises(ValueError, match=r"waypoint 1 \[50.0, 0.0, 1.0\] lies outside"):
        Deployment(DeploySettings(), hover_policy, VEH, far)
    low = Track(START, WP1[None], np.array([1.5, -0.5, -0.2]))  # below the floor
    with pytest.raises(ValueError, match=r"track end .* outside the geofence box"):
        Deployment(DeploySettings(), hover_policy, VEH, low)
    track = tmp_path / "far.yaml"
    track.write_text(json.dumps(track_dict(far)))
    code = main(["--model", str(tmp_path / "none"), "--track", str(track), "--sitl"])
    out = capsys.readouterr().out
    assert code == 2 and "waypoint 1" in out and "geofence" in out, out
    # a good track before the net is trained (no make repro yet): one line, exit 2
    code = main(["--model", str(tmp_path / "none"), "--track", "single", "--sitl"])
    out = capsys.readouterr().out
    assert code == 2 and out.startswith("error: no checkpoint at ") and "dvc repro" in out, out


def test_python_m_paperlib_deploy_exits_with_the_cli_code(tmp_path) -> None:
    run = subprocess.run(
        [sys.executable, "-m", "paperlib.deploy", "--track", str(tmp_path / "no.yaml")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 2 and run.stdout.startswith("error: "), run.stdout + run.stderr
    assert "no.yaml" in run.stdout


def test_the_simulated_vehicle_refuses_bad_settings(capsys) -> None:
    from paperlib.deploy.sitl import main

    with pytest.raises(ValueError, match=r"invalid state_rate_hz=0.0, loss_prob=1.5"):
        SitlConfig(state_rate_hz=0.0, loss_prob=1.5)  # was a ZeroDivisionError, and all lost
    params = ["--params", str(ROOT / "params.yaml"), "--duration", "0.1"]
    assert main(["--url", "/dev/no-such-port:57600", *params]) == 2
    assert "serial device '/dev/no-such-port' does not exist" in capsys.readouterr().out
    assert main(["--latency", "-0.01", *params]) == 2
    assert "latency_s=-0.01" in capsys.readouterr().out


def test_no_vehicle_and_start_too_far() -> None:
    s = settings_from(url=f"udpin:127.0.0.1:{free_port()}", connect_timeout_s=0.5)
    out = Deployment(s, hover_policy, VEH, TASK).run()
    assert out.reason is EndReason.NO_VEHICLE and out.exit_code == 10
    out, sitl = fly(hover_policy, start=(0.5, 0.0, 1.0))
    assert out.reason is EndReason.PREFLIGHT and sitl.rx["COMMAND_LONG"] == 0


def test_dry_run_sends_no_command() -> None:
    out, sitl = fly(hover_policy, dry_run=True, max_time_s=1.0)
    assert out.reason is EndReason.DRY_RUN_DONE and out.exit_code == 0
    assert sitl.rx["SET_ATTITUDE_TARGET"] == 0 and sitl.rx["COMMAND_LONG"] == 0
    assert sitl.rx["HEARTBEAT"] > 0 and out.summary["n_ticks"] > 50
    assert not out.log["sent"].any() and out.log["throttle"].notna().sum() > 50


def test_faster_simulated_clock() -> None:
    # The failsafes get 2 simulated s (1 s of wall clock): under a doubled clock the vehicle's
    # setpoint loss (0.5 s) and the script's stale state (0.2 s) are 0.25 s and 0.1 s of wall
    # clock, which one stall of a loaded CI machine exceeds (seen: LOST_CONTROL after 14 of
    # 65 ticks ran late). The failsafes have their own tests; this one is about the clock.
    cfg = SitlConfig(time_scale=2.0, offboard_loss_s=2.0)
    out, sitl = fly(hover_policy, sitl_cfg=cfg, time_scale=2.0, max_time_s=1.0, state_timeout_s=2.0)
    s = out.summary
    assert out.reason is EndReason.MISSION_TIMEOUT, (out.reason, out.message, s)
    assert sitl.mode == "land"
    assert s["loop_rate_hz"] < 120  # per simulated second: never ahead of the schedule
    if s["behind_schedule"] is None:  # kept it (a loaded machine may not keep 200 Hz wall)
        assert s["loop_rate_hz"] > 60  # 100 Hz of wall clock would be 50 per simulated second
    assert s["run_time_s"] > 2.0  # simulated seconds (about half as many wall seconds)


def test_ardupilot_profile() -> None:
    out, sitl = fly(
        hover_policy,
        autopilot="ardupilot",
        max_time_s=0.5,
        sitl_cfg=SitlConfig(autopilot="ardupilot"),
    )
    assert out.reason is EndReason.MISSION_TIMEOUT  # engaged, hovered 0.5 s, then landed
    assert any("mode control" in e for _, e in sitl.events) and sitl.mode == "land"
    out, sitl = fly(
        hover_policy,
        autopilot="ardupilot",
        sitl_cfg=SitlConfig(autopilot="ardupilot", guid_options=0),
    )
    assert out.reason is EndReason.PREFLIGHT and "GUID_OPTIONS" in out.message


def test_serial_link_over_a_pseudo_terminal() -> None:
    vehicle_side, device = pty_pair()
    s = settings_from({**FAST, "url": f"{device}:921600", "max_time_s": 1.0})
    with sitl_running(SitlConfig(start=tuple(START)), conn=vehicle_side) as sitl:
        out = Deployment(s, hover_policy, VEH, TASK, delay_s=0.03).run()
    assert out.summary["messages_received"]["HEARTBEAT"] > 0
    assert out.summary["messages_received"]["ATTITUDE_QUATERNION"] > 100
    assert sitl.rx["SET_ATTITUDE_TARGET"] > 100  # the command stream
    assert any("mode control" in e for _, e in sitl.events)  # handshake: offboard + armed
    assert out.reason is EndReason.MISSION_TIMEOUT and sitl.mode == "land"


def test_cli_dry_run(tiny_net, tmp_path, capsys) -> None:
    import yaml

    from paperlib.deploy.cli import main

    port = free_port()
    cfg = SitlConfig(url=f"udpout:127.0.0.1:{port}", start=tuple(START))
    settings = tmp_path / "deploy.yaml"
    settings.write_text("failsafe_stream_s: 0.2\nconnect_timeout_s: 3.0\n")
    track = tmp_path / "track.yaml"
    track.write_text(json.dumps(track_dict(TASK)))  # JSON is YAML
    params = tmp_path / "params.yaml"  # the parameters this module loaded, frozen
    params.write_text(yaml.safe_dump(P.model_dump(mode="json")))
    with sitl_running(cfg):
        code = main(
            [
                "--model",
                str(tiny_net),
                "--track",
                str(track),
                "--params",
                str(params),
                "--settings",
                str(settings),
                "--url",
                f"udpin:127.0.0.1:{port}",
                "--dry-run",
                "--max-time",
                "0.5",
                "--log",
                str(tmp_path / "d.parquet"),
            ]
        )
    assert code == 0 and (tmp_path / "d.parquet").is_file(), capsys.readouterr().out


def test_cli_flies_the_simulated_vehicle_in_lockstep(tiny_net, tmp_path, capsys) -> None:
    """``--sitl``: the same flight as the library's lockstep flight, log and exit code."""
    import yaml

    from paperlib.deploy.cli import main

    track, params = tmp_path / "track.yaml", tmp_path / "params.yaml"
    track.write_text(json.dumps(track_dict(TASK)))
    params.write_text(yaml.safe_dump(P.model_dump(mode="json")))
    (tmp_path / "deploy.yaml").write_text(yaml.safe_dump(FAST))
    args = ["--model", str(tiny_net), "--track", str(track), "--params", str(params)]
    args += ["--settings", str(tmp_path / "deploy.yaml"), "--max-time", "4", "--sitl"]
    code = main([*args, "--log", str(tmp_path / "s.parquet")])
    printed = capsys.readouterr().out
    summary = json.loads((tmp_path / "s.summary.json").read_text())
    assert code == summary["exit_code"] and "mode control" in printed, printed
    out, _ = fly(load_net(tiny_net), lockstep=True, params=P, max_time_s=4.0)
    assert out.exit_code == code
    np.testing.assert_allclose(summary["waypoint_error_m"], out.summary["waypoint_error_m"])


NEEDS_NET = pytest.mark.skipif(
    not (ROOT / "models" / "wncnet.ckpt").is_file(),
    reason="needs the trained net models/wncnet.ckpt (dvc repro dagger)",
)


@NEEDS_NET
def test_two_waypoint_flight_with_the_trained_net() -> None:
    """Over MAVLink the trained net (with the terminal hold) flies as it does in paperlib.sim."""
    from paperlib.evaluation.metrics import fly_two_waypoint

    policy = load_net(ROOT / "models")
    # Flown on after the arrival for as long as the deploy script holds the end point.
    res, ref, _ = fly_two_waypoint(
        policy,
        START[None],
        WP1[None],
        WP2[None],
        VEH,
        P.sim,
        10.0,
        settle_s=10.0,
        hold=P.hold,
        tracking=P.tracking,
    )
    if not np.isfinite(ref.tf_s[0]):
        pytest.skip(
            f"the trained net does not fly this task in paperlib.sim either (wp1 error "
            f"{ref.wp1_err_m[0]:.2f} m, never arrives): a net issue, not a deploy one"
        )
    after = res.t >= ref.tf_s[0]
    drift = np.linalg.norm(res.x[0, after, :3] - WP2, axis=-1).max()
    if drift > 0.5:
        pytest.skip(
            f"the trained net does not hold the hover at wp2 in paperlib.sim either (it "
            f"drifts {drift:.2f} m away after arriving): a net issue, not a deploy one"
        )
    out, _ = fly(policy, max_time_s=10.0, params=P, **WALL_CLOCK)
    _print("trained e2e", out.summary)
    assert out.reason is EndReason.COMPLETED, out.message
    assert abs(out.summary["waypoint_error_m"][0] - ref.wp1_err_m[0]) < 0.15


def test_transition_strategy_over_mavlink_flies_as_in_the_simulator() -> None:
    """``strategy: transition`` + the terminal hold over MAVLink give the simulator's flight
    (the stand-in net of test_transition, with a thrust-input term: a 4-waypoint track
    through 6 m, no hover); in lockstep to 1e-6 m."""
    from paperlib.evaluation.multi_waypoint import fly_transition
    from paperlib.planning import Task
    from test_transition import standin_policy

    start = np.array([0.0, 0.0, 1.0])
    wps = np.array([[1.5, 0, 1.0], [3.0, 0.5, 1.2], [4.5, 0.5, 1.0], [6.0, 0.0, 1.0]])

    def policy(x: np.ndarray) -> np.ndarray:  # reads its thrust input, as the net does
        cmd = standin_policy(x)
        cmd[:, 0] -= 0.2 * (x[:, -1] - VEH.hover_thrust_N)
        return cmd

    P_hold = P.model_copy(update={"hold": P.hold.model_copy(update={"enabled": True})})
    ref, tc = fly_transition(policy, Task(start, wps), P_hold, P.sim, 10.0)
    assert np.isfinite(ref.tf_s) and len(tc.records) == 1
    fence = {"geofence_min_m": (-1.0, -2.0, 0.0), "geofence_max_m": (7.0, 2.0, 2.0)}
    track = Track(start, wps[:-1], wps[-1])
    # wall clock: the 0.3 m at every waypoint (its timing, and so the path, moves
    # with the machine's load: 0.27 m against the simulator's 0.17 m once under full load);
    # lockstep: the simulator's flight
    for lockstep, atol in ((False, None), (True, 1e-6)):
        errs = check_transition_flight(policy, track, ref.errors_m, lockstep, atol, P_hold, **fence)
        assert errs.max() < 0.3


def check_transition_flight(
    policy, track, ref_errors, lockstep, atol, params, **settings
) -> np.ndarray:
    """``strategy: transition`` over MAVLink (pipeline ``params``) completes with the
    simulator's waypoint errors to ``atol`` (None: completes); returns its errors, the end
    point's last."""
    out, _ = fly(
        policy,
        track=track,
        max_time_s=30.0,
        params=params,
        strategy="transition",
        lockstep=lockstep,
        **(settings if lockstep else {**settings, **WALL_CLOCK}),
    )
    _print(f"transition lockstep={lockstep}", out.summary)
    assert out.reason is EndReason.COMPLETED, out.message
    errs = np.array(out.summary["waypoint_error_m"])
    if atol is not None:
        np.testing.assert_allclose(errs[:-1], ref_errors, atol=atol)
    return errs


def test_lockstep_clock_runs_one_thread_at_a_time_in_time_then_rank_order() -> None:
    clock = LockstepClock(2)
    seen: list[tuple[str, float]] = []

    def worker(name: str, rank: int, wakes: list[float]) -> None:
        with clock.participant(rank):
            for t in wakes:
                clock.sleep_until(t)
                seen.append((name, clock.now()))

    b = threading.Thread(target=worker, args=("b", 1, [0.0, 0.02, 0.03, 0.05]))
    b.start()  # b waits for a: nobody runs before both have entered
    worker("a", 0, [0.01, 0.02, 0.04])
    b.join(5)
    assert seen == [
        ("b", 0.0),
        ("a", 0.01),
        ("a", 0.02),  # same time as b's wake-up: rank 0 first
        ("b", 0.02),
        ("b", 0.03),
        ("a", 0.04),
        ("b", 0.05),  # a has left: b runs on alone
    ]
    with pytest.raises(RuntimeError, match="participant"):
        clock.sleep_until(1.0)


def test_a_controller_slower_than_the_period_is_reported_behind_schedule(caplog) -> None:
    def slow_policy(x: np.ndarray) -> np.ndarray:  # 25 ms: every tick starts late
        time.sleep(0.025)
        return hover_policy(x)

    with caplog.at_level("WARNING", logger="paperlib.deploy.runner"):
        out, sitl = fly(slow_policy, max_time_s=1.0)
    s = out.summary
    assert out.reason is EndReason.MISSION_TIMEOUT and sitl.mode == "land"
    assert s["overruns"] > 0.8 * s["n_ticks"] and s["loop_rate_hz"] < 45
    assert s["behind_schedule"].startswith("the loop fell behind its 100 Hz schedule")
    assert s["behind_schedule"] in caplog.text


def test_a_stalled_companion_is_landed_by_the_autopilot() -> None:
    """The deploy loop stalls for 1 s in flight (a hung USB link, a swap storm): PX4 gets
    no setpoint for ``offboard_loss_s`` (COM_OF_LOSS_T) and lands on its own; back, the
    script sees the vehicle out of its mode and ends in LOST_CONTROL (exit 19)."""
    calls = [0]

    def stalls(x: np.ndarray) -> np.ndarray:
        calls[0] += 1
        if calls[0] == 100:
            time.sleep(1.0)
        return hover_policy(x)

    out, sitl = fly(stalls, max_time_s=10)
    assert out.reason is EndReason.LOST_CONTROL and out.exit_code == 19, out.message
    assert any("setpoint stream lost" in e for _, e in sitl.events) and sitl.mode == "land"


def test_lockstep_flights_are_repeatable() -> None:
    """Two lockstep flights give the same flight log, bit for bit (wall-clock compute aside)."""
    logs = []
    for _ in range(2):
        out, sitl = fly(hover_policy, lockstep=True, max_time_s=1.0)
        assert out.reason is EndReason.MISSION_TIMEOUT and sitl.mode == "land"
        assert out.summary["jitter_std_s"] < 1e-9  # simulated time: no tick is late
        assert out.summary["behind_schedule"] is None
        logs.append(out.log.drop(columns=["compute_s"]))
    pd.testing.assert_frame_equal(*logs)


@NEEDS_NET
def test_track7_with_the_trained_net() -> None:
    """Issue 8's flight: the trained net + MINCO transitions through paper Table II's
    track over MAVLink (lockstep, UDP loopback) is the flight of paperlib.sim, and passes
    every waypoint within 0.3 m where that flight does. The fence is the paper's room
    grown to hold the simulated flight with 0.3 m to spare: the first transition
    overshoots waypoint 2 (x = 2.5 m) past the room's wall at x = 2.6 m (README, Status:
    issues 6 and 8)."""
    from paperlib.deploy.settings import PAPER_FENCE_MIN_M
    from paperlib.evaluation.multi_waypoint import fly_transition
    from paperlib.evaluation.tracks import track7_task

    policy = load_net(ROOT / "models")
    ref, _ = fly_transition(policy, track7_task(), P, P.sim.with_delay(0.03), 20.0)
    assert np.isfinite(ref.tf_s)
    fence = {
        "geofence_min_m": tuple(np.minimum(PAPER_FENCE_MIN_M, ref.x[:, :3].min(0) - 0.3)),
        "geofence_max_m": tuple(np.maximum(PAPER_FENCE_MAX_M, ref.x[:, :3].max(0) + 0.3)),
        "geofence_margin_m": 0.0,
    }
    errs = check_transition_flight(
        policy, load_track("track7"), ref.errors_m, True, 1e-3, P, **fence
    )
    if ref.emax_m > 0.3:
        pytest.skip(
            f"the MAVLink flight is the simulator's, but the trained net misses a waypoint "
            f"by {ref.emax_m:.2f} m in paperlib.sim too: a net issue (issue 6), not a "
            "deploy one"
        )
    assert errs.max() < 0.3


def test_strategy_setting_is_checked() -> None:
    with pytest.raises(ValueError, match="strategy"):
        settings_from(strategy="zigzag")
    s = settings_from(strategy="transition")
    with pytest.raises(ValueError, match="needs the pipeline parameters"):
        Deployment(s, hover_policy, VEH, TASK)  # no params.yaml: no transition settings


def test_a_missed_pass_is_recovered_over_mavlink_as_in_the_simulator() -> None:
    """A one-waypoint track with ``hold.recover``: the deploy loop flies the simulator's
    recovery of a missed pass (the stand-in net of test_recovery that misses wp1 by 0.5 m),
    in lockstep."""
    from paperlib.evaluation.metrics import fly_two_waypoint
    from test_recovery import HOLD, MISS_M, missing
    from test_recovery import START as S
    from test_recovery import WP1 as W1
    from test_recovery import WP2 as W2

    start = S + np.array([0.0, MISS_M, 0.0])
    P_rec = P.model_copy(update={"hold": HOLD})
    _, ref, _ = fly_two_waypoint(
        missing, start, W1, W2, VEH, P.sim, 6.0, P.hold.check_s, hold=HOLD, tracking=P.tracking
    )
    fence = {"geofence_min_m": (-1.0, -2.0, 0.0), "geofence_max_m": (6.0, 2.0, 2.0)}
    off = P.model_copy(update={"hold": HOLD.model_copy(update={"recover": False})})
    errs = {}
    for name, params in (("recover", P_rec), ("off", off)):
        track = Track(start, W1[None], W2)
        out, _ = fly(missing, track=track, lockstep=True, params=params, max_time_s=6.0, **fence)
        _print(f"missed pass over MAVLink, {name}", out.summary)
        assert out.reason is EndReason.COMPLETED, out.message
        errs[name] = out.summary["waypoint_error_m"][0]
    assert abs(errs["recover"] - ref.wp1_err_m[0]) < 1e-6  # the simulator's recovery
    assert errs["off"] > P.train.pass_radius_m + 0.1  # missed without it

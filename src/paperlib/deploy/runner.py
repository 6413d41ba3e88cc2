"""The deploy loop: fly a trained WN&CNet on a MAVLink vehicle at a fixed rate.

Sequence (PX4): wait for the vehicle HEARTBEAT (ours goes out at 1 Hz from then on);
wait for a complete state and check it is near the track start; stream hover
setpoints (zero rates, hover thrust) for ``prestream_s`` and until engaged; request
OFFBOARD, then arm, repeating until the heartbeat says armed in OFFBOARD; fly (the
controller's first call is the first tick in control, with the hover thrust as its
thrust input, as in :mod:`paperlib.sim`): each tick switch targets, run the controller on
``[state, thrust commanded delay_s ago]``, send SET_ATTITUDE_TARGET (body rates FRD,
normalised thrust, type_mask 128 = attitude ignored). ArduPilot: the same without the
pre-stream, GUIDED_NOGPS, and GUID_OPTIONS bit 3 checked first.

Every tick checks the failsafes of :mod:`paperlib.deploy.failsafe`. On a failsafe, on
Ctrl-C and at the end, the vehicle is told to land (MAV_CMD_NAV_LAND / LAND mode) and a
level-attitude setpoint at ``land_thrust_fraction`` of hover thrust streams for
``failsafe_stream_s`` in case the mode change is refused; then the log is written and
the run returns its :class:`~paperlib.deploy.failsafe.EndReason` (exit code).
"""

from __future__ import annotations

import logging
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from paperlib import quad
from paperlib.config import Params, SimParams
from paperlib.control.hold import NetOvershoot, TerminalHold
from paperlib.control.recovery import PassRecovery
from paperlib.control.transition import TransitionController
from paperlib.control.wncnet import Policy, WNCNetController
from paperlib.deploy import frames
from paperlib.deploy.autopilot import PROFILES
from paperlib.deploy.failsafe import EndReason, check_state, check_track
from paperlib.deploy.flightlog import (
    CMD_COLS,
    STATE_COLS,
    FlightLog,
    behind_schedule,
    loop_timing,
    waypoint_errors,
    write_log,
)
from paperlib.deploy.link import (
    Clock,
    LockstepClock,
    drain,
    is_autopilot_heartbeat,
    mavlink,
    open_link,
)
from paperlib.deploy.settings import DeploySettings
from paperlib.deploy.state import StateAssembler, StateSample
from paperlib.deploy.throttle import ThrottleCurve
from paperlib.deploy.track import Track, WaypointSwitcher

log = logging.getLogger(__name__)

TYPE_MASK_RATES = 128  #: SET_ATTITUDE_TARGET: ignore attitude (fly body rates + thrust)
TYPE_MASK_ATTITUDE = 7  #: SET_ATTITUDE_TARGET: ignore the three body rates (fly attitude)


@dataclass
class FlightOutcome:
    """Result of :meth:`Deployment.run`."""

    reason: EndReason
    message: str
    log: pd.DataFrame
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def exit_code(self) -> int:
        return self.reason.exit_code


class _Stop(Exception):  # noqa: N818  (control flow, not an error)
    """Ends the loop with a reason."""

    def __init__(self, reason: EndReason, message: str) -> None:
        super().__init__(message)
        self.reason, self.message = reason, message


class Deployment:
    """One flight of ``track`` with ``policy`` (see the module docstring).

    Parameters
    ----------
    settings : link, autopilot, rate, failsafe limits, dry run.
    policy : net runtime, raw inputs (B, 13) -> raw outputs (B, 4) [omega, T].
    vehicle : physical limits (thrust range, hover thrust for the throttle curve).
    track : start, waypoints, end (m, world ENU); a point outside the geofence box raises
        ``ValueError`` before anything is sent (:func:`~paperlib.deploy.failsafe.check_track`).
    delay_s : observation delay the net was trained for (checkpoint ``meta``), s.
    conn : an open pymavlink connection to use instead of ``settings.url``.
    log_path : Parquet flight log to write (and ``.summary.json`` beside it), or None.
    params : the pipeline's ``params.yaml``: with ``hold.enabled`` the final hover is
        handed to :class:`~paperlib.control.hold.TerminalHold` (and, on a one-waypoint
        track with ``hold.recover``, a missed pass of the waypoint to
        :class:`~paperlib.control.recovery.PassRecovery`), and the ``transition``
        strategy flies :class:`~paperlib.control.transition.TransitionController` (both
        with the ``tracking`` gains, their predictor set to the deploy delay). None: the
        net alone, stop-and-go.
    clock : the loop's clock; default the wall clock scaled by ``settings.time_scale``
        (a :class:`~paperlib.deploy.link.LockstepClock` flies a simulated vehicle in
        lockstep, :func:`~paperlib.deploy.sitl.run_lockstep`).
    """

    def __init__(
        self,
        settings: DeploySettings,
        policy: Policy,
        vehicle: quad.Vehicle,
        track: Track,
        delay_s: float = 0.0,
        conn: Any = None,
        log_path: str | Path | None = None,
        params: Params | None = None,
        clock: Clock | LockstepClock | None = None,
    ) -> None:
        check_track(track, settings)
        self.s, self.veh, self.track = settings, vehicle, track
        self.profile = PROFILES[settings.autopilot]
        t_max = settings.max_thrust_N if settings.max_thrust_N > 0 else vehicle.thrust_max_N
        self.curve = ThrottleCurve(vehicle.hover_thrust_N, settings.hover_throttle, t_max)
        self.switcher = WaypointSwitcher(track, settings.switch_radius_m)
        self.delay = settings.delay_s if settings.delay_s >= 0 else delay_s
        self.transition: TransitionController | None = None  # strategy "transition"
        self.hold: TerminalHold | None = None  # hold.enabled in params
        self.ctrl, self.net = self._controller(policy, params)
        self.clock = clock if clock is not None else Clock(settings.time_scale)
        self.conn, self._own_conn = conn, conn is None
        self.log_path = log_path
        self.flog = FlightLog()
        self.states = StateAssembler()
        self.target: tuple[int, int] = (0, 0)
        self.hb = None
        self.last_hb = -np.inf
        self.rx: Counter[str] = Counter()
        self.tx: Counter[str] = Counter()
        self.ignored = 0
        self.requested_control = False
        self.accepted: set[int] = set()  # commands acknowledged as accepted since the request
        self.offset_s: float | None = None  # vehicle clock - local clock (TIMESYNC)
        self._best_rtt = np.inf
        self._ts_sent: dict[int, float] = {}
        self._next_hb = 0.0
        self._next_ts = 0.0
        self._cmd_hist: deque[tuple[float, float]] = deque(maxlen=1000)
        self.last_state: StateSample | None = None
        self.params: dict[str, float] = {}
        self.trigger_s = float("nan")

    def _controller(self, policy: Policy, P: Params | None) -> tuple[Any, WNCNetController]:
        """The flight controller and the net inside it (whose targets stop-and-go sets)."""
        s, veh, track = self.s, self.veh, self.track
        if P is None:
            if s.strategy != "stop_and_go":
                raise ValueError(f"strategy {s.strategy!r} needs the pipeline parameters")
            net = WNCNetController(policy, veh, *self.switcher.targets())
            return net, net
        tracking = P.tracking.model_copy(update={"delay_s": self.delay})

        def sim_params() -> SimParams:  # the loop as the simulator (transition, prediction)
            return SimParams.model_validate(
                {**P.sim.model_dump(), "delay_s": self.delay, "control_period_s": s.period_s}
            )

        if s.strategy == "transition":
            sp = sim_params()
            ctrl: Any = TransitionController(
                policy, veh, track.points, sp, P.transition, P.minco, tracking, start=track.start
            )
            self.transition, net = ctrl, ctrl.net
        else:
            ctrl = net = WNCNetController(policy, veh, *self.switcher.targets())
            one_pair = len(track.points) == 2 and net.pass_test is not None
            if P.hold.enabled and P.hold.recover and one_pair:
                # one pair, never switched: the two-waypoint flight of the stages
                ctrl = PassRecovery(net, veh, P.hold, tracking, s.period_s)
        if P.hold.enabled:
            over = None
            if P.hold.handover == "overshoot":
                over = NetOvershoot(policy, veh, sim_params(), P.hold.predict_s)
            ctrl = self.hold = TerminalHold.for_track(
                ctrl, veh, track.start, track.points, P.hold, tracking, s.period_s, over
            )
        return ctrl, net

    # ---------------------------------------------------------------- link plumbing
    def _send(self, kind: str, fn, *args) -> None:
        fn(*args)
        self.tx[kind] += 1

    def _pump(self, now: float | None = None) -> None:
        """Drain the link (arrivals stamped ``now``); keep only the target vehicle's messages."""
        now = self.clock.now() if now is None else now
        for msg in drain(self.conn):
            if msg.get_srcSystem() != self.target[0]:
                self.ignored += 1
                continue
            kind = msg.get_type()
            self.rx[kind] += 1
            if kind == "HEARTBEAT" and is_autopilot_heartbeat(msg):
                self.hb, self.last_hb = msg, now
            elif self.states.feed(msg, now):
                pass
            elif kind == "TIMESYNC" and msg.tc1 != 0 and msg.ts1 in self._ts_sent:
                sent = self._ts_sent.pop(msg.ts1)
                rtt = now - sent
                if rtt <= self._best_rtt * 1.5 or self.offset_s is None:
                    self._best_rtt = min(rtt, self._best_rtt)
                    self.offset_s = msg.tc1 * 1e-9 - 0.5 * (sent + now)
            elif kind == "PARAM_VALUE":
                self.params[msg.param_id] = float(msg.param_value)
            elif kind == "COMMAND_ACK":
                log.info("COMMAND_ACK command=%d result=%d", msg.command, msg.result)
                if msg.result == mavlink.MAV_RESULT_ACCEPTED:
                    self.accepted.add(msg.command)

    def _housekeeping(self, now: float) -> None:
        if now >= self._next_hb:
            self._send(
                "HEARTBEAT",
                self.conn.mav.heartbeat_send,
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                mavlink.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink.MAV_STATE_ACTIVE,
            )
            self._next_hb = now + 1.0
        if now >= self._next_ts:
            ts1 = int(now * 1e9)
            self._ts_sent = {k: v for k, v in self._ts_sent.items() if now - v < 5.0}
            self._ts_sent[ts1] = now
            self._send("TIMESYNC", self.conn.mav.timesync_send, 0, ts1)
            self._next_ts = now + 1.0

    def _wait_vehicle(self) -> None:
        t_end = self.clock.now() + self.s.connect_timeout_s
        want = self.s.vehicle_system_id
        while self.clock.now() < t_end:
            now = self.clock.now()
            if now >= self._next_hb:  # our heartbeat (udpin learns the peer only later)
                self.conn.mav.heartbeat_send(
                    mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                    mavlink.MAV_AUTOPILOT_INVALID,
                    0,
                    0,
                    mavlink.MAV_STATE_ACTIVE,
                )
                self._next_hb = now + 1.0
            for msg in drain(self.conn):
                if is_autopilot_heartbeat(msg) and want in (0, msg.get_srcSystem()):
                    self.target = (msg.get_srcSystem(), msg.get_srcComponent())
                    self.hb, self.last_hb = msg, now
                    log.info("vehicle %s, autopilot %d", self.target, msg.autopilot)
                    self._next_hb = 0.0
                    return
                self.ignored += 1
            self.clock.sleep_until(now + 0.005)
        raise _Stop(EndReason.NO_VEHICLE, f"no heartbeat within {self.s.connect_timeout_s} s")

    def _check_params(self) -> None:
        """ArduPilot: GUID_OPTIONS must have bit 3 set (thrust, not climb rate)."""
        for name, bits in self.profile.required_params:
            self.conn.mav.param_request_read_send(*self.target, name.encode(), -1)
            t_end = self.clock.now() + 3.0
            while name not in self.params and self.clock.now() < t_end:
                self._pump()
                self.clock.sleep_until(self.clock.now() + 0.01)
            value = self.params.get(name)
            if value is None or (int(value) & bits) != bits:
                raise _Stop(
                    EndReason.PREFLIGHT,
                    f"{name} = {value}: bit mask {bits} must be set (ArduPilot reads "
                    "SET_ATTITUDE_TARGET thrust as a climb rate otherwise)",
                )

    # ---------------------------------------------------------------- commands
    def _obs_thrust(self, now: float) -> float:
        """Commanded thrust in force just before ``delay`` seconds ago (hover thrust before
        any): a command sent at exactly that instant is not yet counted, as the thrust
        ``T(t - d)`` of :mod:`paperlib.sim` is the one of the step that ends there."""
        t_obs, thrust = now - self.delay - 1e-6, self.veh.hover_thrust_N
        for t, T in self._cmd_hist:
            if t >= t_obs:
                break
            thrust = T
        return thrust

    def _setpoint(self, cmd: np.ndarray) -> float:
        throttle = float(self.curve.throttle(cmd[0]))
        w = frames.rates_flu_to_frd(cmd[1:])
        self._send(
            "SET_ATTITUDE_TARGET",
            self.conn.mav.set_attitude_target_send,
            self._boot_ms(),
            *self.target,
            TYPE_MASK_RATES,
            [1.0, 0.0, 0.0, 0.0],
            float(w[0]),
            float(w[1]),
            float(w[2]),
            throttle,
        )
        return throttle

    def _level_setpoint(self, thrust_fraction: float) -> None:
        yaw = 0.0
        if self.last_state is not None:
            yaw = float(quad.quat_yaw(self.last_state.x[quad.Q]))
        psi = frames.yaw_ned_from_enu(yaw)
        q = [float(np.cos(psi / 2)), 0.0, 0.0, float(np.sin(psi / 2))]
        throttle = float(self.curve.throttle(thrust_fraction * self.veh.hover_thrust_N))
        self._send(
            "SET_ATTITUDE_TARGET",
            self.conn.mav.set_attitude_target_send,
            self._boot_ms(),
            *self.target,
            TYPE_MASK_ATTITUDE,
            q,
            0.0,
            0.0,
            0.0,
            throttle,
        )

    def _boot_ms(self) -> int:
        return int(self.clock.now() * 1000) & 0xFFFFFFFF

    def _request_control(self) -> None:
        self.requested_control = True
        self.accepted.clear()
        self._send(
            "COMMAND_LONG", self.profile.set_mode, self.conn, self.target, self.profile.engage_mode
        )
        self._send("COMMAND_LONG", self.profile.arm, self.conn, self.target)

    def _stop(self, reason: EndReason) -> None:
        """Hand the vehicle back: land (failsafe, Ctrl-C, on_complete=land) or hold."""
        if self.s.dry_run or not self.requested_control:
            return
        hold = reason is EndReason.COMPLETED and self.s.on_complete == "hold"
        for _ in range(2):
            if hold:
                self._send(
                    "COMMAND_LONG",
                    self.profile.set_mode,
                    self.conn,
                    self.target,
                    self.profile.hold_mode,
                )
            else:
                self._send("COMMAND_LONG", self.profile.land, self.conn, self.target)
        frac = 1.0 if hold else self.s.land_thrust_fraction
        t_end = self.clock.now() + self.s.failsafe_stream_s
        try:
            while self.clock.now() < t_end:
                now = self.clock.now()
                self._pump()
                self._housekeeping(now)
                self._level_setpoint(frac)
                self.clock.sleep_until(now + self.s.period_s)
        except KeyboardInterrupt:  # a second Ctrl-C: the land command is already out
            log.warning("interrupted while streaming the safe setpoint")

    # ---------------------------------------------------------------- the loop
    def _pair(self) -> int:
        """Index k of the current target pair (points[k], points[k + 1]): the last once
        the terminal hold has the vehicle, else the switcher's (stop-and-go) or the
        transition controller's (which also moves on past a waypoint missed by more than
        the switch radius)."""
        if self.hold is not None and self.hold.held.any():
            return max(len(self.track.points) - 2, 0)
        if self.transition is None:
            return self.switcher.index
        return self.transition.pair

    def _control(self, t: float, st: StateSample, now: float) -> tuple[np.ndarray, float]:
        """The controller's command for state ``st`` at flight time ``t`` (and its wall
        compute time, s); its first call is the first tick in control, so the controller
        and the thrust history start where the simulator's flights start."""
        obs = np.concatenate([st.x, [self._obs_thrust(now)]])[None]
        c0 = time.perf_counter()
        try:
            cmd = self.ctrl(t, obs)[0]
        except Exception as exc:
            raise _Stop(
                EndReason.CONTROLLER_ERROR, f"controller raised {type(exc).__name__}: {exc}"
            ) from exc
        compute = time.perf_counter() - c0
        if self.ctrl.flags[0]:
            raise _Stop(
                EndReason.CONTROLLER_ERROR,
                "controller fell back to its safe command (observation out of its range)",
            )
        self._cmd_hist.append((now, float(cmd[0])))
        return cmd, compute

    def _fresh_state(self, now: float, t_phase0: float) -> StateSample | None:
        st = self.states.latest()
        if st is not None and now - st.recv_s <= self.s.state_timeout_s:
            return st
        last = st.recv_s if st is not None else t_phase0
        limit = self.s.state_timeout_s if st is not None else self.s.connect_timeout_s
        if now - last > limit:
            self.trigger_s = now - last
            raise _Stop(
                EndReason.STATE_TIMEOUT,
                f"no fresh state for {now - last:.3f} s (timeout {limit} s)",
            )
        return None

    def _loop(self) -> None:
        s, period = self.s, self.s.period_s
        phase = "wait_state"
        t0 = self.clock.now()
        t_phase, t_fly, t_req, t_arrived = t0, None, -np.inf, None
        k = 0
        prev = t0
        while True:
            t_sched = t0 + k * period
            now = self.clock.now()
            if now - t_sched > period:  # fell behind: skip the missed ticks
                k = int((now - t0) / period)
                t_sched = t0 + k * period
            self._pump(now)
            self._housekeeping(now)
            if now - self.last_hb > s.heartbeat_timeout_s:
                self.trigger_s = now - self.last_hb
                raise _Stop(
                    EndReason.HEARTBEAT_TIMEOUT,
                    f"no vehicle heartbeat for {now - self.last_hb:.3f} s",
                )
            st = self._fresh_state(now, t_phase)
            row: dict[str, Any] = {"t_s": now - t0, "late_s": now - t_sched, "dt_s": now - prev}
            prev = now
            cmd, throttle, sent, compute = np.full(4, np.nan), np.nan, False, np.nan
            if st is not None:
                self.last_state = st
                bad = check_state(st.x, s)
                if bad is not None:
                    raise _Stop(*bad)
                if phase == "wait_state":
                    dist = float(np.linalg.norm(st.x[quad.P] - self.track.start))
                    if dist > s.start_radius_m:
                        raise _Stop(
                            EndReason.PREFLIGHT,
                            f"vehicle {dist:.2f} m from the track start "
                            f"(limit {s.start_radius_m} m)",
                        )
                    phase, t_phase = ("fly" if s.dry_run else "prestream"), now
                    t_fly = now if s.dry_run else None
                if (
                    phase == "fly"
                    and self.transition is None
                    and self.switcher.update(st.x[quad.P])
                ):
                    self.net.set_targets(*self.switcher.targets())
                    log.info("t=%.2f s: targets -> pair %d", now - t_fly, self.switcher.index)
                if phase == "fly":
                    cmd, compute = self._control(now - t_fly, st, now)
                else:  # the vehicle holds its hover until engaged: so does the setpoint
                    cmd = np.array([self.veh.hover_thrust_N, 0.0, 0.0, 0.0])
                if not s.dry_run:
                    throttle, sent = self._setpoint(cmd), True
                else:
                    throttle = float(self.curve.throttle(cmd[0]))
            # phase transitions
            if phase == "prestream" and (
                not self.profile.needs_prestream or now - t_phase >= s.prestream_s
            ):
                self._check_params()
                phase, t_phase = "engage", now
            if phase == "engage":
                acked = {mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_COMPONENT_ARM_DISARM}
                if acked <= self.accepted or (self.hb and self.profile.in_control(self.hb)):
                    phase, t_fly = "fly", now
                    log.info("in control after %.2f s", now - t_phase)
                elif now - t_phase > s.engage_timeout_s:
                    raise _Stop(
                        EndReason.ENGAGE_FAILED,
                        f"not armed in {self.profile.name} control mode after "
                        f"{s.engage_timeout_s} s",
                    )
                elif now - t_req >= s.request_period_s:
                    self._request_control()
                    t_req = now
            if phase == "fly" and st is not None:
                hb_new = self.last_hb > t_fly  # a heartbeat sent after we took control
                if not s.dry_run and hb_new and not self.profile.in_control(self.hb):
                    raise _Stop(EndReason.LOST_CONTROL, "the autopilot left our mode or disarmed")
                near = np.linalg.norm(st.x[quad.P] - self.track.end) <= s.arrival_radius_m
                if self._pair() >= len(self.track.points) - 2 and near:
                    t_arrived = now if t_arrived is None else t_arrived
                    if now - t_arrived >= s.settle_s and not s.dry_run:
                        raise _Stop(
                            EndReason.COMPLETED, f"end reached at t = {t_arrived - t_fly:.2f} s"
                        )
                else:
                    t_arrived = None
                if now - t_fly > s.max_time_s:
                    if s.dry_run:
                        raise _Stop(EndReason.DRY_RUN_DONE, f"dry run of {s.max_time_s} s done")
                    raise _Stop(EndReason.MISSION_TIMEOUT, f"not done after {s.max_time_s} s")
            x = st.x if st is not None else np.full(quad.NX, np.nan)
            row.update(dict(zip(STATE_COLS, x, strict=True)))
            row.update(dict(zip(CMD_COLS, cmd, strict=True)))
            age = now - st.recv_s if st is not None else np.nan
            lat = np.nan
            if st is not None and self.offset_s is not None:
                lat = st.recv_s + self.offset_s - st.sample_s
            row.update(
                phase=phase,
                compute_s=compute,
                state_age_s=age,
                latency_s=lat,
                throttle=throttle,
                sent=sent,
                target=self._pair(),
                safe=bool(np.any(self.ctrl.flags)),
            )
            self.flog.add(**row)
            k += 1
            self.clock.sleep_until(t0 + k * period)

    def run(self) -> FlightOutcome:
        """Fly; never raises for a flight problem (the reason is in the outcome)."""
        if self.conn is None:
            self.conn = open_link(self.s.url, self.s.system_id, self.s.component_id)
        t_start = self.clock.now()
        try:
            try:
                self._wait_vehicle()
                self._loop()
            except _Stop as end:
                reason, message = end.reason, end.message
            except KeyboardInterrupt:
                reason, message = EndReason.INTERRUPTED, "interrupted by the user (Ctrl-C)"
            t_trigger = self.clock.now()
            (log.info if reason.code == 0 else log.error)("%s: %s", reason.name, message)
            self._stop(reason)
        finally:
            if self._own_conn:
                self.conn.close()
        df = self.flog.frame()
        summary = self._summary(df, reason, message, t_trigger - t_start)
        if self.log_path is not None and len(df):
            write_log(df, summary, self.log_path)
        return FlightOutcome(reason, message, df, summary)

    def _summary(self, df: pd.DataFrame, reason: EndReason, message: str, t_end: float) -> dict:
        out: dict[str, Any] = {
            "reason": reason.name,
            "exit_code": reason.exit_code,
            "message": message,
            "dry_run": self.s.dry_run,
            "autopilot": self.s.autopilot,
            "rate_target_hz": self.s.rate_hz,
            "run_time_s": t_end,
            "failsafe_reaction_s": self.trigger_s,
            "pairs_switched": self._pair(),
            "messages_received": dict(self.rx),
            "messages_sent": dict(self.tx),
            "messages_ignored": self.ignored,
            "timesync_offset_s": self.offset_s,
        }
        if len(df):
            out.update(loop_timing(df, self.s.period_s))
            out["behind_schedule"] = behind_schedule(out)
            if out["behind_schedule"]:
                log.warning("%s", out["behind_schedule"])
            errs = waypoint_errors(df, self.track.points)
            out["waypoint_error_m"] = errs
            fly = df[df["phase"] == "fly"]
            out["fly_time_s"] = float(fly["t_s"].iloc[-1] - fly["t_s"].iloc[0]) if len(fly) else 0
        return out

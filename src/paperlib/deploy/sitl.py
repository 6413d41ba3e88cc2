"""A simulated MAVLink vehicle: the project's quadrotor behind a PX4-like (or ArduPilot-like)
MAVLink endpoint, so the deploy script can be flown end to end on one machine.

Run it with ``python -m paperlib.deploy.sitl --url udpout:127.0.0.1:14540`` and point the
deploy script at ``udpin:127.0.0.1:14540``.

Vehicle: :func:`paperlib.quad.rk4_numpy` at ``sim.dt_s`` with the simulator's rate loop
``tau = J K (omega_c - omega)`` (clipped), thrust clipped to the vehicle's range. Before
it is armed in the control mode the vehicle is held at its start hover (a perfect
position hold, like a pilot's hover). Commands: SET_ATTITUDE_TARGET with body rates
(type_mask bit 7) or attitude (bits 0-2) and normalised thrust through the same
:class:`~paperlib.deploy.throttle.ThrottleCurve` the deploy uses; COMMAND_LONG
DO_SET_MODE / SET_MODE (offboard is accepted only after setpoints have streamed for
0.9 s with no gap over 0.5 s, like PX4), ARM_DISARM, NAV_LAND (an internal level descent
that disarms on touch-down); offboard is left for LAND when setpoints stop for
``offboard_loss_s`` (PX4 COM_OF_LOSS_T). Replies: COMMAND_ACK, TIMESYNC, PARAM_VALUE.

Output: HEARTBEAT and the state (LOCAL_POSITION_NED + ATTITUDE_QUATERNION, or ODOMETRY)
at ``state_rate_hz``, each state message held in a FIFO for ``latency_s`` (motion-capture
latency) and dropped with probability ``loss_prob`` (seeded generator). ``time_scale``
runs the simulated clock faster than the wall clock (the deploy side must use the same).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import socket
import threading
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from paperlib import config, quad
from paperlib.config import SimParams
from paperlib.deploy import frames
from paperlib.deploy.autopilot import PROFILES, px4_custom_mode
from paperlib.deploy.link import (
    Clock,
    LockstepClock,
    TermiosSerial,
    drain,
    mavlink,
    open_link,
)
from paperlib.deploy.throttle import ThrottleCurve
from paperlib.sim import rate_loop_torque

if TYPE_CHECKING:
    from paperlib.control.wncnet import Policy
    from paperlib.deploy.runner import FlightOutcome
    from paperlib.deploy.settings import DeploySettings
    from paperlib.deploy.track import Track

log = logging.getLogger(__name__)
T = TypeVar("T")
SPOOF_SYSTEM_ID = 42  #: system id of the foreign vehicle of ``noise=True``


@dataclass(frozen=True)
class SitlConfig:
    """Settings of the simulated vehicle (SI units, start in world ENU)."""

    url: str = "udpout:127.0.0.1:14540"  #: where to send (the deploy listens udpin)
    autopilot: str = "px4"  #: px4 | ardupilot: heartbeat, mode numbers, parameters
    system_id: int = 1  #: our MAVLink system id
    component_id: int = 1  #: MAV_COMP_ID_AUTOPILOT1
    state_rate_hz: float = 100.0  #: state message rate (motion capture ~100 Hz)
    latency_s: float = 0.03  #: FIFO delay of every state message (paper: ~30 ms)
    loss_prob: float = 0.0  #: probability that one state message is dropped
    seed: int = 0  #: seed of the loss (and noise) generator
    time_scale: float = 1.0  #: simulated seconds per wall second
    odometry: bool = False  #: send ODOMETRY instead of LOCAL_POSITION_NED + ATTITUDE_QUATERNION
    start: tuple[float, float, float] = (0.0, 0.0, 1.0)  #: start hover point, m
    yaw_rad: float = 0.0  #: start heading (project yaw), rad
    hover_throttle: float = 0.6  #: throttle curve (as the deploy's), normalised
    offboard_loss_s: float = 0.5  #: leave offboard for LAND without setpoints this long
    mute_after_s: float = float("inf")  #: stop sending anything after this time (link loss)
    mute_heartbeat_after_s: float = float("inf")  #: stop only the heartbeat after this time
    noise: bool = False  #: also send garbage bytes and a foreign vehicle (system id 42)
    land_speed_m_s: float = 0.7  #: descent speed of the internal LAND mode
    guid_options: int = 8  #: ArduPilot GUID_OPTIONS reported (8 = thrust, not climb rate)

    def __post_init__(self) -> None:
        checks = {
            "state_rate_hz": self.state_rate_hz > 0,
            "latency_s": self.latency_s >= 0,
            "loss_prob": 0 <= self.loss_prob < 1,
            "time_scale": self.time_scale > 0,
            "hover_throttle": 0 < self.hover_throttle < 1,
            "land_speed_m_s": self.land_speed_m_s > 0,
            "start": len(self.start) == 3 and all(np.isfinite(self.start)),
        }
        wrong = [k for k, ok in checks.items() if not ok]
        if wrong:
            got = ", ".join(f"{k}={getattr(self, k)!r}" for k in wrong)
            raise ValueError(
                f"simulated vehicle: invalid {got} (rate, time scale, land speed > 0; "
                "latency >= 0; loss in [0, 1); hover throttle in (0, 1); start 3 finite numbers)"
            )


class SitlVehicle:
    """The simulated vehicle; :meth:`run` serves it until ``stop`` is set.

    Attributes
    ----------
    x : (13,) true state (project frames); ``thrust`` the applied thrust, N.
    mode : ``hold``, ``control`` (offboard / guided) or ``land``; ``armed``, ``landed``.
    rx : Counter of decoded message types received from the companion.
    events : list of ``(t, text)`` (mode changes, acks, failsafes).
    """

    def __init__(
        self,
        cfg: SitlConfig,
        vehicle: quad.Vehicle,
        sim: SimParams,
        conn=None,
        clock: Clock | LockstepClock | None = None,
    ) -> None:
        self.cfg, self.veh, self.sim = cfg, vehicle, sim
        self.profile = PROFILES[cfg.autopilot]
        self.curve = ThrottleCurve(vehicle.hover_thrust_N, cfg.hover_throttle, vehicle.thrust_max_N)
        self.conn = (
            conn if conn is not None else open_link(cfg.url, cfg.system_id, cfg.component_id)
        )
        self.clock = clock if clock is not None else Clock(cfg.time_scale)
        self.rng = np.random.default_rng(cfg.seed)
        self.x = quad.hover_state(cfg.start, cfg.yaw_rad)
        self.thrust = vehicle.hover_thrust_N
        self.t, self._k = 0.0, 0  # simulated time = steps x sim.dt_s (no drift)
        self.mode, self.armed, self.landed = "hold", False, False
        self.setpoint = None
        self.last_sp = -np.inf
        self.stream_since = np.inf
        self.fifo: deque[tuple[float, object]] = deque()
        self.rx: Counter[str] = Counter()
        self.events: list[tuple[float, str]] = []
        self._next_hb = self._next_state = self._next_noise = 0.0
        self._spoof = mavlink.MAVLink(self.conn, srcSystem=SPOOF_SYSTEM_ID, srcComponent=1)

    # ------------------------------------------------------------------ dynamics
    @property
    def flying(self) -> bool:
        return self.armed and not self.landed and self.mode in ("control", "land")

    def _attitude_rates(self, q_target: np.ndarray) -> np.ndarray:
        qe = frames.quat_mul(frames.quat_conj(self.x[quad.Q]), q_target)
        qe = qe if qe[0] >= 0 else -qe
        return 2.0 * qe[1:] / 0.15  # first-order attitude loop, 0.15 s

    def _level(self) -> np.ndarray:
        yaw = float(quad.quat_yaw(self.x[quad.Q]))
        return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])

    def _command(self) -> tuple[float, np.ndarray]:
        """(thrust N, body-rate command FLU) of the current mode."""
        m, g = self.veh.mass_kg, quad.GRAVITY
        if self.mode == "land":
            tilt = max(quad.quat_to_rotmat(self.x[quad.Q])[2, 2], 0.3)
            acc = 2.0 * (-self.cfg.land_speed_m_s - self.x[5])
            return m * (g + acc) / tilt, self._attitude_rates(self._level())
        sp = self.setpoint
        if sp is None:
            return self.veh.hover_thrust_N, np.zeros(3)
        thrust = float(self.curve.thrust(sp.thrust))
        if sp.type_mask & 128:  # attitude ignored: body rates
            rates = [sp.body_roll_rate, sp.body_pitch_rate, sp.body_yaw_rate]
            return thrust, frames.rates_frd_to_flu(np.array(rates))
        q_t = frames.quat_ned_frd_to_enu_flu(np.array(sp.q, dtype=float))
        return thrust, self._attitude_rates(q_t)

    def step(self) -> None:
        """Advance the simulated vehicle by ``sim.dt_s``."""
        dt = self.sim.dt_s
        self._k += 1
        self.t = self._k * dt
        if not self.flying:
            return  # held at hover (before engaging) or resting on the ground
        if self.mode == "control" and self.t - self.last_sp > self.cfg.offboard_loss_s:
            self._set_mode("land", "setpoint stream lost: failsafe LAND")
        T_c, w_c = self._command()
        w_c = np.clip(w_c, -np.asarray(self.veh.omega_max_rad_s), self.veh.omega_max_rad_s)
        tau = rate_loop_torque(w_c, self.x[quad.W], self.veh, self.sim)
        self.thrust = float(np.clip(T_c, self.veh.thrust_min_N, self.veh.thrust_max_N))
        x = quad.rk4_numpy(self.x, np.concatenate([[self.thrust], tau]), dt, self.veh)
        x[quad.Q] /= np.linalg.norm(x[quad.Q])
        if x[2] <= 0.0:  # ground contact
            if self.mode == "land" or x[5] > -1.0:
                self.landed, self.armed = True, False
                self.events.append((self.t, "landed, disarmed"))
            else:
                self.events.append((self.t, f"crashed at {x[5]:.2f} m/s"))
                self.landed, self.armed = True, False
            x[2], x[3:6], x[10:13] = 0.0, 0.0, 0.0
        self.x = x

    # ------------------------------------------------------------------ protocol
    def _set_mode(self, mode: str, why: str) -> None:
        if mode != self.mode:
            self.mode = mode
            self.events.append((self.t, f"mode {mode}: {why}"))
            log.info("t=%.2f mode %s (%s)", self.t, mode, why)

    def _mode_numbers(self) -> tuple[int, int]:
        p = self.profile
        return {"hold": p.hold_mode, "control": p.engage_mode, "land": p.land_mode}[self.mode]

    def _ack(self, command: int, ok: bool) -> None:
        result = mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        self.conn.mav.command_ack_send(command, result)
        self.events.append((self.t, f"ack {command} {'accepted' if ok else 'rejected'}"))

    def _request_mode(self, mode: tuple[int, int]) -> bool:
        p = self.profile
        if mode == p.engage_mode:
            streaming = self.t - self.stream_since >= 0.9 and self.t - self.last_sp <= 0.5
            if p.needs_prestream and not streaming:
                return False
            self._set_mode("control", "requested")
        elif mode == p.land_mode:
            self._set_mode("land", "requested")
        elif mode == p.hold_mode:
            self._set_mode("hold", "requested")
        else:
            return False
        return True

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        target = getattr(msg, "target_system", self.cfg.system_id)
        if target not in (0, self.cfg.system_id):
            return
        self.rx[kind] += 1
        if kind == "SET_ATTITUDE_TARGET":
            if self.t - self.last_sp > 0.5:
                self.stream_since = self.t
            self.setpoint, self.last_sp = msg, self.t
        elif kind == "COMMAND_LONG":
            cmd = msg.command
            if cmd == mavlink.MAV_CMD_DO_SET_MODE:
                self._ack(cmd, self._request_mode((int(msg.param2), int(msg.param3))))
            elif cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                self.armed = msg.param1 > 0.5
                self.landed = self.landed and not self.armed and self.x[2] <= 0.0
                self._ack(cmd, True)
            elif cmd == mavlink.MAV_CMD_NAV_LAND:
                self._set_mode("land", "NAV_LAND")
                self._ack(cmd, True)
            else:
                self._ack(cmd, False)
        elif kind == "SET_MODE":
            cm = int(msg.custom_mode)
            mode = ((cm >> 16) & 0xFF, (cm >> 24) & 0xFF) if self.profile.name == "px4" else (cm, 0)
            self._request_mode(mode)
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            self.conn.mav.timesync_send(int(self.t * 1e9), msg.ts1)
        elif kind == "PARAM_REQUEST_READ" and msg.param_id == "GUID_OPTIONS":
            self.conn.mav.param_value_send(
                b"GUID_OPTIONS", float(self.cfg.guid_options), mavlink.MAV_PARAM_TYPE_INT32, 1, 0
            )

    def _heartbeat(self) -> None:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
        main, sub = self._mode_numbers()
        custom = px4_custom_mode(main, sub) if self.profile.name == "px4" else main
        ap = (
            mavlink.MAV_AUTOPILOT_PX4
            if self.profile.name == "px4"
            else (mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
        )
        self.conn.mav.heartbeat_send(
            mavlink.MAV_TYPE_QUADROTOR, ap, base, custom, mavlink.MAV_STATE_ACTIVE
        )

    def _state_messages(self) -> list:
        ned = frames.state_to_ned(self.x)
        ms = round(self.t * 1000)
        mav = self.conn.mav
        if self.cfg.odometry:
            v_body = quad.quat_to_rotmat(ned.q).T @ ned.vel_m_s
            nan21 = [float("nan")] * 21
            return [
                mav.odometry_encode(
                    round(self.t * 1e6),
                    mavlink.MAV_FRAME_LOCAL_NED,
                    mavlink.MAV_FRAME_BODY_FRD,
                    *ned.pos_m,
                    ned.q.tolist(),
                    *v_body,
                    *ned.rates_rad_s,
                    nan21,
                    nan21,
                )
            ]
        return [
            mav.local_position_ned_encode(ms, *ned.pos_m, *ned.vel_m_s),
            mav.attitude_quaternion_encode(ms, *ned.q, *ned.rates_rad_s),
        ]

    def _noise(self) -> None:
        self.conn.write(self.rng.integers(0, 256, 40, dtype=np.uint8).tobytes())
        sp = self._spoof
        sp.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0)
        sp.local_position_ned_send(int(self.t * 1000), 100.0, -100.0, -50.0, 30.0, 0.0, 0.0)
        sp.attitude_quaternion_send(int(self.t * 1000), 0.0, 1.0, 0.0, 0.0, 50.0, 0.0, 0.0)

    def serve(self) -> None:
        """One service pass: receive, then send what is due at the current time."""
        self.receive()
        self.send_due()

    def receive(self) -> None:
        """Handle every message waiting on the link."""
        for msg in drain(self.conn):
            self._handle(msg)

    def send_due(self) -> None:
        """Send what is due at the current time: heartbeat, state (into the FIFO), FIFO."""
        if self.t >= self.cfg.mute_after_s:
            return
        if self.t >= self._next_hb and self.t < self.cfg.mute_heartbeat_after_s:
            self._heartbeat()
            self._next_hb = self.t + 1.0
        if self.t >= self._next_state - 1e-9:
            for m in self._state_messages():
                if self.rng.random() >= self.cfg.loss_prob:
                    self.fifo.append((self.t + self.cfg.latency_s, m))
            self._next_state += 1.0 / self.cfg.state_rate_hz
        while self.fifo and self.fifo[0][0] <= self.t + 1e-9:
            self.conn.mav.send(self.fifo.popleft()[1])
        if self.cfg.noise and self.t >= self._next_noise:
            self._noise()
            self._next_noise = self.t + 0.05

    def run(self, stop: threading.Event | None = None, duration_s: float = float("inf")) -> None:
        """Serve in real (scaled) time until ``stop`` is set or ``duration_s`` has passed."""
        dt = self.sim.dt_s
        while (stop is None or not stop.is_set()) and self.t < duration_s:
            now = self.clock.now()
            n = 0
            while (self._k + 1) * dt <= now + 1e-9 and n < 8:
                self.receive()  # a command that has arrived applies to this step
                self.step()
                self.send_due()
                n += 1
            self.serve()
            self.clock.sleep_until((self._k + 1) * dt)


def run_lockstep(clock: LockstepClock, sitl: SitlVehicle, fly: Callable[[], T]) -> T:
    """Serve ``sitl`` in a thread while ``fly()`` runs here, in lockstep on ``clock``.

    ``clock`` is a ``LockstepClock(2)`` that ``sitl`` and whatever ``fly`` drives (a
    :class:`~paperlib.deploy.runner.Deployment`) were built with; the vehicle has rank 0,
    so at equal times it steps and sends before the companion reads.
    """
    stop = threading.Event()
    failed: list[BaseException] = []

    def serve() -> None:
        try:
            with clock.participant(0):
                sitl.run(stop)
        except BaseException as exc:  # reported in the caller's thread
            failed.append(exc)

    th = threading.Thread(target=serve, name="sitl-lockstep", daemon=True)
    th.start()
    try:
        with clock.participant(1):
            result = fly()
    finally:
        stop.set()
        th.join(5.0)
    if failed:
        raise RuntimeError("the simulated vehicle failed") from failed[0]
    return result


def fly_lockstep(
    settings: DeploySettings,
    policy: Policy,
    vehicle: quad.Vehicle,
    track: Track,
    sim: SimParams,
    sitl_cfg: SitlConfig | None = None,
    **deployment: Any,
) -> tuple[FlightOutcome, SitlVehicle]:
    """Fly ``track`` with the deploy loop against a simulated vehicle, in lockstep.

    The two talk MAVLink over UDP loopback (a free port), each end encoding and decoding
    with pymavlink, on one :class:`LockstepClock`: the flight is repeatable and is the
    flight of :mod:`paperlib.sim` (same dynamics, delay and control period). ``sitl_cfg``
    gives the vehicle's start and link behaviour (its ``url`` is replaced);
    ``deployment`` goes to :class:`~paperlib.deploy.runner.Deployment` (``delay_s``,
    ``params``, ``log_path``). Returns (outcome, vehicle).
    """
    from paperlib.deploy.runner import Deployment

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    conn = open_link(f"udpin:127.0.0.1:{port}", settings.system_id, settings.component_id)
    cfg = replace(sitl_cfg or SitlConfig(start=tuple(track.start)), url=f"udpout:127.0.0.1:{port}")
    clock = LockstepClock(2)
    try:
        sitl = SitlVehicle(cfg, vehicle, sim, clock=clock)
        try:
            dep = Deployment(settings, policy, vehicle, track, conn=conn, clock=clock, **deployment)
            out = run_lockstep(clock, sitl, dep.run)
        finally:
            sitl.conn.close()
    finally:
        conn.close()
    return out, sitl


def pty_pair() -> tuple[TermiosSerial, str]:
    """A pseudo-terminal: the vehicle-side connection (master) and the slave device path."""
    import os

    master, slave = os.openpty()
    path = os.ttyname(slave)
    return TermiosSerial(None, fd=master, source_system=1, source_component=1), path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m paperlib.deploy.sitl", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--url", default=SitlConfig.url, help="pymavlink URL to serve on")
    ap.add_argument("--params", default="params.yaml", help="vehicle and simulator parameters")
    ap.add_argument("--autopilot", default="px4", choices=sorted(PROFILES))
    ap.add_argument("--start", type=float, nargs=3, default=None, help="start hover (ENU), m")
    ap.add_argument("--track", default=None, help="start at this track's start (name or YAML)")
    ap.add_argument("--latency", type=float, default=SitlConfig.latency_s, help="state delay, s")
    ap.add_argument("--loss", type=float, default=0.0, help="state message loss probability")
    ap.add_argument("--rate", type=float, default=SitlConfig.state_rate_hz, help="state rate, Hz")
    ap.add_argument("--time-scale", type=float, default=1.0, help="sim seconds per wall second")
    ap.add_argument("--odometry", action="store_true", help="send ODOMETRY")
    ap.add_argument("--hover-throttle", type=float, default=SitlConfig.hover_throttle)
    ap.add_argument("--duration", type=float, default=float("inf"), help="serve this long, s")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s sitl %(message)s")
    try:
        P = config.load(args.params)
        start = args.start
        if start is None and args.track is not None:
            from paperlib.deploy.track import load_track

            start = load_track(args.track).start.tolist()
        cfg = SitlConfig(
            url=args.url,
            autopilot=args.autopilot,
            latency_s=args.latency,
            loss_prob=args.loss,
            state_rate_hz=args.rate,
            time_scale=args.time_scale,
            odometry=args.odometry,
            hover_throttle=args.hover_throttle,
            start=tuple(start or SitlConfig.start),
        )
        sitl = SitlVehicle(cfg, P.vehicle.to_vehicle(), P.sim)
    except (OSError, ValueError) as exc:  # a bad URL, params.yaml, track or setting
        print(f"error: {exc}")
        return 2
    with contextlib.suppress(KeyboardInterrupt):
        sitl.run(duration_s=args.duration)
    for t, e in sitl.events:
        print(f"{t:8.3f} s  {e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

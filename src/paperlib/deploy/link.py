"""MAVLink transport: pymavlink connections over UDP or serial, non-blocking receive, clock.

Only :mod:`paperlib.deploy` imports pymavlink. MAVLink 2 is selected (ODOMETRY, id 331,
exists only there) before pymavlink is first imported.

URLs: ``udpin:HOST:PORT`` (listen; replies go to the last sender, like a companion on
PX4's port 14540), ``udpout:HOST:PORT`` (send first), ``tcp:HOST:PORT``, or a serial
device ``/dev/ttyACM0:921600`` (``DEVICE[:BAUD]``). Serial goes through
``mavutil.mavlink_connection`` when pyserial is installed and through
:class:`TermiosSerial` (plain POSIX termios, also used for pseudo-terminals) otherwise.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections.abc import Iterator

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

mavutil.set_dialect("common")
mavlink = mavutil.mavlink

_NET_PREFIXES = ("udpin:", "udpout:", "udp:", "udpbcast:", "tcp:", "tcpin:")


class Clock:
    """Monotonic clock in (possibly scaled) seconds since construction.

    ``time_scale`` simulated seconds pass per wall second; both ends of a simulated link
    use the same scale so their timeouts agree.
    """

    def __init__(self, time_scale: float = 1.0) -> None:
        if time_scale <= 0:
            raise ValueError(f"time_scale must be > 0, got {time_scale}")
        self.scale = float(time_scale)
        self._t0 = time.perf_counter()

    def now(self) -> float:
        return (time.perf_counter() - self._t0) * self.scale

    def sleep_until(self, t: float) -> None:
        """Sleep until ``now() >= t`` (returns at once if it already is)."""
        dt = (t - self.now()) / self.scale
        if dt > 0:
            time.sleep(dt)


class LockstepClock:
    """Simulated time shared by the threads of one process, advanced in lockstep.

    Every thread that uses it runs inside :meth:`participant`. One participant runs at a
    time: when it sleeps, time jumps to the earliest wake-up asked for (ties go to the
    lower ``rank``) and that participant runs. Computing takes no simulated time and no
    thread is ever late, so a flight over a real link (UDP loopback) is as repeatable as
    the simulator, and runs as fast as the CPU allows. No participant runs until all
    ``n`` have entered.
    """

    def __init__(self, n: int) -> None:
        if n < 1:
            raise ValueError(f"a lockstep clock needs at least one participant, got {n}")
        self._n, self._t = n, 0.0
        self._cv = threading.Condition()
        self._rank: dict[int, int] = {}
        self._wake: dict[int, tuple[float, int]] = {}  # sleeping thread -> (time, rank)
        self._turn: int | None = None

    def now(self) -> float:
        return self._t

    @contextlib.contextmanager
    def participant(self, rank: int) -> Iterator[None]:
        """Run the calling thread as a participant (it waits for its first turn)."""
        me = threading.get_ident()
        with self._cv:
            self._rank[me] = rank
            self._wait(me, self._t)
        try:
            yield
        finally:
            with self._cv:
                self._n -= 1
                del self._rank[me]
                if self._turn == me:
                    self._turn = None
                self._schedule()

    def sleep_until(self, t: float) -> None:
        """Sleep until ``now() >= t`` (returns at once if it already is)."""
        me = threading.get_ident()
        if me not in self._rank:
            raise RuntimeError("sleep_until on a LockstepClock outside participant()")
        if t > self._t:
            with self._cv:
                self._wait(me, t)

    def _wait(self, me: int, t: float) -> None:  # the condition is held
        self._wake[me] = (t, self._rank[me])
        if self._turn == me:
            self._turn = None
        self._schedule()
        while self._turn != me:
            self._cv.wait()
        del self._wake[me]
        self._t = max(self._t, t)

    def _schedule(self) -> None:  # the condition is held
        if self._turn is None and self._wake and len(self._wake) == self._n:
            self._turn = min(self._wake, key=self._wake.__getitem__)
            self._cv.notify_all()


class TermiosSerial(mavutil.mavfile):
    """A raw, non-blocking serial port (or pseudo-terminal) as a pymavlink ``mavfile``.

    Parameters
    ----------
    device : path of the tty, or None with ``fd``.
    baud : line rate (ignored for pseudo-terminals).
    fd : an already open descriptor (e.g. the master side of ``os.openpty()``).
    """

    def __init__(
        self,
        device: str | None,
        baud: int = 921600,
        fd: int | None = None,
        source_system: int = 255,
        source_component: int = 0,
    ) -> None:
        import termios
        import tty

        if fd is None:
            if device is None:
                raise ValueError("TermiosSerial needs a device path or an fd")
            fd = os.open(device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        else:
            os.set_blocking(fd, False)
        if os.isatty(fd):
            tty.setraw(fd)
            speed = getattr(termios, f"B{int(baud)}", None)
            if speed is None:
                raise ValueError(f"baud rate {baud} is not supported by termios")
            attrs = termios.tcgetattr(fd)
            attrs[4] = attrs[5] = speed
            termios.tcsetattr(fd, termios.TCSANOW, attrs)
        self.baud = baud
        super().__init__(
            fd, device or f"fd:{fd}", source_system=source_system, source_component=source_component
        )

    def recv(self, n: int | None = None) -> bytes:
        if n is None:
            n = self.mav.bytes_needed()
        try:
            return os.read(self.fd, max(n, 1))
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:  # the other end of a pty closed
            self.portdead = True
            return b""

    def write(self, buf: bytes) -> int:
        try:
            return os.write(self.fd, bytes(buf))
        except (BlockingIOError, InterruptedError):
            return 0  # output buffer full: drop, like a saturated radio link

    def close(self) -> None:
        with contextlib.suppress(OSError):
            os.close(self.fd)


def split_serial(url: str) -> tuple[str, int]:
    """``/dev/ttyACM0:921600`` -> (``/dev/ttyACM0``, 921600); the baud defaults to 921600."""
    dev, sep, baud = url.rpartition(":")
    if sep and baud.isdigit() and dev:
        return dev, int(baud)
    return url, 921600


def open_link(url: str, source_system: int, source_component: int) -> mavutil.mavfile:
    """Open a MAVLink connection (see the module docstring for the URL forms)."""
    if url.startswith(_NET_PREFIXES):
        return mavutil.mavlink_connection(
            url, source_system=source_system, source_component=source_component
        )
    device, baud = split_serial(url)
    if not os.path.exists(device):
        raise FileNotFoundError(f"serial device {device!r} does not exist (url {url!r})")
    try:
        import serial  # noqa: F401  (pyserial, used by mavutil.mavserial)
    except ImportError:
        return TermiosSerial(
            device, baud, source_system=source_system, source_component=source_component
        )
    return mavutil.mavlink_connection(
        device, baud=baud, source_system=source_system, source_component=source_component
    )


def drain(conn: mavutil.mavfile, limit: int = 1000) -> list:
    """Every complete message waiting on ``conn`` (non-blocking); undecodable bytes dropped."""
    out = []
    for _ in range(limit):
        msg = conn.recv_msg()
        if msg is None:
            break
        if msg.get_type() != "BAD_DATA":
            out.append(msg)
    return out


def is_autopilot_heartbeat(msg) -> bool:
    """True for a HEARTBEAT from a flight controller (not a GCS or another companion)."""
    return (
        msg.get_type() == "HEARTBEAT"
        and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID
        and msg.type not in (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER)
    )

"""Autopilot profiles: how PX4 and ArduPilot are put into rate/thrust control and landed.

PX4 (offboard): setpoints must already stream above 2 Hz (about a second of them) when
OFFBOARD is requested; it fails safe after ``COM_OF_LOSS_T`` without them. Modes are
``custom_mode = main << 16 | sub << 24``: OFFBOARD main 6, AUTO main 4 with LOITER sub 3,
LAND sub 6.

ArduPilot Copter: rate/thrust SET_ATTITUDE_TARGET is accepted in GUIDED (4) and
GUIDED_NOGPS (20); ``thrust`` is read as a climb rate unless ``GUID_OPTIONS`` bit 3
(value 8) is set, so the deploy script checks that parameter before engaging. LAND is
mode 9, BRAKE 17 (hold without position drift when a position estimate exists).
"""

from __future__ import annotations

from dataclasses import dataclass

from paperlib.deploy.link import mavlink

PX4_MAIN_AUTO, PX4_MAIN_OFFBOARD = 4, 6
PX4_SUB_LOITER, PX4_SUB_LAND = 3, 6
AP_GUIDED, AP_LAND, AP_BRAKE, AP_GUIDED_NOGPS = 4, 9, 17, 20
GUID_OPTIONS_THRUST_BIT = 8  #: ArduPilot GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET thrust is thrust


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4 ``custom_mode`` of HEARTBEAT for a main / sub mode."""
    return (main << 16) | (sub << 24)


@dataclass(frozen=True)
class AutopilotProfile:
    """What one autopilot family needs.

    Attributes
    ----------
    name : ``px4`` or ``ardupilot``.
    control_modes : (main, sub) (PX4) or mode numbers (ArduPilot) that take our setpoints.
    engage_mode, land_mode, hold_mode : DO_SET_MODE (param2, param3) for each purpose.
    needs_prestream : setpoints must stream before the mode request (PX4).
    required_params : parameter name -> bit mask that must be set before engaging.
    """

    name: str
    control_modes: tuple[tuple[int, int], ...]
    engage_mode: tuple[int, int]
    land_mode: tuple[int, int]
    hold_mode: tuple[int, int]
    needs_prestream: bool
    required_params: tuple[tuple[str, int], ...] = ()

    def mode_of(self, hb) -> tuple[int, int]:
        """(main, sub) (PX4) or (mode, 0) (ArduPilot) of a HEARTBEAT."""
        if self.name == "px4":
            return (hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF
        return int(hb.custom_mode), 0

    def in_control(self, hb) -> bool:
        """True when the heartbeat says armed and in a mode that flies our setpoints."""
        armed = bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        return armed and self.mode_of(hb) in self.control_modes

    def set_mode(self, conn, target: tuple[int, int], mode: tuple[int, int]) -> None:
        """COMMAND_LONG MAV_CMD_DO_SET_MODE with a custom mode."""
        conn.mav.command_long_send(
            target[0],
            target[1],
            mavlink.MAV_CMD_DO_SET_MODE,
            0,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            mode[0],
            mode[1],
            0,
            0,
            0,
            0,
        )

    def arm(self, conn, target: tuple[int, int]) -> None:
        conn.mav.command_long_send(
            target[0], target[1], mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
        )

    def land(self, conn, target: tuple[int, int]) -> None:
        """Ask the autopilot to land by itself (PX4: MAV_CMD_NAV_LAND; ArduPilot: LAND mode)."""
        if self.name == "px4":
            conn.mav.command_long_send(
                target[0],
                target[1],
                mavlink.MAV_CMD_NAV_LAND,
                0,
                0,
                0,
                0,
                float("nan"),
                float("nan"),
                float("nan"),
                float("nan"),
            )
        else:
            self.set_mode(conn, target, self.land_mode)


PX4 = AutopilotProfile(
    name="px4",
    control_modes=((PX4_MAIN_OFFBOARD, 0),),
    engage_mode=(PX4_MAIN_OFFBOARD, 0),
    land_mode=(PX4_MAIN_AUTO, PX4_SUB_LAND),
    hold_mode=(PX4_MAIN_AUTO, PX4_SUB_LOITER),
    needs_prestream=True,
)
ARDUPILOT = AutopilotProfile(
    name="ardupilot",
    control_modes=((AP_GUIDED, 0), (AP_GUIDED_NOGPS, 0)),
    engage_mode=(AP_GUIDED_NOGPS, 0),
    land_mode=(AP_LAND, 0),
    hold_mode=(AP_BRAKE, 0),
    needs_prestream=False,
    required_params=(("GUID_OPTIONS", GUID_OPTIONS_THRUST_BIT),),
)
PROFILES = {"px4": PX4, "ardupilot": ARDUPILOT}

"""MAVLink deploy of the trained WN&CNet and a simulated MAVLink vehicle (see README.md).

Modules: :mod:`~paperlib.deploy.frames` (NED/FRD edge), :mod:`~paperlib.deploy.throttle`
(thrust curve), :mod:`~paperlib.deploy.track` (track files, waypoint switcher),
:mod:`~paperlib.deploy.settings`, :mod:`~paperlib.deploy.link` (pymavlink transport),
:mod:`~paperlib.deploy.autopilot` (PX4 / ArduPilot), :mod:`~paperlib.deploy.state`,
:mod:`~paperlib.deploy.failsafe`, :mod:`~paperlib.deploy.flightlog`,
:mod:`~paperlib.deploy.runner` (the loop), :mod:`~paperlib.deploy.cli` and
:mod:`~paperlib.deploy.sitl`. Only this package imports pymavlink.
"""

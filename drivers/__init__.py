"""The boat's device drivers: bytes and frames from a transport in, typed samples out; commands back.

* ``gps`` (with ``nmea``, the pure NMEA 0183 codec): NMEA sentences -> fixes in the mission's UTM zone.
* ``gyro``: the yaw-rate gyro over MAVLink (pymavlink's IMU messages) or a plain line protocol.
* ``actuator_bus`` (with ``can_codec``, the frames of ``configs/boat.dbc``): the throttle-arm and
  steering-wheel encoder counts over CAN, and the +-10 V servo-amplifier commands.
* ``ports``: what the loop sees of each device (health, counters), whatever the backend.
* transports: ``serial_link`` (pyserial, reopening), ``can_link`` (python-can, reconnecting),
  ``udp_link``, ``memory_can`` and ``transports`` (in-memory links of the lockstep simulation).
* recordings as sources: ``log_transports`` (taps and replay transports of the field log),
  ``log_sources`` (ArduPilot DataFlash and python-can CAN logs).

A driver never blocks and never raises on bad input: a malformed sentence or frame is counted,
reported in one line naming what was wrong, and dropped (docs/drivers.md).
"""

from common.compiled import install as _choose_compiled_or_pure

_choose_compiled_or_pure()  # before any module of the packages is imported (common/compiled.py)

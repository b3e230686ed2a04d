"""Yaw-rate gyro as MAVLink (an autopilot board used as the IMU), decoded with pymavlink.

Accepted messages and their units (MAVLink common.xml):

* HIGHRES_IMU (105): ``zgyro`` in rad/s, float;
* SCALED_IMU / SCALED_IMU2 / SCALED_IMU3 (26/116/129): ``zgyro`` in mrad/s, int16;
* RAW_IMU (27): ``zgyro`` in raw sensor units; needs ``raw_scale_rad_s`` from the config.

MAVLink body axes are FRD (z down), so a positive ``zgyro`` is a clockwise
(starboard) turn; this project's psi is CCW (ENU, z up, as in the dissertation),
hence ``yaw_rate = -zgyro``.

Bias: the gyro's constant bias is estimated as the mean rate over a window at
rest (while Armed) by ``GyroBiasEstimator`` and removed by whoever integrates.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from drivers.ports import Health, PortBase
from drivers.signals import GyroSample
from drivers.transports import ByteSource

SCALED_IDS = {"SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3"}


class MavlinkGyroCodec:
    """Bytes -> GyroSample; pure apart from pymavlink's parser state."""

    def __init__(self, raw_scale_rad_s: float | None = None) -> None:
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self.raw_scale_rad_s = raw_scale_rad_s
        self.rejected: dict[str, int] = {}
        self.rejected_total = 0
        self.other_messages = 0

    def _reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        self.rejected_total += 1

    def decode(self, data: bytes, t: float) -> list[GyroSample]:
        out: list[GyroSample] = []
        try:
            messages = self._parser.parse_buffer(data) or []
        except mavlink.MAVError:
            self._reject("malformed")
            return out
        for msg in messages:
            name = msg.get_type()
            if name == "BAD_DATA":
                self._reject("bad_crc" if "crc" in str(getattr(msg, "reason", "")).lower() else "malformed")
                continue
            if hasattr(msg, "time_usec"):
                device_time: float | None = float(msg.time_usec) * 1e-6
            elif hasattr(msg, "time_boot_ms"):
                device_time = float(msg.time_boot_ms) * 1e-3
            else:
                device_time = None
            if name == "HIGHRES_IMU":
                rate = float(msg.zgyro)
            elif name in SCALED_IDS:
                rate = float(msg.zgyro) * 1e-3
            elif name == "RAW_IMU":
                if self.raw_scale_rad_s is None:
                    self._reject("raw_imu_without_scale")
                    continue
                rate = float(msg.zgyro) * self.raw_scale_rad_s
            else:
                self.other_messages += 1
                continue
            if not math.isfinite(rate) or abs(rate) > 20.0:
                self._reject("out_of_range")
                continue
            out.append(GyroSample(t, -rate, device_time))  # FRD z-down -> ENU z-up
        return out


def encode_highres_imu(mav: mavlink.MAVLink, time_usec: int, yaw_rate_ccw: float) -> bytes:
    """The bytes an autopilot sends for one HIGHRES_IMU sample (used by the simulated gyro)."""
    msg = mav.highres_imu_encode(
        time_usec, 0.0, 0.0, -9.80665, 0.0, 0.0, -yaw_rate_ccw, 0.0, 0.0, 0.0, 1013.25, 0.0, 0.0, 20.0, 0b0000000111111
    )
    return msg.pack(mav)


class GyroDriver(PortBase):
    """Gyro samples from a byte transport carrying MAVLink."""

    def __init__(self, source: ByteSource, codec: MavlinkGyroCodec, stale_after_s: float = 0.1) -> None:
        super().__init__()
        self.source, self.codec = source, codec
        self.health = Health("gyro", stale_after_s)
        self.bytes_in = 0

    def read(self, t: float) -> list[GyroSample]:
        data = self._read_source(self.source, t)
        out: list[GyroSample] = []
        if data:
            self.bytes_in += len(data)
            rejected_before = self.codec.rejected_total
            out = self.codec.decode(data, t)
            if self.codec.rejected_total != rejected_before:
                self.health.rejected.clear()
                self.health.rejected.update(self.codec.rejected)
            if out:
                self.health.accepted += len(out)
                self.health.last_good_t = t
        self.health.update(t)
        return out


class GyroBiasEstimator:
    """Mean yaw rate over a window of samples taken at rest (Armed, throttle neutral)."""

    def __init__(self, window_s: float) -> None:
        self.window_s = window_s
        self._sum = 0.0
        self._n = 0
        self._t0: float | None = None
        self.bias: float | None = None

    def reset(self) -> None:
        self._sum, self._n, self._t0, self.bias = 0.0, 0, None, None

    def add(self, sample: GyroSample) -> None:
        if self.bias is not None:
            return
        if self._t0 is None:
            self._t0 = sample.t
        self._sum += sample.yaw_rate
        self._n += 1
        if sample.t - self._t0 >= self.window_s and self._n > 0:
            self.bias = self._sum / self._n

    @property
    def ready(self) -> bool:
        return self.bias is not None

"""Simulated devices that speak the real wire formats.

* GPS receiver: NMEA 0183 GGA, RMC, VTG (and HDT, as the Hemisphere V101 GPS
  compass of Table 4-1 emits) at 10 Hz with correct checksums, lat/lon rounded to
  the receiver's 1e-5 arc-minute resolution, delivered after a processing latency
  and at the serial line's baud rate (bytes take time).  Position error = white
  noise + first-order Gauss-Markov bias + rare one-fix multipath spikes; speed and
  course from Doppler with white noise; occasional missed fixes (dropouts).
* Gyro: yaw rate at 100 Hz as MAVLink HIGHRES_IMU (FRD axes), white noise, a
  constant bias drawn per run, ADC quantization, a small latency, rare lost
  messages.
* Encoder node: the two 24-bit counters as ENCODER_COUNTS CAN frames at 100 Hz on
  its own clock phase, with a sequence counter and rare lost frames; the counters
  start at an arbitrary value (they are not zeroed at power-up).
* DAC node: applies DAC_COMMAND frames after a small latency (16-bit, +-10 V) and
  zeroes its outputs when commands stop for 200 ms (``actuators.Dac``).

All randomness comes from the run's one ``RandomSource``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import datetime, timedelta, timezone
from typing import Protocol

import can
from pymavlink.dialects.v20 import common as mavlink

from drivers.can_codec import ActuatorBusCodec, CanDecodeError
from common.geo import UtmProjection
from drivers.gyro import encode_heartbeat, encode_highres_imu, format_gyr_line
from drivers.nmea import format_gga, format_hdt, format_rmc, format_vtg
from common.signals import DEG_PER_RAD, psi_to_compass_deg
from hil.sim.actuators import Dac, Encoder
from hil.sim.randomness import RandomSource




class ByteSink(Protocol):
    """Where a simulated serial device writes: bytes with the time their last byte reaches the host
    (``drivers.transports.MemoryByteLink`` in lockstep, ``hil.sim.wire_links.FdByteWriter`` on a pty)."""

    def write(self, data: bytes, deliver_at: float) -> None: ...

@dataclass(frozen=True, slots=True)
class GpsSimParams:
    """How the simulated receiver errs and delays (its rate and the line's baud rate are the boat's
    hardware settings: ``drivers.gps.rate_hz``, ``ports.gps.serial.baudrate``)."""

    # white position noise, per axis
    white_sigma_m: float = field(default=0.1, metadata={"range": (0.0, 100.0)})
    # the position bias's Gauss-Markov sigma, per axis
    bias_sigma_m: float = field(default=0.5, metadata={"range": (0.0, 100.0)})
    bias_tau_s: float = field(default=60.0, metadata={"range": (0.1, 1e5)})  # the bias's time constant
    # chance a fix carries a multipath spike (a jump in a random direction)
    spike_probability: float = field(default=0.002, metadata={"range": (0.0, 1.0)})
    # a spike's size: uniform from this
    spike_min_m: float = field(default=3.0, metadata={"range": (0.0, 1000.0)})
    spike_max_m: float = field(default=8.0, metadata={"range": (0.0, 1000.0)})  # ... to this
    # velocity noise (RMC/VTG speed and course), per axis
    doppler_sigma_mps: float = field(default=0.05, metadata={"range": (0.0, 10.0)})
    heading_sigma_deg: float = field(default=0.3, metadata={"range": (0.0, 90.0)})  # V101 class GPS compass, estimate
    emit_hdt: bool = True  # send HDT (the GPS compass's heading) with each fix
    # chance an epoch is lost
    dropout_probability: float = field(default=0.001, metadata={"range": (0.0, 1.0)})
    # an epoch's sentences start out this long after it (then the serial line's baud rate)
    latency_s: float = field(default=0.05, metadata={"range": (0.0, 2.0)})
    satellites: int = field(default=11, metadata={"range": (0, 64)})  # satellites in use, in GGA
    hdop: float = field(default=0.9, metadata={"range": (0.1, 99.0)})  # HDOP in GGA
    minute_decimals: int = field(default=5, metadata={"range": (3, 7)})  # decimals of the lat/lon minutes
    talker: str = "GP"  # the NMEA talker id of GGA, RMC, VTG
    start_utc: str = "2024-06-15T14:00:00+00:00"  # the UTC of sim time 0 (ISO 8601)


@dataclass(frozen=True, slots=True)
class GyroSimParams:
    """How the simulated gyro errs and delays (its rate is ``drivers.gyro.rate_hz``)."""

    noise_sigma_deg_s: float = field(default=0.05, metadata={"range": (0.0, 10.0)})  # white rate noise
    # a constant bias drawn uniformly in +- this
    bias_max_deg_s: float = field(default=0.2, metadata={"range": (0.0, 10.0)})
    lsb_deg_s: float = field(default=0.01, metadata={"range": (0.0, 1.0)})  # 16-bit ADC over +-327 deg/s
    latency_s: float = field(default=0.002, metadata={"range": (0.0, 1.0)})  # delay to the line
    phase_s: float = field(default=0.004, metadata={"range": (0.0, 1.0)})  # the first sample's time
    dropout_probability: float = field(default=1e-4, metadata={"range": (0.0, 1.0)})  # a message lost on the line


@dataclass(frozen=True, slots=True)
class EncoderNodeParams:
    """How the simulated encoder node errs (its rate and the encoders' scale are ``drivers.encoders``)."""

    # chance an ENCODER_COUNTS frame is lost
    frame_loss_probability: float = field(default=1e-4, metadata={"range": (0.0, 1.0)})
    phase_s: float = field(default=0.002, metadata={"range": (0.0, 1.0)})  # the first frame's time
    random_counter_start: bool = True  # counters power up at an arbitrary value, sometimes near the wrap


@dataclass(frozen=True, slots=True)
class DacNodeParams:
    latency_s: float = field(default=0.001, metadata={"range": (0.0, 0.1)})  # a command frame to its output
    # both outputs to 0 V when no command frame has come for this long
    watchdog_s: float = field(default=0.2, metadata={"range": (0.01, 5.0)})
    bits: int = field(default=16, metadata={"range": (8, 24)})  # DAC resolution over +-10 V


class SimGps:
    """A GPS receiver on a serial line, emitting NMEA bytes into a ByteSink."""

    def __init__(self, params: GpsSimParams, projection: UtmProjection, rng: RandomSource, link: ByteSink, *,
                 rate_hz: float = 10.0, baud: int = 38400):
        self.p, self.projection, self.rng, self.link = params, projection, rng, link
        self.period = 1.0 / rate_hz
        self.seconds_per_byte = 10.0 / baud  # 8N1: 10 bits a byte
        self.next_t = 0.0
        self.start_utc = datetime.fromisoformat(params.start_utc).astimezone(timezone.utc)
        self.bias = [params.bias_sigma_m * rng.normal(), params.bias_sigma_m * rng.normal()]
        self._bias_a = math.exp(-self.period / params.bias_tau_s)
        self._bias_b = params.bias_sigma_m * math.sqrt(1.0 - self._bias_a**2)
        self.fixes_sent = 0
        self.spikes = 0
        self.dropouts = 0
        # Fault injection (hil.sim.faults): the serial line goes quiet; the receiver loses its fix (it
        # keeps sending, GGA quality 0 and RMC status V, as receivers do); HDOP degrades; the solution
        # jumps by an offset.
        self.silent_until = -math.inf
        self.no_fix_until = -math.inf
        self.hdop_until = -math.inf
        self.degraded_hdop = 9.9
        self.jump_xy = (0.0, 0.0)
        self._line_free_at = -math.inf  # the serial line is busy until the last epoch's bytes are out

    def sample(self, t: float, x: float, y: float, vx: float, vy: float, psi: float) -> None:
        p, rng = self.p, self.rng
        self.next_t += self.period
        for i in range(2):
            self.bias[i] = self._bias_a * self.bias[i] + self._bias_b * rng.normal()
        ex = p.white_sigma_m * rng.normal() + self.bias[0] + self.jump_xy[0]
        ey = p.white_sigma_m * rng.normal() + self.bias[1] + self.jump_xy[1]
        if rng.uniform() < p.spike_probability:
            mag = rng.uniform(p.spike_min_m, p.spike_max_m)
            ang = rng.uniform(0.0, 2.0 * math.pi)
            ex += mag * math.cos(ang)
            ey += mag * math.sin(ang)
            self.spikes += 1
        mvx = vx + p.doppler_sigma_mps * rng.normal()
        mvy = vy + p.doppler_sigma_mps * rng.normal()
        hdt_noise = p.heading_sigma_deg * rng.normal()
        dropped = rng.uniform() < p.dropout_probability
        if dropped or t < self.silent_until:
            self.dropouts += 1
            return
        lat, lon = self.projection.to_latlon(x + ex, y + ey)
        utc = self.start_utc + timedelta(seconds=round(t, 3))
        speed = math.hypot(mvx, mvy)
        course = math.atan2(mvx, mvy) * DEG_PER_RAD % 360.0  # math.degrees
        if t < self.no_fix_until:
            sentences = [
                format_gga(utc, lat, lon, fix_quality=0, satellites=0, hdop=99.0, talker=p.talker,
                           decimals=p.minute_decimals),
                format_rmc(utc, lat, lon, 0.0, None, valid=False, talker=p.talker),
            ]
        else:
            hdop = self.degraded_hdop if t < self.hdop_until else p.hdop
            sentences = [
                format_gga(utc, lat, lon, satellites=p.satellites, hdop=hdop, talker=p.talker, decimals=p.minute_decimals),
                format_rmc(utc, lat, lon, speed, course, talker=p.talker, decimals=p.minute_decimals),
                format_vtg(speed, course, talker=p.talker),
            ]
        if p.emit_hdt and t >= self.no_fix_until:
            sentences.append(format_hdt((psi_to_compass_deg(psi) + hdt_noise) % 360.0))
        deliver = max(t + p.latency_s, self._line_free_at)
        seconds_per_byte = self.seconds_per_byte
        for s in sentences:
            data = (s + "\r\n").encode("ascii")
            deliver += len(data) * seconds_per_byte
            self.link.write(data, deliver)
        self._line_free_at = deliver
        self.fixes_sent += 1


class SimGyro:
    """Yaw-rate gyro emitting MAVLink HIGHRES_IMU, or the line protocol of ``drivers.gyro``, into a ByteSink."""

    def __init__(self, params: GyroSimParams, rng: RandomSource, link: ByteSink, protocol: str = "mavlink", *,
                 rate_hz: float = 100.0):
        self.p, self.rng, self.link = params, rng, link
        self.protocol = protocol
        self.period = 1.0 / rate_hz
        self.next_t = params.phase_s
        self.bias = math.radians(rng.uniform(-params.bias_max_deg_s, params.bias_max_deg_s))
        self.sigma = math.radians(params.noise_sigma_deg_s)
        self.lsb = math.radians(params.lsb_deg_s)
        self._mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self._next_heartbeat_t = params.phase_s
        self.silent_until = -math.inf
        self.dropouts = 0

    def sample(self, t: float, yaw_rate: float) -> None:
        self.next_t += self.period
        measured = yaw_rate + self.bias + self.sigma * self.rng.normal()
        if self.lsb > 0:
            measured = round(measured / self.lsb) * self.lsb
        # Encoded before the loss is drawn: a lost MAVLink message still took its sequence number,
        # so the driver sees the gap as the real link would show it.
        if self.protocol == "line":
            data = format_gyr_line(int(round(t * 1e3)), measured)
        else:
            if t >= self._next_heartbeat_t:  # an autopilot board also sends its 1 Hz HEARTBEAT
                self._next_heartbeat_t += 1.0
                self.link.write(encode_heartbeat(self._mav), t + self.p.latency_s)
            data = encode_highres_imu(self._mav, int(round(t * 1e6)), measured)
        if self.rng.uniform() < self.p.dropout_probability or t < self.silent_until:
            self.dropouts += 1
            return
        self.link.write(data, t + self.p.latency_s)


class SimEncoderNode:
    """The CAN node that counts both encoders and reports them at 100 Hz."""

    def __init__(
        self,
        params: EncoderNodeParams,
        deg_per_pulse: tuple[float, float],
        rng: RandomSource,
        bus: can.BusABC,
        codec: ActuatorBusCodec,
        *,
        rate_hz: float = 100.0,
    ):
        self.p, self.rng, self.bus, self.codec = params, rng, bus, codec
        self.period = 1.0 / rate_hz
        self.next_t = params.phase_s
        starts = (
            (int(rng.uniform(0, 1 << 24)), int(rng.uniform(0, 1 << 24))) if params.random_counter_start else (0, 0)
        )
        self.encoders = (Encoder(deg_per_pulse[0], starts[0]), Encoder(deg_per_pulse[1], starts[1]))
        self.sequence = 0
        self.frames_lost = 0
        self.silent_until = -math.inf
        self.jump_deg = (0.0, 0.0)  # fault injection

    def sample(self, t: float, throttle_deg: float, steering_deg: float) -> None:
        self.next_t += self.period
        self.sequence = (self.sequence + 1) % 256
        lost = self.rng.uniform() < self.p.frame_loss_probability
        if lost or t < self.silent_until:
            self.frames_lost += 1
            return
        throttle, steering = self.encoders
        jump = self.jump_deg
        self.bus.send(self.codec.encode_encoder_counts_fields(  # an EncoderCounts's fields
            throttle.count(throttle_deg + jump[0]),
            steering.count(steering_deg + jump[1]),
            self.sequence,
            timestamp=t,
        ))


class SimDacNode:
    """The DAC node: takes DAC_COMMAND frames from the bus and drives the two servo amplifiers."""

    def __init__(self, params: DacNodeParams, bus: can.BusABC, codec: ActuatorBusCodec):
        self.p, self.bus, self.codec = params, bus, codec
        self.dac = Dac(bits=params.bits, watchdog_s=params.watchdog_s)
        self.pending: list[tuple[float, float, float, bool]] = []
        self.frames_received = 0
        self.frames_rejected = 0
        self.estop_input = False  # the hardware e-stop switch wired to the node
        self.silent_until = -math.inf  # fault injection: the node's status frames stop (TX fault)
        self.status_sent = 0

    def poll(self, t: float) -> None:
        """Take every frame on the bus; each applies ``latency_s`` after ``t``."""
        bus, codec = self.bus, self.codec
        command_id = codec.command_id
        while True:
            msg = bus.recv(0.0)
            if msg is None:
                return
            if msg.arbitration_id != command_id or msg.is_extended_id:
                continue
            try:
                throttle_volts, steering_volts, sequence, enable = codec.decode_dac_command_fields(msg)
            except (CanDecodeError, Exception):
                self.frames_rejected += 1
                continue
            self.frames_received += 1
            apply_t = t + self.p.latency_s
            self.pending.append((apply_t, throttle_volts, steering_volts, enable))
            if t >= self.silent_until:
                tv, sv = (throttle_volts, steering_volts) if enable else (0.0, 0.0)
                quantize = self.dac.quantize
                # DAC_STATUS (a DacStatus's fields): the outputs it applies, the sequence, no watchdog trip.
                bus.send(codec.encode_dac_status_fields(
                    quantize(tv), quantize(sv), sequence, False, self.estop_input, timestamp=apply_t
                ))
                self.status_sent += 1

    def outputs(self, t: float) -> tuple[float, float]:
        pending = self.pending
        while pending and pending[0][0] <= t:
            apply_t, tv, sv, enable = pending.pop(0)
            if enable:
                self.dac.command(apply_t, tv, sv)
            else:
                self.dac.command(apply_t, 0.0, 0.0)
        return self.dac.output_at(t)

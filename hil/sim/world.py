"""The simulated boat: hull, servo axes, outboard, environment and devices, advanced in lockstep.

``SimWorld.advance_to(t)`` integrates the physics at ``physics_dt`` from the
previous time to ``t``; devices sample on their own clocks as the physics passes
their times, and their bytes/frames go out on the transports with realistic
delivery times.  Commands written by the loop at tick ``t`` reach the DAC node
through the CAN bus and apply after its latency, so the loop always sees the
effect of a command one physics step late at the earliest, as on the boat.

``truth()`` is what a perfect observer would know; only the metrics and the
tests read it, never the control stack.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Final

import can

from drivers.can_codec import ActuatorBusCodec
from common.geo import UtmProjection
from common.records import Record
from common.signals import DEG_PER_RAD
from hil.core.config import DriversConfig
from hil.sim.actuators import OutboardParams, Outboard, ServoAxis, ServoAxisParams
from hil.sim.devices import (
    ByteSink,
    DacNodeParams,
    EncoderNodeParams,
    GpsSimParams,
    GyroSimParams,
    SimDacNode,
    SimEncoderNode,
    SimGps,
    SimGyro,
)
from hil.sim.disturbances import Environment, SeaStateParams, WindageParams
from hil.sim.hull import Hull, HullParams, HullState
from hil.sim.randomness import RandomSource


def _throttle_axis_default() -> ServoAxisParams:
    return ServoAxisParams(min_deg=-60.0, max_deg=60.0)


def _steering_axis_default() -> ServoAxisParams:
    return ServoAxisParams(min_deg=-140.0, max_deg=140.0, load_spring_nm_per_rad=2.0)


@dataclass(frozen=True, slots=True)
class SimParams:
    physics_dt_s: float = field(default=0.002, metadata={"range": (1e-4, 0.05)})  # the physics sub-step
    hull: HullParams = field(default_factory=HullParams)
    throttle_axis: ServoAxisParams = field(default_factory=_throttle_axis_default)
    steering_axis: ServoAxisParams = field(default_factory=_steering_axis_default)
    outboard: OutboardParams = field(default_factory=OutboardParams)
    windage: WindageParams = field(default_factory=WindageParams)
    gps: GpsSimParams = field(default_factory=GpsSimParams)
    gyro: GyroSimParams = field(default_factory=GyroSimParams)
    encoder_node: EncoderNodeParams = field(default_factory=EncoderNodeParams)
    dac_node: DacNodeParams = field(default_factory=DacNodeParams)
    # psi at start (deg, CCW from east).  None: the operator has pointed the boat roughly at waypoint 0,
    # within +-start_heading_spread_deg, drawn from the seed.
    start_heading_deg: float | None = None
    # start_heading_deg unset: the start heading is the bearing to waypoint 0 +- up to this
    start_heading_spread_deg: float = field(default=20.0, metadata={"range": (0.0, 180.0)})
    start_offset_m: float = field(default=40.0, metadata={"range": (0.0, 10000.0)})  # from wp 0 when no home


class Truth(Record):
    _fields = ("t", "x", "y", "psi", "vx", "vy", "r", "u", "throttle_deg", "steering_deg", "thrust_n", "throttle_volts", "steering_volts")
    t: Final[float]
    x: Final[float]
    y: Final[float]
    psi: Final[float]
    vx: Final[float]
    vy: Final[float]
    r: Final[float]
    u: Final[float]
    throttle_deg: Final[float]
    steering_deg: Final[float]
    thrust_n: Final[float]
    throttle_volts: Final[float]
    steering_volts: Final[float]

    def __init__(
        self, t: float, x: float, y: float, psi: float, vx: float, vy: float, r: float, u: float,
        throttle_deg: float, steering_deg: float, thrust_n: float, throttle_volts: float, steering_volts: float,
    ) -> None:
        self.t = t
        self.x = x
        self.y = y
        self.psi = psi
        self.vx = vx
        self.vy = vy
        self.r = r
        self.u = u
        self.throttle_deg = throttle_deg
        self.steering_deg = steering_deg
        self.thrust_n = thrust_n
        self.throttle_volts = throttle_volts
        self.steering_volts = steering_volts


class SimWorld:
    """The boat and its devices; ``advance_to`` is called by the loop before each read."""

    def __init__(
        self,
        params: SimParams,
        sea: SeaStateParams,
        projection: UtmProjection,
        start_xy: tuple[float, float],
        start_psi: float,
        rng: RandomSource,
        gps_link: ByteSink,
        gyro_link: ByteSink,
        bus: can.BusABC,
        codec: ActuatorBusCodec,
        *,
        hardware: DriversConfig | None = None,
        gps_baud: int = 38400,
        gyro_protocol: str = "mavlink",
    ) -> None:
        """``hardware``: the boat's device settings (``[drivers]``: rates, the encoders' scale) the
        simulated devices are built with; ``gps_baud``: the GPS line's rate (``ports.gps.serial``)."""
        hw = hardware if hardware is not None else DriversConfig()
        self.p = params
        self.rng = rng
        self.hull = Hull(params.hull, HullState(x=start_xy[0], y=start_xy[1], psi=start_psi))
        self.throttle = ServoAxis(params.throttle_axis)
        self.steering = ServoAxis(params.steering_axis)
        self.outboard = Outboard(params.outboard, params.hull.max_thrust_n)
        self.env = Environment(sea, params.windage, params.hull.length_m, rng)
        self.gps = SimGps(params.gps, projection, rng, gps_link, rate_hz=hw.gps.rate_hz, baud=gps_baud)
        self.gyro = SimGyro(params.gyro, rng, gyro_link, gyro_protocol, rate_hz=hw.gyro.rate_hz)
        self.encoders = SimEncoderNode(
            params.encoder_node, (hw.encoders.throttle_deg_per_pulse, hw.encoders.steering_deg_per_pulse), rng, bus,
            codec, rate_hz=hw.encoders.rate_hz,
        )
        self.dac = SimDacNode(params.dac_node, bus, codec)
        self.t = 0.0
        self._volts = (0.0, 0.0)
        # First samples are due at t = 0 (+ phase); the devices already hold next_t.

    def advance_to(self, t_end: float) -> None:
        dt = self.p.physics_dt_s
        half_dt = 0.5 * dt
        self.dac.poll(self.t)
        hull, env = self.hull, self.env
        gps, gyro, enc = self.gps, self.gyro, self.encoders
        throttle, steering, outboard = self.throttle, self.steering, self.outboard
        # Current, wind and wave forces change over seconds (gusts tau ~5 s, wave periods >= 1.5 s):
        # they are evaluated once per call (one control tick) and held over the physics sub-steps.
        span = t_end - self.t
        if span > half_dt:
            current = env.step_current(span)
            st = hull.state
            tau = env.forces(span, st.psi, st.u, st.v)
        else:
            current, tau = env.current_xy, (0.0, 0.0, 0.0)
        # The sub-step loop runs five times per control tick.  A device's due time (its next_t less
        # the 1 ns tolerance, the very value its "while" compares with) changes only when it samples.
        # The calls name their objects (no bound methods kept in locals): a compiled build calls
        # those natively (docs/speed.md).
        dac = self.dac
        enc_due = enc.next_t - 1e-9
        gyro_due = gyro.next_t - 1e-9
        gps_due = gps.next_t - 1e-9
        t = self.t
        volts = self._volts
        while t + half_dt < t_end:
            volts = dac.outputs(t)
            throttle.step(dt, volts[0])
            steering.step(dt, volts[1])
            throttle_deg = throttle.theta * DEG_PER_RAD  # ServoAxis.angle_deg
            steering_deg = steering.theta * DEG_PER_RAD
            thrust = outboard.step(dt, throttle_deg)
            hull.step(dt, thrust, outboard.steer_rad(steering_deg), tau, current)
            t += dt
            self.t = t
            # "while": a device faster than the physics step still sends at its own rate.
            if t >= enc_due:
                while t >= enc.next_t - 1e-9:
                    enc.sample(t, throttle_deg, steering_deg)
                enc_due = enc.next_t - 1e-9
            if t >= gyro_due:
                while t >= gyro.next_t - 1e-9:
                    gyro.sample(t, hull.state.r)
                gyro_due = gyro.next_t - 1e-9
            if t >= gps_due:
                while t >= gps.next_t - 1e-9:
                    st = hull.state
                    vx, vy = hull.ground_velocity(current)
                    gps.sample(t, st.x, st.y, vx, vy, st.psi)
                gps_due = gps.next_t - 1e-9
        self._volts = volts

    def truth(self) -> Truth:
        st = self.hull.state
        vx, vy = self.hull.ground_velocity(self.env.current_xy)
        return Truth(
            self.t,
            st.x,
            st.y,
            st.psi,
            vx,
            vy,
            st.r,
            st.u,
            self.throttle.angle_deg,
            self.steering.angle_deg,
            self.outboard.thrust_n,
            self._volts[0],
            self._volts[1],
        )


def start_pose(
    params: SimParams, wp0: tuple[float, float], home: tuple[float, float] | None, rng: RandomSource
) -> tuple[tuple[float, float], float]:
    """Start position (home, or ``start_offset_m`` from waypoint 0) and heading (given or from the seed)."""
    if home is not None:
        start = home
    else:
        ang = rng.uniform(-math.pi, math.pi)
        start = (wp0[0] + params.start_offset_m * math.cos(ang), wp0[1] + params.start_offset_m * math.sin(ang))
    spread = math.radians(params.start_heading_spread_deg)
    jitter = rng.uniform(-spread, spread)
    if params.start_heading_deg is not None:
        return start, math.radians(params.start_heading_deg)
    toward = math.atan2(wp0[1] - start[1], wp0[0] - start[0]) if start != wp0 else 0.0
    return start, math.atan2(math.sin(toward + jitter), math.cos(toward + jitter))

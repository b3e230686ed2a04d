"""From the drivers' samples to the observers' estimates: one tick of measurement processing.

Shared by the core (``hil.core.runtime.Core``) and by the import of other tools'
recordings (``hil.record.imports``), so a fix, a GPS-compass heading, a Doppler
velocity or a gyro sample is handled the same way wherever it comes from:

* a ``GpsFix`` sets the measured X, Y (UTM, the run's fixed zone) and its time;
* a ``GpsHeading`` (HDT) and a ``GpsVelocity`` (course over ground) aid the
  heading reference (``observers.heading_reference``);
* a ``GyroSample`` is integrated into psi;
* every observer starts at the first fix (positions X, Y, psi; rates 0) and
  then steps every tick on the measurement (X, Y, psi) with each channel's
  time of last update, so the observer's measurement policy (hold / new /
  predict) sees when a value is new (Sec. 4.2, Eqs. 4-20..4-22).

With a field log the decoded measurements and the estimates are recorded
(``/gps/fix``, ``/gps/velocity``, ``/gps/heading``, ``/gyro``, ``/estimates/<name>``).
"""

from __future__ import annotations

from typing import Any, Protocol

from common.signals import GpsFix, GpsHeading, GpsVelocity, GyroSample
from hil.core.config import Config, table_4_3_channel
from hil.core.recording import Recorder, Write
from observers.common import Measurement, ObserverEstimate
from observers.heading_reference import HeadingReference
from observers.nominal_models import NOMINAL_MODELS
from observers.smo import SlidingModeObserver, SmoParams
from observers.sto import SelfTuningObserver, boat_sto


class Observer(Protocol):
    """What the core asks of an observer: the SMO, the STO (or a bench's stand-in)."""

    state: Any

    def reset(self, positions: tuple[float, ...] | None = None) -> None: ...

    def step(self, t: float, dt: float, measurement: Measurement) -> ObserverEstimate: ...

    def shift_position(self, channel: int, delta: float) -> None: ...


NEG_INF = float("-inf")


def build_smo(cfg: Config, table_4_3: bool = False) -> SlidingModeObserver:
    """The configured SMO, or (``table_4_3``) the same with Table 4-3's gains and fhat = 0."""
    c = cfg.observers.smo
    xy, psi = (table_4_3_channel(), table_4_3_channel()) if table_4_3 else (c.xy, c.psi)
    return SlidingModeObserver(
        SmoParams(
            channels=(xy, xy, psi),
            angle_channels=(False, False, True),
            measurement_policy=c.measurement_policy,
            substeps=c.substeps,
            max_update_gap_s=c.max_update_gap_s,
            nominal_model=None if table_4_3 else NOMINAL_MODELS[c.nominal_model],
        )
    )


def build_observers(cfg: Config) -> dict[str, Observer]:
    """Every observer the config runs, by name: the SMO and the STO always (the one named by
    ``observers.feed_controllers`` feeds the controllers), Table 4-3's SMO when asked."""
    observers: dict[str, Observer] = {"smo": build_smo(cfg), "sto": boat_sto(cfg.observers.sto)}
    if cfg.observers.table_4_3_alongside:
        observers["smo_table_4_3"] = build_smo(cfg, table_4_3=True)
    return observers


class Estimation:
    """The heading reference and the observers, fed one tick at a time."""

    def __init__(self, cfg: Config, log: Recorder | None = None) -> None:
        self.cfg = cfg
        self.log = log  # the property below takes the signals' writers
        self.heading = HeadingReference(cfg.observers.heading, nominal_period_s=1.0 / cfg.drivers.gyro.rate_hz)
        self.observers = build_observers(cfg)
        self.estimates: dict[str, ObserverEstimate] = {}
        self.last_fix: GpsFix | None = None
        self.started = False
        self._xy = (0.0, 0.0)
        self._xy_t = NEG_INF
        self._hdt_t = 0.0
        self._cog_t = 0.0

    @property
    def log(self) -> Recorder | None:
        return self._log

    @log.setter
    def log(self, log: Recorder | None) -> None:
        self._log = log
        self._estimate_writers: dict[str, Write] = {}
        if log is not None:
            self._write_fix = log.writer("/gps/fix")
            self._write_hdt = log.writer("/gps/heading")
            self._write_velocity = log.writer("/gps/velocity")
            self._write_gyro = log.writer("/gyro")

    def _estimate_writer(self, name: str) -> Write:
        write = self._estimate_writers.get(name)
        if write is None:
            assert self._log is not None
            write = self._estimate_writers[name] = self._log.writer(f"/estimates/{name}")
        return write

    def take_gps(self, t: float, samples: list[Any], *, at_rest: bool = False) -> list[GpsFix]:
        """This tick's GPS samples; ``at_rest``: HDT also goes into the rest window of the gyro bias.
        Returns the new fixes."""
        log, heading = self.log, self.heading
        fixes: list[GpsFix] = []
        for s in samples:
            if isinstance(s, GpsFix):
                self.last_fix = s
                self._xy, self._xy_t = (s.x, s.y), t
                fixes.append(s)
                if log is not None:
                    self._write_fix(t, s.x, s.y, s.latitude_deg, s.longitude_deg, s.fix_quality, s.satellites, s.hdop)
            elif isinstance(s, GpsHeading):
                if log is not None:
                    self._write_hdt(t, s.heading_compass_deg)
                if at_rest:
                    heading.add_rest_hdt(s)
                heading.add_hdt(s, min(0.5, t - self._hdt_t))
                self._hdt_t = t
            elif isinstance(s, GpsVelocity):
                if log is not None:
                    self._write_velocity(t, s.speed_mps, s.course_compass_deg)
                heading.add_cog(s, min(0.5, t - self._cog_t))
                self._cog_t = t
        return fixes

    def take_gyro(self, t: float, samples: list[GyroSample], *, at_rest: int = 0) -> None:
        """This tick's gyro samples; the first ``at_rest`` of them also go into the rest window of the bias."""
        heading = self.heading
        for k, g in enumerate(samples):
            if k < at_rest:
                heading.add_rest_gyro(g)
            heading.add(g)
        if self.log is not None and samples:
            self._write_gyro(t, samples[-1].yaw_rate, heading.bias, len(samples))

    def step_observers(self, t: float, period: float) -> dict[str, ObserverEstimate]:
        """Start the observers at the first fix, then step each on (X, Y, psi)."""
        heading = self.heading
        if not self.started and self.last_fix is not None:
            for obs in self.observers.values():
                obs.reset((self._xy[0], self._xy[1], heading.psi))
            self.started = True
        if self.started:
            psi_t = heading.last_t if heading.integrating else NEG_INF
            meas = Measurement((self._xy[0], self._xy[1], heading.psi), (self._xy_t, self._xy_t, psi_t))
            for name, obs in self.observers.items():
                est = obs.step(t, period, meas)
                self.estimates[name] = est
                if self.log is not None:
                    self._estimate_writer(name)(t, est.positions, est.rates)
        return self.estimates

    def set_observer_config(self, cfg: Config) -> None:
        """Other observer gains (the operator's ``param`` event, at rest): each observer rebuilt from
        ``cfg`` keeps its state where the state's shape allows it (else restarts from its estimate)."""
        old = self.observers
        new = build_observers(cfg)
        for name, obs in new.items():
            before = old.get(name)
            if before is None:
                continue
            if _same_shape(before.state, obs.state):
                obs.state = before.state
            elif self.started:
                obs.reset(tuple(before.state.positions))
        self.cfg = cfg
        self.observers = new

    def set_initial_heading(self, psi0: float) -> None:
        """The constant of integration of psi (the initial-heading leg's fit, or a reference), into the
        heading reference and every observer's psi."""
        self.heading.set_initial_heading(psi0)
        for obs in self.observers.values():
            obs.shift_position(2, psi0)


def _same_shape(a: Any, b: Any) -> bool:
    """Two observer states of one type whose tuples have the same lengths, field by field."""
    if type(a) is not type(b):
        return False
    for name in a._fields:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, tuple) and (not isinstance(y, tuple) or len(x) != len(y)
                                     or any(isinstance(u, tuple) and len(u) != len(v) for u, v in zip(x, y))):
            return False
    return True

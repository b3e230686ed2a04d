"""Encoder and servo-amplifier drivers on the actuator CAN bus (python-can).

``EncoderDriver`` reads ENCODER_COUNTS frames and publishes ``EncoderAngles``;
frames with other IDs are ignored and counted; error frames and undecodable
frames (remote, CAN FD, shorter or longer than the DBC's 7 bytes) are counted by
reason and never produce a sample.  Frames skipped in the
sequence are counted ``lost_frames``; a late or repeated frame (a step back of up
to 127 in the 8-bit sequence, or none) is refused, ``out_of_order`` or
``duplicate_frame``, while the encoders are fresh (a frame taken within
``stale_after_s``); after a longer silence the next frame is taken whatever its
sequence (``drivers.can_codec.EncoderAngleTracker``).  With an ``EncoderZero`` it says where the
zero came from and keeps the state file that lets a restarted core keep it (``drivers.encoder_zero``).

``ServoDriver`` sends one DAC_COMMAND per tick (it is also the DAC node's
watchdog heartbeat), clamped to +-10 V with an optional slew limit, and sends 0 V
on ``safe()`` and on ``close()``.  The DAC node answers each command it accepts
with DAC_STATUS (the sequence it acknowledges, its watchdog, the hardware e-stop
input line); the encoder driver, which reads the shared bus, hands those frames
to ``ServoDriver.take_status`` (one that does not decode is counted
``status_<reason>``: ``status_fd_frame``, ``status_short_frame``...), and ``ack_age`` tells how long ago the node last
acknowledged one of the recent commands (the ``dac_silent`` failsafe).  The servo's health says
the same: its age and its state (``ok``, ``stale`` after ``stale_after_s``, ``connecting`` before
the first acknowledgement) are the node's last acknowledgement's, not the last command sent, so a
dead or stopped node shows stale however well the commands go out; ``accepted`` counts the
commands sent.

Faults never leave either driver.  A bus that raises is counted (``bus_error``;
``garbled`` for a line the interface could not parse, which python-can's slcan
raises as ``ValueError``; ``send_failed``) and shown in ``health.error``.  On a
``drivers.can_link.ReconnectingCanBus`` the health also mirrors the bus: state
``error`` with the bus's reason while it is down (``recv`` gives nothing and
``send`` fails until it reconnects), and the bus's fault counters (``open_failed``,
``bus_error``, ``garbled``, ``bus_off``, ``error_passive``) among the rejects.  When
the commands stop reaching the DAC node (bus down, loop dead) the node's own
200 ms watchdog zeroes the outputs.
"""

from __future__ import annotations

import math

import can

from collections.abc import Callable

from drivers.can_codec import ActuatorBusCodec, CanDecodeError, DacStatus, EncoderAngleTracker
from drivers.encoder_zero import EncoderZero
from drivers.ports import Health, PortBase
from common.signals import EncoderAngles, ServoCommand

MAX_FRAMES_PER_READ = 256


class EncoderDriver(PortBase):
    """Throttle-arm and steering-wheel angles from the encoder node's frames."""

    def __init__(
        self,
        bus: can.BusABC,
        codec: ActuatorBusCodec,
        tracker: EncoderAngleTracker,
        stale_after_s: float = 0.1,
        on_status: Callable[[float, can.Message], None] | None = None,
        zero: EncoderZero | None = None,
    ) -> None:
        super().__init__()
        self.bus, self.codec, self.tracker = bus, codec, tracker
        self.zero = zero  # says where the zero came from and keeps it for the next core (None: neither)
        self.health = Health("encoders", stale_after_s)
        self.other_frames = 0
        self.latest: EncoderAngles | None = None
        self.on_status = on_status  # DAC_STATUS frames go there (ServoDriver.take_status)

    def read(self, t: float) -> list[EncoderAngles]:
        out: list[EncoderAngles] = []
        # Read every tick (three frames a tick in the simulation): lookups hoisted out of the loop.
        bus, codec, tracker, health = self.bus, self.codec, self.tracker, self.health
        recv = bus.recv
        encoder_id, status_id = codec.encoder_id, codec.status_id
        for _ in range(MAX_FRAMES_PER_READ):
            try:
                msg = recv(0.0)
            except Exception as exc:  # noqa: BLE001 - nothing a bus raises may stop the loop
                health.reject("garbled" if isinstance(exc, (ValueError, IndexError)) else "bus_error")
                health.error = f"{type(exc).__name__}: {exc}"
                break
            if msg is None:
                break
            if msg.is_error_frame:
                health.reject("error_frame")
                continue
            if msg.arbitration_id != encoder_id or msg.is_extended_id:
                if msg.arbitration_id == status_id and not msg.is_extended_id and self.on_status:
                    self.on_status(t, msg)
                else:
                    self.other_frames += 1
                continue
            try:
                counts = codec.decode_encoder_counts(msg)
            except CanDecodeError as exc:
                health.reject(exc.reason)
                continue
            except Exception:  # cantools may raise its own errors on garbled payloads
                health.reject("malformed")
                continue
            lost_before = tracker.lost_frames
            # In sequence while the encoders are fresh: a step back is a late frame, not 255 lost.
            angles = tracker.update(counts, health.age(t) <= health.stale_after_s)
            if angles is None:
                health.reject(tracker.refusal)  # out_of_order, duplicate_frame
                continue
            throttle_deg, steering_deg = angles
            if tracker.lost_frames != lost_before:
                health.reject("lost_frames", tracker.lost_frames - lost_before)
            health.good(t)
            health.error = None
            out.append(EncoderAngles(t, throttle_deg, steering_deg, counts.sequence))
        if out:
            latest = self.latest = out[-1]
            if self.zero is not None:
                self.zero.note(t, tracker, (latest.throttle_deg, latest.steering_deg))
        self._sync_transport(bus)
        health.update(t)
        return out

    def _close(self) -> None:
        if self.zero is not None:
            self.zero.write(self.tracker)  # the latest counts, for the next core


class ServoDriver(PortBase):
    """Servo-amplifier commands as DAC_COMMAND frames."""

    def __init__(
        self,
        bus: can.BusABC,
        codec: ActuatorBusCodec,
        slew_limit_v_per_s: float | None = None,
        stale_after_s: float = 0.1,
    ) -> None:
        super().__init__()
        self.bus, self.codec = bus, codec
        self.slew_limit = slew_limit_v_per_s
        self.health = Health("servo", stale_after_s)
        self.sequence = 0
        self.last_sent = ServoCommand.zero()
        self._last_t: float | None = None
        # The last DAC_STATUS as its fields (DacStatus order); ``last_status`` makes the DacStatus of them.
        self._status_fields: tuple[float, float, int, bool, bool] | None = None
        self.last_ack_t: float | None = None
        self.status_rejected = 0

    def _slew(self, t: float, target: float, previous: float) -> float:
        if self.slew_limit is None or self._last_t is None:
            return target
        step = self.slew_limit * max(0.0, t - self._last_t)
        return max(previous - step, min(previous + step, target))

    def write(self, t: float, command: ServoCommand, enable: bool = True) -> None:
        codec, last = self.codec, self.last_sent
        tv = codec.clamp_volts(command.throttle_volts)
        sv = codec.clamp_volts(command.steering_volts)
        if self.slew_limit is not None:
            tv = self._slew(t, tv, last.throttle_volts)
            sv = self._slew(t, sv, last.steering_volts)
        self.sequence = sequence = (self.sequence + 1) % 256
        msg = codec.encode_dac_command_fields(tv, sv, sequence, enable, timestamp=t)  # a DacCommand's fields
        health = self.health
        try:
            self.bus.send(msg)
        except Exception as exc:  # noqa: BLE001 - CanError, or whatever a failing interface raises
            health.reject("send_failed")
            self._sync_transport(self.bus)
            if health.error is None:  # the bus is up (or reports nothing): say what failed
                health.error = f"{type(exc).__name__}: {exc}"
            return
        health.accepted += 1  # sent; the age is the node's acknowledgement's (take_status)
        health.error = None
        self._sync_transport(self.bus)
        self.last_sent = ServoCommand(tv, sv)
        self._last_t = t

    # A status acknowledging one of the last ACK_WINDOW commands counts; an older one is stale.
    ACK_WINDOW = 16

    def take_status(self, t: float, msg: can.Message) -> None:
        """A DAC_STATUS frame from the node (read at ``t`` by the encoder driver)."""
        try:
            fields = self.codec.decode_dac_status_fields(msg)
        except CanDecodeError as exc:  # status_short_frame, status_fd_frame...
            self.status_rejected += 1
            self.health.reject(f"status_{exc.reason}")
            return
        except Exception:  # noqa: BLE001 - cantools' own on a garbled payload
            self.status_rejected += 1
            self.health.reject("status_malformed")
            return
        self._status_fields = fields
        if (self.sequence - fields[2]) % 256 < self.ACK_WINDOW:  # fields[2]: acked_sequence
            self.last_ack_t = t
            self.health.last_good_t = t  # the health's age and state: the node's, not the sending's

    @property
    def last_status(self) -> DacStatus | None:
        """The DAC node's last status frame (None before the first), as a DacStatus."""
        fields = self._status_fields
        return None if fields is None else DacStatus(*fields)

    def ack_age(self, t: float) -> float:
        """Seconds since the DAC node last acknowledged a recent command (inf: never)."""
        return math.inf if self.last_ack_t is None else t - self.last_ack_t

    @property
    def estop_input(self) -> bool:
        """The hardware e-stop line, as the DAC node last reported it."""
        fields = self._status_fields
        return fields is not None and fields[4]  # DacStatus.estop_input

    def safe(self, t: float) -> None:
        """0 V on both axes, immediately (no slew limit: zero torque is the safe command)."""
        self._last_t = None
        self.write(t if math.isfinite(t) else 0.0, ServoCommand.zero(), enable=False)

    def _close(self) -> None:
        self.safe(self._last_t or 0.0)

"""The signals' CDR writers and decoders, generated from ``hil.core.recording.SIGNALS``.

Written by ``python -m hil.record.codecs`` (``SignalCodec.writer_source`` and
``decoder_source`` in a module of its own, so that ``make install`` compiles them with the
loop); ``tests/test_log_encoding.py`` checks that it is current.  ``hil.record.codecs`` uses a
function here only for the layout it was generated for (``WRITERS``/``DECODERS``: the layout,
the factory).  Do not edit: change ``SIGNALS`` and run the command again.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

from hil.record.codecs import CDR_LE, INT32_NULL, NAN, to_float32


_TICK_SPEC = (
    ('t', 'f64'),
    ('period', 'f64'),
    ('late_s', 'f64'),
    ('operator_age_s', 'f64?'),
    ('geofence_breach', 'bool'),
)
_TICK_FRAME = struct.Struct('<HqI4sdddd?')
_TICK_FIXED = struct.Struct('<dddd?')


def tick_writer(log: Any, buf: bytearray, channel: int) -> Callable[..., None]:
    pack = _TICK_FRAME.pack
    extend = buf.extend

    def write(t: float, period: Any, late_s: Any, operator_age_s: Any, geofence_breach: Any) -> None:
        if t >= log.next_chunk_t:
            log.chunk_boundary(t)
        log.queued += 1
        try:
            frame = pack(
                channel,
                round(t * 1e9),
                37,
                CDR_LE,
                t,
                period,
                late_s,
                NAN if operator_age_s is None else operator_age_s,
                geofence_breach,
            )
        except (struct.error, TypeError, ValueError, AttributeError, OverflowError) as exc:
            log.unencodable('/tick', exc)
            return
        extend(frame)
    return write


def tick_decoder() -> Callable[[Any], dict[str, Any]]:
    unpack_from = _TICK_FIXED.unpack_from

    def decode(data: Any) -> dict[str, Any]:
        if data[:4] != CDR_LE:
            raise ValueError('/tick: not little-endian CDR')
        v0, v1, v2, v3, v4, = unpack_from(data, 4)
        return {
            't': v0,
            'period': v1,
            'late_s': v2,
            'operator_age_s': None if v3 != v3 else v3,
            'geofence_breach': v4,
        }
    return decode


_RAW_GPS_SPEC = (
    ('t', 'f64'),
    ('data', 'bytes'),
)
_RAW_GPS_FRAME = struct.Struct('<HqI4sdI')
_RAW_GPS_FIXED = struct.Struct('<dI')


def raw_gps_writer(log: Any, buf: bytearray, channel: int) -> Callable[..., None]:
    pack = _RAW_GPS_FRAME.pack
    extend = buf.extend

    def write(t: float, data: Any) -> None:
        if t >= log.next_chunk_t:
            log.chunk_boundary(t)
        log.queued += 1
        try:
            tail = data if type(data) is bytes else memoryview(data).tobytes()
            n = len(tail)
            frame = pack(channel, round(t * 1e9), 16 + n, CDR_LE, t, n)
        except (struct.error, TypeError, ValueError, AttributeError, OverflowError) as exc:
            log.unencodable('/raw/gps', exc)
            return
        extend(frame)
        extend(tail)
    return write


def raw_gps_decoder() -> Callable[[Any], dict[str, Any]]:
    unpack_from = _RAW_GPS_FIXED.unpack_from

    def decode(data: Any) -> dict[str, Any]:
        if data[:4] != CDR_LE:
            raise ValueError('/raw/gps: not little-endian CDR')
        v0, v1, = unpack_from(data, 4)
        tail = data[16:16 + v1]
        if len(tail) != v1:
            raise ValueError('/raw/gps: message cut short')
        return {'t': v0, 'data': bytes(tail)}
    return decode


_RAW_GYRO_SPEC = (
    ('t', 'f64'),
    ('data', 'bytes'),
)
_RAW_GYRO_FRAME = struct.Struct('<HqI4sdI')
_RAW_GYRO_FIXED = struct.Struct('<dI')


def raw_gyro_writer(log: Any, buf: bytearray, channel: int) -> Callable[..., None]:
    pack = _RAW_GYRO_FRAME.pack
    extend = buf.extend

    def write(t: float, data: Any) -> None:
        if t >= log.next_chunk_t:
            log.chunk_boundary(t)
        log.queued += 1
        try:
            tail = data if type(data) is bytes else memoryview(data).tobytes()
            n = len(tail)
            frame = pack(channel, round(t * 1e9), 16 + n, CDR_LE, t, n)
        except (struct.error, TypeError, ValueError, AttributeError, OverflowError) as exc:
            log.unencodable('/raw/gyro', exc)
            return
        extend(frame)
        extend(tail)
    return write


def raw_gyro_decoder() -> Callable[[Any], dict[str, Any]]:
    unpack_from = _RAW_GYRO_FIXED.unpack_from

    def decode(data: Any) -> dict[str, Any]:
        if data[:4] != CDR_LE:
            raise ValueError('/raw/gyro: not little-endian CDR')
        v0, v1, = unpack_from(data, 4)
        tail = data[16:16 + v1]
        if len(tail) != v1:
            raise ValueError('/raw/gyro: message cut short')
        return {'t': v0, 'data': bytes(tail)}
    return decode


_RAW_CAN_SPEC = (
    ('t', 'f64'),
    ('timestamp', 'f64'),
    ('id', 'u32'),
    ('direction', 'rx|tx'),
    ('extended', 'bool'),
    ('remote', 'bool'),
    ('error', 'bool'),
    ('dlc', 'u32'),
    ('data', 'bytes'),
)
_RAW_CAN_FRAME = struct.Struct('<HqI4sddIB???II')
_RAW_CAN_FIXED = struct.Struct('<ddIB???II')


def raw_can_writer(log: Any, buf: bytearray, channel: int) -> Callable[..., None]:
    pack = _RAW_CAN_FRAME.pack
    extend = buf.extend

    def write(
        t: float,
        timestamp: Any,
        id: Any,
        direction: Any,
        extended: Any,
        remote: Any,
        error: Any,
        dlc: Any,
        data: Any,
    ) -> None:
        if t >= log.next_chunk_t:
            log.chunk_boundary(t)
        log.queued += 1
        try:
            tail = data if type(data) is bytes else memoryview(data).tobytes()
            n = len(tail)
            frame = pack(
                channel,
                round(t * 1e9),
                36 + n,
                CDR_LE,
                t,
                timestamp,
                id,
                (direction == 'tx'),
                extended,
                remote,
                error,
                dlc,
                n,
            )
        except (struct.error, TypeError, ValueError, AttributeError, OverflowError) as exc:
            log.unencodable('/raw/can', exc)
            return
        extend(frame)
        extend(tail)
    return write


def raw_can_decoder() -> Callable[[Any], dict[str, Any]]:
    unpack_from = _RAW_CAN_FIXED.unpack_from

    def decode(data: Any) -> dict[str, Any]:
        if data[:4] != CDR_LE:
            raise ValueError('/raw/can: not little-endian CDR')
        v0, v1, v2, v3, v4, v5, v6, v7, v8, = unpack_from(data, 4)
        tail = data[36:36 + v8]
        if len(tail) != v8:
            raise ValueError('/raw/can: message cut short')
        return {
            't': v0,
            'timestamp': v1,
            'id': v2,
            'direction': 'tx' if v3 else 'rx',
            'extended': v4,
            'remote': v5,
            'error': v6,
            'dlc': v7,
            'data': bytes(tail),
        }
    return decode


_RAW_GCS_SPEC = (
    ('t', 'f64'),
    ('link', 'u32'),
    ('direction', 'rx|tx'),
    ('data', 'bytes'),
)
_RAW_GCS_FRAME = struct.Struct('<HqI4sdIB3xI')
_RAW_GCS_FIXED = struct.Struct('<dIB3xI')


def raw_gcs_writer(log: Any, buf: bytearray, channel: int) -> Callable[..., None]:
    pack = _RAW_GCS_FRAME.pack
    extend = buf.extend

    def write(t: float, link: Any, direction: Any, data: Any) -> None:
        if t >= log.next_chunk_t:
            log.chunk_boundary(t)
        log.queued += 1
        try:
            tail = data if type(data) is bytes else memoryview(data).tobytes()
            n = len(tail)
            frame = pack(channel, round(t * 1e9), 24 + n, CDR_LE, t, link, (direction == 'tx'), n)
        except (struct.error, TypeError, ValueError, AttributeError, OverflowError) as exc:
            log.unencodable('/raw/gcs', exc)
            return
        extend(frame)
        extend(tail)
    return write


def raw_gcs_decoder() -> Callable[[Any], dict[str, Any]]:
    unpack_from = _RAW_GCS_FIXED.unpack_from

    def decode(data: Any) -> dict[str, Any]:
        if data[:4] != CDR_LE:
            raise ValueError('/raw/gcs: not little-endian CDR')
        v0, v1, v2, v3, = unpack_from(data, 4)
        tail = data[24:24 + v3]
        if len(tail) != v3:
            raise ValueError('/raw/gcs: message cut short')
        return {'t': v0, 'link': v1, 'direction': 'tx' if v2 else 'rx', 'data': bytes(tail)}
    return decode


_GPS_FIX_SPEC = (
    ('t', 'f64'),
    ('x', 'f64'),
    ('y', 'f64'),
    ('lat', 'f64'),
    ('lon', 'f64'),
    ('quality', 'i32'),
    ('satellites', 'i32?'),
    ('hdop', 'f64?'),
)
_GPS_FIX_FRAME = struct.Struct('<HqI4sdddddiid')
_GPS_FIX_FIXED = struct.Struct('<dddddiid')


def gps_fix_writer(log: Any, buf: bytearray, channel: int) -> Callable[..., None]:
    pack = _GPS_FIX_FRAME.pack
    extend = buf.extend

    def write(t: float, x: Any, y: Any, lat: Any, lon: Any, quality: Any, satellites: Any, hdop: Any) -> None:
        if t >= log.next_chunk_t:
            log.chunk_boundary(t)
        log.queued += 1
        try:
            frame = pack(
                channel,
                round(t * 1e9),
                60,
                CDR_LE,
                t,
                x,
                y,
                lat,
                lon,
                quality,
                INT32_NULL if satellites is None else satellites,
                NAN if hdop is None else hdop,
            )
        except (struct.error, TypeError, ValueError, AttributeError, OverflowError) as exc:
            log.unencodable('/gps/fix', exc)
            return
        extend(frame)
    return write


def gps_fix_decoder() -> Callable[[Any], dict[str, Any]]:
    unpack_from = _GPS_FIX_FIXED.unpack_from

    def decode(data: Any) -> dict[str, Any]:
        if data[:4] != CDR_LE:
            raise ValueError('/gps/fix: not little-endian CDR')
        v0, v1, v2, v3, v4, v5, v6, v7, = unpack_from(data, 4)
        return {
            't': v0,
            'x': v1,
            'y': v2,
            'lat': v3,
            'lon': v4,
            'quality': v5,
            'satellites': None if v6 == INT32_NULL else v6,
            'hdop': None if v7 != v7 else v7,
        }
    return decode


_GPS_VELOCITY_SPEC = (
    ('t', 'f64'),
    ('speed_mps', 'f64'),
    ('course_compass_deg', 'f64?'),
)
_GPS_VELOCITY_FRAME = struct.Struct('<HqI4sddd')
_GPS_VELOCITY_FIXED = struct.Struct('<ddd')


def gps_velocity_writer(log: Any, buf: bytearray, channel: int) -> Callable[..., None]:
    pack = _GPS_VELOCITY_FRAME.pack
    extend = buf.extend

    def write(t: float, speed_mps: Any, course_compass_deg: Any) -> None:
        if t >= log.next_chunk_t:
            log.chunk_boundary(t)
        log.queued += 1
        try:
            frame = pack(
                channel,
                round(t * 1e9),
                28,
                CDR_LE,
                t,
                speed_mps,
                NAN if course_compass_deg is None else course_compass_deg,
            )
        except (struct.error, TypeError, ValueError, AttributeError, OverflowError) as exc:
            log.unencodable('/gps/velocity', exc)
            return
        extend(frame)
    return write


def gps_velocity_decoder() -> Callable[[Any], dict[str, Any]]:
    unpack_from = _GPS_VELOCITY_FIXED.unpack_from

    def decode(data: Any) -> dict[str, Any]:
        if data[:4] != CDR_LE:
            raise ValueError('/gps/velocity: not little-endian CDR')
        v0, v1, v2, = unpack_from(data, 4)
        return {'t': v0, 'speed_mps': v1, 'course_compass_deg': None if v2 != v2 else v2}
    return decode


_GPS_HEADING_SPEC = (
    ('t', 'f64'),
    ('heading_compass_deg', 'f64'),
)
_GPS_HEADING_FRAME = struct.Struct('<HqI4sdd')
_GPS_HEADING_FIXED = struct.Struct('<dd')


def gps_heading_writer(log: Any, buf: bytearray, channel: int) -> Callable[..., None]:
    pack = _GPS_HEADING_FRAME.pack
    extend = buf.extend

    def write(t: float, heading_compass_deg: Any) -> None:
        if t >= log.next_chunk_t:
            log.chunk_boundary(t)
        log.queued += 1
        try:
            frame = pack(channel, round(t * 1e9), 20, CDR_LE, t, heading_compass_deg)
        except (struct.error, TypeError, ValueError, AttributeError, OverflowError) as exc:
            log.unencodable('/gps/heading', exc)
            return
        extend(frame)
    return write


def gps_heading_decoder() -> Callable[[Any], dict[str, Any]]:
    unpack_from = _GPS_HEADING_FIXED.unpack_from

    def decode(data: Any) -> dict[str, Any]:
        if data[:4] != CDR_LE:
            raise ValueError('/gps/heading: not little-endian CDR')
        v0, v1, = unpack_from(data, 4)
        return {'t': v0, 'heading_compass_deg': v1}
    return decode


_GYRO_SPEC = (
    ('t', 'f64'),
    ('yaw_rate', 'f32'),
    ('bias', 'f32'),
    ('samples', 'u32'),
)
_GYRO_FRAME = struct.Struct('<HqI4sdffI')
_GYRO_FIXED = struct.Struct('<dffI')


def gyro_writer(log: Any, buf: bytearray, channel: int) -> Callable[..., None]:
    pack = _GYRO_FRAME.pack
    extend = buf.extend

    def write(t: float, yaw_rate: Any, bias: Any, samples: Any) -> None:
        if t >= log.next_chunk_t:
            log.chunk_boundary(t)
        log.queued += 1
        try:
            frame = pack(channel, round(t * 1e9), 24, CDR_LE, t, yaw_rate, bias, samples)
        except (struct.error, TypeError, ValueError, AttributeError, OverflowError) as exc:
            try:
                frame = pack(
                    channel,
                    round(t * 1e9),
                    24,
                    CDR_LE,
                    t,
                    to_float32(yaw_rate),
                    to_float32(bias),
                    samples,
                )
            except (struct.error, TypeError, ValueError, AttributeError, OverflowError):
                log.unencodable('/gyro', exc)
                return
        extend(frame)
    return write


def gyro_decoder() -> Callable[[Any], dict[str, Any]]:
    unpack_from = _GYRO_FIXED.unpack_from

    def decode(data: Any) -> dict[str, Any]:
        if data[:4] != CDR_LE:
            raise ValueError('/gyro: not little-endian CDR')
        v0, v1, v2, v3, = unpack_from(data, 4)
        return {'t': v0, 'yaw_rate': v1, 'bias': v2, 'samples': v3}
    return decode


_ESTIMATES_SPEC = (
    ('t', 'f64'),
    ('positions', 'vec3'),
    ('rates', 'vec3f'),
)
_ESTIMATES_FRAME = struct.Struct('<HqI4sd3d3f')
_ESTIMATES_FIXED = struct.Struct('<d3d3f')


def estimates_writer(log: Any, buf: bytearray, channel: int) -> Callable[..., None]:
    pack = _ESTIMATES_FRAME.pack
    extend = buf.extend

    def write(t: float, positions: Any, rates: Any) -> None:
        if t >= log.next_chunk_t:
            log.chunk_boundary(t)
        log.queued += 1
        try:
            frame = pack(channel, round(t * 1e9), 48, CDR_LE, t, *positions, *rates)
        except (struct.error, TypeError, ValueError, AttributeError, OverflowError) as exc:
            try:
                frame = pack(channel, round(t * 1e9), 48, CDR_LE, t, *positions, *map(to_float32, rates))
            except (struct.error, TypeError, ValueError, AttributeError, OverflowError):
                log.unencodable('/estimates', exc)
                return
        extend(frame)
    return write


def estimates_decoder() -> Callable[[Any], dict[str, Any]]:
    unpack_from = _ESTIMATES_FIXED.unpack_from

    def decode(data: Any) -> dict[str, Any]:
        if data[:4] != CDR_LE:
            raise ValueError('/estimates: not little-endian CDR')
        v0, v1, v2, v3, v4, v5, v6, = unpack_from(data, 4)
        return {'t': v0, 'positions': [v1, v2, v3], 'rates': [v4, v5, v6]}
    return decode


_CONTROL_SPEC = (
    ('t', 'f64'),
    ('throttle_volts', 'f32'),
    ('steering_volts', 'f32'),
    ('throttle_deg', 'f32?'),
    ('steering_deg', 'f32?'),
    ('throttle_setpoint_deg', 'f32?'),
    ('steering_setpoint_deg', 'f32?'),
    ('psi_d', 'f32?'),
    ('speed', 'f32?'),
    ('speed_d', 'f32?'),
    ('los_psi_d', 'f32?'),
    ('cross_track_m', 'f32?'),
    ('along_track_m', 'f32?'),
    ('segment', 'i32?'),
    ('guidance_complete', 'bool?'),
    ('crab', 'f32?'),
    ('drift_east_mps', 'f32?'),
    ('drift_north_mps', 'f32?'),
    ('psi_rel', 'f32'),
    ('psi_known', 'bool'),
    ('initial_heading_applied', 'bool'),
    ('state', 'str'),
)
_CONTROL_FRAME = struct.Struct('<HqI4sdffffffffffffib3xffff??2xI')
_CONTROL_FIXED = struct.Struct('<dffffffffffffib3xffff??2xI')


def control_writer(log: Any, buf: bytearray, channel: int) -> Callable[..., None]:
    pack = _CONTROL_FRAME.pack
    extend = buf.extend

    def write(
        t: float,
        throttle_volts: Any,
        steering_volts: Any,
        throttle_deg: Any,
        steering_deg: Any,
        throttle_setpoint_deg: Any,
        steering_setpoint_deg: Any,
        psi_d: Any,
        speed: Any,
        speed_d: Any,
        los_psi_d: Any,
        cross_track_m: Any,
        along_track_m: Any,
        segment: Any,
        guidance_complete: Any,
        crab: Any,
        drift_east_mps: Any,
        drift_north_mps: Any,
        psi_rel: Any,
        psi_known: Any,
        initial_heading_applied: Any,
        state: Any,
    ) -> None:
        if t >= log.next_chunk_t:
            log.chunk_boundary(t)
        log.queued += 1
        try:
            tail = state.encode() + b'\0'
            n = len(tail)
            frame = pack(
                channel,
                round(t * 1e9),
                92 + n,
                CDR_LE,
                t,
                throttle_volts,
                steering_volts,
                NAN if throttle_deg is None else throttle_deg,
                NAN if steering_deg is None else steering_deg,
                NAN if throttle_setpoint_deg is None else throttle_setpoint_deg,
                NAN if steering_setpoint_deg is None else steering_setpoint_deg,
                NAN if psi_d is None else psi_d,
                NAN if speed is None else speed,
                NAN if speed_d is None else speed_d,
                NAN if los_psi_d is None else los_psi_d,
                NAN if cross_track_m is None else cross_track_m,
                NAN if along_track_m is None else along_track_m,
                INT32_NULL if segment is None else segment,
                -1 if guidance_complete is None else guidance_complete,
                NAN if crab is None else crab,
                NAN if drift_east_mps is None else drift_east_mps,
                NAN if drift_north_mps is None else drift_north_mps,
                psi_rel,
                psi_known,
                initial_heading_applied,
                n,
            )
        except (struct.error, TypeError, ValueError, AttributeError, OverflowError) as exc:
            try:
                tail = state.encode() + b'\0'
                n = len(tail)
                frame = pack(
                    channel,
                    round(t * 1e9),
                    92 + n,
                    CDR_LE,
                    t,
                    to_float32(throttle_volts),
                    to_float32(steering_volts),
                    to_float32(NAN if throttle_deg is None else throttle_deg),
                    to_float32(NAN if steering_deg is None else steering_deg),
                    to_float32(NAN if throttle_setpoint_deg is None else throttle_setpoint_deg),
                    to_float32(NAN if steering_setpoint_deg is None else steering_setpoint_deg),
                    to_float32(NAN if psi_d is None else psi_d),
                    to_float32(NAN if speed is None else speed),
                    to_float32(NAN if speed_d is None else speed_d),
                    to_float32(NAN if los_psi_d is None else los_psi_d),
                    to_float32(NAN if cross_track_m is None else cross_track_m),
                    to_float32(NAN if along_track_m is None else along_track_m),
                    INT32_NULL if segment is None else segment,
                    -1 if guidance_complete is None else guidance_complete,
                    to_float32(NAN if crab is None else crab),
                    to_float32(NAN if drift_east_mps is None else drift_east_mps),
                    to_float32(NAN if drift_north_mps is None else drift_north_mps),
                    to_float32(psi_rel),
                    psi_known,
                    initial_heading_applied,
                    n,
                )
            except (struct.error, TypeError, ValueError, AttributeError, OverflowError):
                log.unencodable('/control', exc)
                return
        extend(frame)
        extend(tail)
    return write


def control_decoder() -> Callable[[Any], dict[str, Any]]:
    unpack_from = _CONTROL_FIXED.unpack_from

    def decode(data: Any) -> dict[str, Any]:
        if data[:4] != CDR_LE:
            raise ValueError('/control: not little-endian CDR')
        v0, v1, v2, v3, v4, v5, v6, v7, v8, v9, v10, v11, v12, v13, v14, v15, v16, v17, v18, v19, v20, v21, = unpack_from(data, 4)
        tail = data[92:92 + v21]
        if len(tail) != v21:
            raise ValueError('/control: message cut short')
        return {
            't': v0,
            'throttle_volts': v1,
            'steering_volts': v2,
            'throttle_deg': None if v3 != v3 else v3,
            'steering_deg': None if v4 != v4 else v4,
            'throttle_setpoint_deg': None if v5 != v5 else v5,
            'steering_setpoint_deg': None if v6 != v6 else v6,
            'psi_d': None if v7 != v7 else v7,
            'speed': None if v8 != v8 else v8,
            'speed_d': None if v9 != v9 else v9,
            'los_psi_d': None if v10 != v10 else v10,
            'cross_track_m': None if v11 != v11 else v11,
            'along_track_m': None if v12 != v12 else v12,
            'segment': None if v13 == INT32_NULL else v13,
            'guidance_complete': None if v14 < 0 else v14 == 1,
            'crab': None if v15 != v15 else v15,
            'drift_east_mps': None if v16 != v16 else v16,
            'drift_north_mps': None if v17 != v17 else v17,
            'psi_rel': v18,
            'psi_known': v19,
            'initial_heading_applied': v20,
            'state': bytes(tail[:-1]).decode(),
        }
    return decode


_TRUTH_SPEC = (
    ('t', 'f64'),
    ('x', 'f64'),
    ('y', 'f64'),
    ('psi', 'f32'),
    ('vx', 'f32'),
    ('vy', 'f32'),
    ('r', 'f32'),
    ('throttle_deg', 'f32'),
    ('steering_deg', 'f32'),
)
_TRUTH_FRAME = struct.Struct('<HqI4sdddffffff')
_TRUTH_FIXED = struct.Struct('<dddffffff')


def truth_writer(log: Any, buf: bytearray, channel: int) -> Callable[..., None]:
    pack = _TRUTH_FRAME.pack
    extend = buf.extend

    def write(
        t: float,
        x: Any,
        y: Any,
        psi: Any,
        vx: Any,
        vy: Any,
        r: Any,
        throttle_deg: Any,
        steering_deg: Any,
    ) -> None:
        if t >= log.next_chunk_t:
            log.chunk_boundary(t)
        log.queued += 1
        try:
            frame = pack(
                channel,
                round(t * 1e9),
                52,
                CDR_LE,
                t,
                x,
                y,
                psi,
                vx,
                vy,
                r,
                throttle_deg,
                steering_deg,
            )
        except (struct.error, TypeError, ValueError, AttributeError, OverflowError) as exc:
            try:
                frame = pack(
                    channel,
                    round(t * 1e9),
                    52,
                    CDR_LE,
                    t,
                    x,
                    y,
                    to_float32(psi),
                    to_float32(vx),
                    to_float32(vy),
                    to_float32(r),
                    to_float32(throttle_deg),
                    to_float32(steering_deg),
                )
            except (struct.error, TypeError, ValueError, AttributeError, OverflowError):
                log.unencodable('/truth', exc)
                return
        extend(frame)
    return write


def truth_decoder() -> Callable[[Any], dict[str, Any]]:
    unpack_from = _TRUTH_FIXED.unpack_from

    def decode(data: Any) -> dict[str, Any]:
        if data[:4] != CDR_LE:
            raise ValueError('/truth: not little-endian CDR')
        v0, v1, v2, v3, v4, v5, v6, v7, v8, = unpack_from(data, 4)
        return {
            't': v0,
            'x': v1,
            'y': v2,
            'psi': v3,
            'vx': v4,
            'vy': v5,
            'r': v6,
            'throttle_deg': v7,
            'steering_deg': v8,
        }
    return decode


WRITERS: dict[str, tuple[tuple[tuple[str, str], ...], Callable[..., Any]]] = {
    '/tick': (_TICK_SPEC, tick_writer),
    '/raw/gps': (_RAW_GPS_SPEC, raw_gps_writer),
    '/raw/gyro': (_RAW_GYRO_SPEC, raw_gyro_writer),
    '/raw/can': (_RAW_CAN_SPEC, raw_can_writer),
    '/raw/gcs': (_RAW_GCS_SPEC, raw_gcs_writer),
    '/gps/fix': (_GPS_FIX_SPEC, gps_fix_writer),
    '/gps/velocity': (_GPS_VELOCITY_SPEC, gps_velocity_writer),
    '/gps/heading': (_GPS_HEADING_SPEC, gps_heading_writer),
    '/gyro': (_GYRO_SPEC, gyro_writer),
    '/estimates': (_ESTIMATES_SPEC, estimates_writer),
    '/control': (_CONTROL_SPEC, control_writer),
    '/truth': (_TRUTH_SPEC, truth_writer),
}
DECODERS: dict[str, tuple[tuple[tuple[str, str], ...], Callable[..., Any]]] = {
    '/tick': (_TICK_SPEC, tick_decoder),
    '/raw/gps': (_RAW_GPS_SPEC, raw_gps_decoder),
    '/raw/gyro': (_RAW_GYRO_SPEC, raw_gyro_decoder),
    '/raw/can': (_RAW_CAN_SPEC, raw_can_decoder),
    '/raw/gcs': (_RAW_GCS_SPEC, raw_gcs_decoder),
    '/gps/fix': (_GPS_FIX_SPEC, gps_fix_decoder),
    '/gps/velocity': (_GPS_VELOCITY_SPEC, gps_velocity_decoder),
    '/gps/heading': (_GPS_HEADING_SPEC, gps_heading_decoder),
    '/gyro': (_GYRO_SPEC, gyro_decoder),
    '/estimates': (_ESTIMATES_SPEC, estimates_decoder),
    '/control': (_CONTROL_SPEC, control_decoder),
    '/truth': (_TRUTH_SPEC, truth_decoder),
}

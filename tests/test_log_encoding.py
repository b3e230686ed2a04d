"""The field log's encodings (hil.record.codecs): the signals as ROS 2 CDR that an independent
ROS 2 decoder reads, the loop's packed writers equal to the slow path, and logs of the old JSON
encoding still read, replay, report and export."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from hil.core.recording import SIGNALS, Field
from hil.record import signal_cdr
from hil.record.codecs import CODECS, FRAME, SignalCodec, codec_from_schema, signal_cdr_source, to_float32
from hil.record.export import export_csv
from hil.record.field_log import LogWriter
from hil.record.log_reader import read_log
from hil.record.replay import replay_log
from hil.record.report import make_report

LEGACY = Path(__file__).parent / "data" / "logs" / "legacy-json-seed4.mcap"
CDR_F64 = Path(__file__).parent / "data" / "logs" / "cdr-f64-seed4.mcap"

# One value of each type, and None where the type allows it.
_SAMPLES: dict[str, list[Any]] = {
    "f64": [-1.25e-7, 3.141592653589793, 1e300], "f64?": [None, -0.5, 2.0**-1074],
    "i32": [0, -7, 2**31 - 1], "i32?": [None, 3, -(2**31) + 1], "u32": [0, 12, 2**32 - 1],
    "bool": [True, False, True], "bool?": [None, True, False],
    "vec3": [[1.0, -2.5, 3e-9], [0.0, 0.0, 0.0], [-1e6, 7.0, math.pi]],
    # float32: values it holds exactly (the smallest subnormal, 2^100, a binary fraction)
    "f32": [-1.25, 3.140625, 2.0**100], "f32?": [None, -0.5, 2.0**-149],
    "vec3f": [[1.0, -2.5, 0.125], [0.0, 0.0, 0.0], [-1e6, 7.0, 0.3125]],
    "str": ["Tracking", "", "Recovery"], "bytes": [b"$GPGGA,1*00\r\n", b"", bytes(range(256))],
    "rx|tx": ["rx", "tx", "rx"],
}


def _payloads(fields: tuple[Field, ...]) -> list[dict[str, Any]]:
    return [{f.name: (1.5 + k if f.name == "t" else _SAMPLES[f.type][k]) for f in fields} for k in range(3)]


@pytest.mark.parametrize("name", sorted(SIGNALS))
def test_each_signal_round_trips_and_an_independent_ros2_decoder_reads_it(name: str) -> None:
    codec = CODECS[name]
    decoder = DecoderFactory().decoder_for(
        "cdr", type("S", (), {"encoding": "ros2msg", "name": codec.type_name,
                              "data": codec.ros2msg().encode(), "id": 1})())
    assert decoder is not None
    for payload in _payloads(codec.fields):
        data = codec.encode(payload)
        assert codec.decode(data) == payload
        ros = decoder(data)
        for f in codec.fields:
            got, want = getattr(ros, f.name), payload[f.name]
            if f.type in ("f64?", "f32?") and want is None:
                assert math.isnan(got)
            elif f.type == "i32?" and want is None:
                assert got == -(2**31)
            elif f.type == "bool?":
                assert got == (-1 if want is None else int(want))
            elif f.type == "rx|tx":
                assert got == (want == "tx")
            elif f.type in ("vec3", "vec3f"):
                assert list(got) == want
            elif f.type == "bytes":
                assert bytes(got) == want
            else:
                assert got == want, f.name


def test_a_string_field_must_come_last() -> None:
    with pytest.raises(ValueError, match="must come last"):
        SignalCodec.of("/bad", (Field("t", "f64"), Field("name", "str"), Field("x", "f64")))


def test_the_loops_packed_writer_frames_what_the_slow_path_encodes() -> None:
    class Log:
        next_chunk_t = math.inf
        queued = 0

    for name, codec in CODECS.items():
        for payload in _payloads(codec.fields):
            buf = bytearray()
            log = Log()
            codec.make_writer(log, buf, 7)(*codec.values(payload))
            channel, ns, length = FRAME.unpack_from(buf)
            assert (channel, ns, length) == (7, round(payload["t"] * 1e9), len(buf) - FRAME.size), name
            assert bytes(buf[FRAME.size:]) == codec.encode(payload)
            assert log.queued == 1


def test_the_generated_module_is_current_and_its_functions_are_the_sources() -> None:
    # hil.record.signal_cdr is written by `python -m hil.record.codecs`; the loop uses it for the
    # current layouts, and a function made from the source at run time for any other.
    assert ((Path(__file__).parents[1] / "hil" / "record" / "signal_cdr.py").read_text(encoding="utf-8")
            == signal_cdr_source()), "run: python -m hil.record.codecs"
    assert set(signal_cdr.WRITERS) == set(signal_cdr.DECODERS) == set(CODECS)

    class Log:
        next_chunk_t = math.inf
        queued = 0

        def unencodable(self, topic: str, exc: Exception) -> None:
            self.lost = topic

    for name, codec in CODECS.items():
        for payload in [*_payloads(codec.fields), {"t": 0.5, **{f.name: "x" for f in codec.fields[1:]}}]:
            compiled, from_source = bytearray(), bytearray()
            codec.make_writer(Log(), compiled, 3)(*codec.values(payload))
            codec.writer_from_source(Log(), from_source, 3)(*codec.values(payload))
            assert compiled == from_source, name
            if compiled:
                message = bytes(compiled[FRAME.size:])
                assert codec.decoder()(message) == codec.decoder_from_source()(message) == payload
    older = SignalCodec.of("/gyro", (Field("t", "f64"), Field("yaw_rate", "f64")))  # a layout of an older log
    assert older.decoder()(older.encode({"t": 1.0, "yaw_rate": 0.25})) == {"t": 1.0, "yaw_rate": 0.25}


def test_a_new_log_holds_cdr_signals_and_json_events(tmp_path: Path) -> None:
    path = tmp_path / "short.mcap"
    log = LogWriter(path)
    write = log.writer("/control")
    for k in range(300):  # 3 s at 100 Hz: six chunks
        t = k * 0.01
        log.writer("/tick")(t, 0.01, 0.0, None, False)
        write(t, 1.0, -1.0, None, 2.0, None, None, 0.1, 1.9, 2.0, 0.1, -0.3, 4.0, 1, False, 0.02, 0.1, None, 0.0, True,
              False, "Tracking")
    log.put("/events/failsafe", 2.5, {"t": 2.5, "condition": "gps_stale", "action": "hold"})
    status = log.close()
    assert status.ok and status.messages_written == 601 and status.messages_lost == 0
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        encodings = {c.topic: (c.message_encoding, summary.schemas[c.schema_id].encoding)
                     for c in summary.channels.values()}
        assert encodings == {"/tick": ("cdr", "ros2msg"), "/control": ("cdr", "ros2msg"),
                             "/events/failsafe": ("json", "jsonschema")}
        assert len(summary.chunk_indexes) == 6  # a chunk per 0.5 s of log time
        decoded = list(reader.iter_decoded_messages(topics=["/control"]))
    assert len(decoded) == 300 and decoded[5][3].state == "Tracking" and math.isnan(decoded[5][3].throttle_deg)
    ours = [m.payload for m in read_log(path, {"/control"})]
    assert ours[5]["throttle_deg"] is None and ours[5]["segment"] == 1 and ours[5]["guidance_complete"] is False
    assert ours[5]["drift_east_mps"] == to_float32(0.1) and ours[5]["drift_north_mps"] is None


def test_a_log_of_the_old_json_encoding_reads_replays_reports_and_exports(tmp_path: Path) -> None:
    # tests/data/logs/README.md: how the file was made (the stack before CDR).
    raw = [m.payload for m in read_log(LEGACY, {"/raw/gps", "/raw/can"})]
    assert raw and all(isinstance(p["data"], bytes) for p in raw)  # base64 and hex, read as bytes
    result = replay_log(LEGACY)
    assert result["divergence"]["exact"] and result["ticks"] > 1000
    summary = make_report(LEGACY, tmp_path / "report")
    assert (tmp_path / "report" / "index.html").exists() and summary
    files = export_csv(LEGACY, tmp_path / "csv").files
    assert any(t.topic == "/raw/gps" and "data_hex" in t.columns and t.rows > 0 for t in files)
    assert any(t.topic == "/raw/can" and "data_hex" in t.columns and t.rows > 0 for t in files)


def test_a_value_that_does_not_fit_its_field_is_counted_not_raised(tmp_path: Path) -> None:
    log = LogWriter(tmp_path / "bad.mcap")
    write = log.writer("/gyro")
    write(0.01, 0.1, 0.0, 3)
    write(0.02, 0.1, 0.0, 2.5)  # samples is a uint32: a float is a bug upstream, not a crash
    write(0.03, "fast", 0.0, 1)
    write(0.04, 0.1, 0.0, 1)
    status = log.close()
    assert status.messages_written == 2 and status.messages_lost == 2
    assert status.error is not None and "/gyro" in status.error
    assert [m.payload["t"] for m in read_log(tmp_path / "bad.mcap")] == [0.01, 0.04]
    with pytest.raises(ValueError, match="/gyro"):
        CODECS["/gyro"].encode({"t": 0.0, "yaw_rate": 0.0, "bias": 0.0, "samples": 1.5})


def test_a_float32_field_holds_the_nearest_float32_and_an_infinity_beyond_its_range(tmp_path: Path) -> None:
    log = LogWriter(tmp_path / "f32.mcap")
    write = log.writer("/gyro")
    write(0.01, 0.1, -1e39, 3)  # a diverging value beyond float32: recorded as -inf, not dropped
    write(0.02, 1e39, math.nan, 1)
    status = log.close()
    assert status.messages_written == 2 and status.messages_lost == 0 and status.error is None
    got = [m.payload for m in read_log(tmp_path / "f32.mcap")]
    assert got[0]["yaw_rate"] == to_float32(0.1) != 0.1 and got[0]["bias"] == -math.inf
    assert got[1]["yaw_rate"] == math.inf and math.isnan(got[1]["bias"]) and got[1]["t"] == 0.02
    assert to_float32(None) is None and to_float32(3) == 3 and to_float32(-1e39) == -math.inf


@pytest.mark.parametrize("name", sorted(SIGNALS))
def test_a_signals_layout_is_read_back_from_its_schema_text(name: str) -> None:
    codec = CODECS[name]
    again = codec_from_schema(name, codec.ros2msg())
    assert [(f.name, f.type) for f in again.fields] == [(f.name, f.type) for f in codec.fields]
    assert again.fixed.format == codec.fixed.format


def test_a_schema_this_reader_cannot_lay_out_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="float128 x"):
        codec_from_schema("/truth", "float64 t\nfloat128 x\n")
    with pytest.raises(ValueError, match="starts with its log time"):
        codec_from_schema("/truth", "float64 x\n")


def test_a_log_written_when_the_derived_signals_were_float64_reads_as_written_and_replays_exactly() -> None:
    # tests/data/logs/README.md: made by the stack at 7d8c0b7, every signal's float a float64.
    codecs: dict[str, Any] = {}
    control = [m.payload for m in read_log(CDR_F64, {"/control"}, codecs=codecs)]
    assert {f.type for f in codecs["/control"].fields if f.name == "throttle_volts"} == {"f64"}
    volts = [p["throttle_volts"] for p in control]
    assert any(v != to_float32(v) for v in volts)  # float64 values, not rounded on reading
    result = replay_log(CDR_F64)
    assert result["divergence"]["exact"] and result["ticks"] == 1200


def test_the_writer_compresses_its_chunks_at_its_own_zstd_level(tmp_path: Path) -> None:
    import zstandard
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    from hil.record.mcap_writer import ZSTD_LEVEL

    log = LogWriter(tmp_path / "z.mcap")
    write = log.writer("/truth")
    for k in range(120):
        write(k * 0.01, float(k), 2.0 * k, 0.01 * k, 1.0, 0.5, 0.0, 20.0, -3.0)
    assert log.close().ok
    with open(tmp_path / "z.mcap", "rb") as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    assert chunks and all(c.compression == "zstd" for c in chunks)
    for c in chunks:
        raw = zstandard.ZstdDecompressor().decompress(c.data, max_output_size=c.uncompressed_size)
        assert c.data == zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress(raw)
        assert c.data != zstandard.compress(raw)  # not the library's default level


def _library_writer_file(frames: list[tuple[int, int, bytes]]) -> bytes:
    """What the ``mcap`` library's own Writer makes of a frame stream: the reference, with the
    writer process's settings (zstd at its level, chunk indexes, no message indexes)."""
    import io
    import json

    import mcap.writer
    import zstandard
    from mcap.writer import CompressionType, IndexType, Writer

    from hil.record.mcap_writer import CHUNK, CHUNK_SIZE, DEFINE, LIBRARY, PROFILE, ZSTD_LEVEL

    out = io.BytesIO()
    saved = mcap.writer.zstandard
    mcap.writer.zstandard = zstandard.ZstdCompressor(level=ZSTD_LEVEL)  # its compress(data) at the level
    try:
        w = Writer(out, compression=CompressionType.ZSTD, chunk_size=CHUNK_SIZE,
                   index_types=IndexType.ALL & ~IndexType.MESSAGE)
        w.start(profile=PROFILE, library=LIBRARY)
        schemas: dict[tuple[str, str], int] = {}
        channels: dict[int, int] = {}
        for channel, ns, body in frames:
            if channel == DEFINE:
                d = json.loads(body)
                key = (d["schema_name"], d["schema_encoding"])
                if key not in schemas:
                    schemas[key] = w.register_schema(name=key[0], encoding=key[1], data=d["schema"].encode())
                channels[d["id"]] = w.register_channel(topic=d["topic"], message_encoding=d["message_encoding"],
                                                       schema_id=schemas[key])
            elif channel == CHUNK:
                w.flush()
            elif channel in channels:
                w.add_message(channels[channel], log_time=max(0, ns), data=body, publish_time=max(0, ns))
        w.finish()
    finally:
        mcap.writer.zstandard = saved
    return out.getvalue()


def test_the_writer_process_writes_the_file_the_mcap_library_writes(tmp_path: Path) -> None:
    """Schemas shared by two channels, a channel defined mid-chunk, an empty chunk, a negative log
    time, a frame of an unknown channel (lost), messages across many chunks."""
    import io
    import json

    from mcap.reader import make_reader

    from hil.record.mcap_writer import CHUNK, DEFINE, McapSink, pump

    def define(pipe_id: int, topic: str, schema: str) -> tuple[int, int, bytes]:
        spec = {"id": pipe_id, "topic": topic, "schema_name": schema, "schema_encoding": "ros2msg",
                "schema": f"float64 x  # {schema}\n", "message_encoding": "cdr"}
        return DEFINE, 0, json.dumps(spec).encode()

    frames = [define(1, "/a", "A"), define(2, "/b", "A"), (CHUNK, 0, b""), (1, -5, b"\x00\x01\x00\x00neg")]
    for k in range(3000):
        if k == 700:
            frames.append(define(3, "/c", "C"))
        channel = 1 + k % 3 if k >= 700 else 1 + k % 2
        frames.append((channel, 10_000_000 * k + (3 if k % 5 == 0 else 0), bytes([k % 256]) * (k % 40)))
        if k == 1500:
            frames.append((9, 5, b"nobody"))  # never defined
        if k % 250 == 249:
            frames.append((CHUNK, 0, b""))
    stream = b"".join(FRAME.pack(c, ns, len(body)) + body for c, ns, body in frames)
    source = tmp_path / "frames.bin"
    source.write_bytes(stream)
    log = tmp_path / "out.mcap"
    report = io.BytesIO()
    with open(source, "rb") as src:
        sink = McapSink(open(log, "wb"), report)
        pump(src.fileno(), sink)
        sink.finish()
    assert log.read_bytes() == _library_writer_file(frames)
    assert (sink.written, sink.lost) == (3001, 1)
    assert b"done " in report.getvalue()
    with open(log, "rb") as f:
        read = list(make_reader(f).iter_messages())
    assert len(read) == 3001 and read[0][2].log_time == 0


@pytest.mark.parametrize("compression", ["none", "lz4", "zstd"])
def test_chunks_of_another_writer_read_alike(tmp_path: Path, compression: str) -> None:
    from mcap.writer import CompressionType, Writer

    codec = CODECS["/gyro"]
    path = tmp_path / f"{compression}.mcap"
    with open(path, "wb") as f:
        w = Writer(f, compression=getattr(CompressionType, compression.upper()), chunk_size=200)
        w.start()
        sid = w.register_schema(codec.type_name, "ros2msg", codec.ros2msg().encode())
        cid = w.register_channel("/gyro", "cdr", sid)
        payloads = _payloads(codec.fields)
        for k, p in enumerate(payloads * 5):
            w.add_message(cid, log_time=k * 10_000_000, data=codec.encode(p), publish_time=k * 10_000_000)
        w.finish()
    got = [(m.log_time_ns, m.payload) for m in read_log(path)]
    assert got == [(k * 10_000_000, p) for k, p in enumerate(payloads * 5)]

"""Field logs: recording (``field_log``, its writer process ``mcap_writer``, the messages' codecs
``codecs`` and their generated packers ``signal_cdr``), reading (``log_reader``, ``log_stream``),
``replay`` through the same drivers and core, ``report`` and ``export``, ``imports`` of other
tools' recordings, and ``check_nmea`` against gpsd (docs/field-logs.md)."""

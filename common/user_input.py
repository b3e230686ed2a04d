"""What a user hands the stack, checked and shown in one line: files to read, and values.

* ``open_user_file`` / ``read_user_file``: every reader of a user's file (a config and its
  ``base`` chain, a mission, a field log, a capture to import or check) opens it here.  A path
  that is not a regular file (a directory, a device such as ``/dev/zero``, a named pipe, a
  socket), a symlink loop, a name with a NUL byte, a missing or unreadable file, or one larger
  than the reader's limit raises :class:`UserFileError`, whose ``reason`` says which, without
  blocking (a pipe is opened with ``O_NONBLOCK``, then ``fstat``) and before anything is read.
* ``show_value``: a value in a message, its type in words and its text clipped to
  ``SHOWN_CHARS`` (``the string "abc"``, ``the date 1979-05-27``); ``clip`` the clipping alone.

Each reader turns a ``UserFileError`` into its own one-line error (``ConfigError``,
``MissionError``, ``LogReadError``...), naming the file.
"""

from __future__ import annotations

import datetime
import errno
import json
import math
import os
import stat
from typing import Any, BinaryIO

SHOWN_CHARS = 60  # a value echoed in a message is cut to this many characters
_SHOWN_ITEMS = 8  # and a list or table to its first items


class UserFileError(ValueError):
    """A user's file that cannot be read: ``str()`` is ``"<path>: <reason>"``, one line."""

    def __init__(self, path: str | os.PathLike[str], reason: str) -> None:
        self.path = show_path(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


def show_path(path: str | os.PathLike[str]) -> str:
    """A file name as a message shows it: as given, with control characters (a NUL) escaped."""
    text = os.fsdecode(path)
    if text.isprintable():
        return text
    return json.dumps(text, ensure_ascii=False)[1:-1]


def _size(n: int) -> str:
    return f"{n // (1 << 20)} MiB" if n >= 1 << 20 and n % (1 << 20) == 0 else f"{n} bytes"


def _not_regular(mode: int, what: str) -> str | None:
    """Why a file of this mode is not one a reader reads, or None for a regular file."""
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return f"is a directory, not a {what}"
    if stat.S_ISFIFO(mode):
        return "is a named pipe (FIFO), not a regular file"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "is a device, not a regular file"
    if stat.S_ISSOCK(mode):
        return "is a socket, not a regular file"
    return "is not a regular file"


def _open_failure(path: str | os.PathLike[str], exc: OSError, what: str) -> str:
    if exc.errno == errno.ENOENT:
        return "file not found"
    if exc.errno == errno.ELOOP:
        return "a symlink loop (too many levels of symbolic links)"
    if exc.errno in (errno.ENXIO, errno.EOPNOTSUPP):  # a socket cannot be opened as a file
        try:
            why = _not_regular(os.stat(path).st_mode, what)
        except OSError:
            why = None
        if why is not None:
            return why
    if exc.errno == errno.ENOTDIR:
        return "a part of the path is a file, not a directory"
    return f"cannot read ({exc.strerror or exc})"


def open_user_file(path: str | os.PathLike[str], limit: int | None = None, what: str = "file") -> BinaryIO:
    """``path`` opened for reading in binary, if it is a regular file of at most ``limit`` bytes
    (None: any size, for a reader that streams); else ``UserFileError`` saying why, ``what``
    naming the kind the reader expects (``"config file"``).  Never blocks, reads nothing."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except ValueError:  # os.open's "embedded null byte"
        raise UserFileError(path, "the file name holds a NUL byte") from None
    except OSError as exc:
        raise UserFileError(path, _open_failure(path, exc, what)) from None
    try:
        st = os.fstat(fd)
        why = _not_regular(st.st_mode, what)
        if why is not None:
            raise UserFileError(path, why)
        if limit is not None and st.st_size > limit:
            raise UserFileError(path, f"larger than {_size(limit)}: not a {what}")
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_user_file(path: str | os.PathLike[str], limit: int, what: str = "file") -> bytes:
    """The bytes of ``path`` (``open_user_file``'s checks), never more than ``limit`` read."""
    with open_user_file(path, limit, what) as f:
        try:
            data = f.read(limit + 1)
        except OSError as exc:
            raise UserFileError(path, f"cannot read ({exc.strerror or exc})") from None
    if len(data) > limit:  # it grew after the check
        raise UserFileError(path, f"larger than {_size(limit)}: not a {what}")
    return data


def clip(text: str, limit: int = SHOWN_CHARS) -> str:
    """``text`` cut to ``limit`` characters, ``...`` and its length saying it was."""
    if len(text) <= limit:
        return text
    return f"{text[:limit - 3]}... ({len(text)} characters)"


def toml_text(value: Any) -> str:
    """A value written as TOML would (strings quoted and escaped on one line, lowercase booleans)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, (datetime.date, datetime.time)):
        return value.isoformat()
    if isinstance(value, (list, tuple)):
        return "[" + _joined([toml_text(v) for v in value[:_SHOWN_ITEMS]], len(value)) + "]"
    if isinstance(value, dict):
        shown = [f"{k} = {toml_text(v)}" for k, v in list(value.items())[:_SHOWN_ITEMS]]
        return "{" + _joined(shown, len(value)) + "}"
    return repr(value)


def _joined(parts: list[str], total: int) -> str:
    return ", ".join(parts) + (", ..." if total > len(parts) else "")


def type_in_words(value: Any) -> str:
    """The TOML type of ``value`` in words: ``a string``, ``an integer``, ``a date``, ``a table``..."""
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a float"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, datetime.datetime):
        return "a date-time"
    if isinstance(value, datetime.date):
        return "a date"
    if isinstance(value, datetime.time):
        return "a time"
    if isinstance(value, (list, tuple)):
        return "a list"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


def show_value(value: Any) -> str:
    """A value in a message: its type in words and its TOML text clipped (``a string "abc"``)."""
    if isinstance(value, str) and len(value) > SHOWN_CHARS:  # the count is the string's own
        return f"a string {toml_text(value[:SHOWN_CHARS - 3])}... ({len(value)} characters)"
    return f"{type_in_words(value)} {clip(toml_text(value))}"

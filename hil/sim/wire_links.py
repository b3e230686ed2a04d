"""Simulated devices on a real wire: a timed fd writer and pseudo-terminals that can be unplugged.

``FdByteWriter`` has ``MemoryByteLink``'s writer side, ``write(data, deliver_at)``,
so a simulated device (``hil.sim.devices.SimGps``...) writes into it unchanged; but
the bytes go to a file descriptor -- a pty master, whose slave the core opens as a
serial port -- in real time: ``flush(now)`` writes, in order, the queued chunks whose
``deliver_at <= now``.  Writes never block (the fd is made non-blocking): a partial
write keeps the rest for the next flush, EAGAIN (the reader is not keeping up) waits
for the next flush, and the queue is bounded (``max_pending_bytes``; the oldest
chunks are dropped and counted, as a UART without flow control overwrites).  With
no fd (``set_fd(None)``: the cable is out) chunks falling due are dropped.  A peer
that has gone away (EIO, EPIPE, EBADF...) is counted in ``write_errors`` by errno name,
the chunks due are dropped, and nothing is raised.  ``set_fd`` moves the writer to a
new fd (the device plugged in again).

``PtyDevice`` is a device's end of a serial cable: ``open()`` makes a pty pair with
the slave in raw mode (no echo, no line discipline: bytes pass as on a UART) and
returns ``(master_fd, slave_path)``; the slave fd is closed again, so the host opens
``slave_path`` itself.  With ``link_path`` the device also gets a stable name, a
symlink re-pointed atomically at each new slave, as udev's ``/dev/serial/by-id/...``
links are: ``close()`` (unplug) closes the master, so the host's reads fail (EIO) and
the ``/dev/pts/N`` node vanishes, and removes the link; ``open()`` again (replug) makes
a new pty, usually at a new ``/dev/pts/N``, and points the link at it.  The host
finds the device again by reopening ``link_path``.

``open_raw_pty()`` is the bare helper: ``(master_fd, slave_path)``.
"""

from __future__ import annotations

import errno
import os
import tty
from collections import Counter, deque
from pathlib import Path

from drivers.transports import write_nonblocking


def _set_nonblocking(fd: int) -> None:
    os.set_blocking(fd, False)


def open_raw_pty() -> tuple[int, str]:
    """A new pty: ``(master_fd, slave_path)``, master non-blocking, slave set raw (and closed)."""
    master, slave = os.openpty()
    try:
        path = os.ttyname(slave)
        tty.setraw(slave)  # the settings stay with the tty while the master is open
        _set_nonblocking(master)
    except BaseException:
        os.close(master)
        raise
    finally:
        os.close(slave)
    return master, path


class PtyDevice:
    """A pseudo-terminal standing in for one device's serial port; unplug with ``close()``, replug with ``open()``."""

    def __init__(self, link_path: str | os.PathLike[str] | None = None) -> None:
        self.link_path = Path(link_path) if link_path is not None else None
        self.master_fd: int | None = None
        self.slave_path: str | None = None
        self.plugs = 0

    @property
    def path(self) -> str:
        """What the host opens: the stable link when there is one, else the slave node."""
        if self.link_path is not None:
            return str(self.link_path)
        if self.slave_path is None:
            raise RuntimeError("the pty is not open")
        return self.slave_path

    @property
    def is_open(self) -> bool:
        return self.master_fd is not None

    def open(self) -> tuple[int, str]:
        if self.master_fd is not None:
            assert self.slave_path is not None
            return self.master_fd, self.slave_path
        master, slave_path = open_raw_pty()
        self.master_fd, self.slave_path = master, slave_path
        self.plugs += 1
        if self.link_path is not None:
            tmp = self.link_path.with_name(f".{self.link_path.name}.{os.getpid()}.tmp")
            try:
                tmp.unlink(missing_ok=True)
                os.symlink(slave_path, tmp)
                os.replace(tmp, self.link_path)  # atomic: the link is never missing while the device is there
            except BaseException:
                self.close()
                raise
        return master, slave_path

    def close(self) -> None:
        """Unplug: the master closes (the host's reads fail), the slave node and the link vanish."""
        if self.link_path is not None:
            try:
                self.link_path.unlink(missing_ok=True)
            except OSError:
                pass
        fd, self.master_fd = self.master_fd, None
        if fd is not None:
            try:
                os.close(fd)
            except OSError:
                pass

    def reopen(self) -> tuple[int, str]:
        self.close()
        return self.open()

    def __enter__(self) -> "PtyDevice":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class FdByteWriter:
    """``MemoryByteLink.write(data, deliver_at)`` for a real fd, written out by ``flush(now)``."""

    def __init__(self, fd: int | None = None, *, max_pending_bytes: int = 65536) -> None:
        self.fd: int | None = None
        self.max_pending_bytes = max_pending_bytes
        self._chunks: deque[tuple[float, bytes]] = deque()
        self._head_offset = 0  # bytes of the first chunk already written
        self._pending_bytes = 0
        self.bytes_written = 0
        self.bytes_dropped = 0
        self.write_errors: Counter[str] = Counter()
        self.would_block = 0
        self.set_fd(fd)

    def set_fd(self, fd: int | None) -> None:
        """Write to ``fd`` from now on (``None``: unplugged; chunks falling due are dropped and counted)."""
        if fd is not None:
            _set_nonblocking(fd)
        self.fd = fd
        if self._head_offset:  # the rest of a half-written chunk would garble the new line's first bytes
            self._drop_head()

    def write(self, data: bytes, deliver_at: float) -> None:
        if not data:
            return
        self._chunks.append((deliver_at, data))
        self._pending_bytes += len(data)
        while self._pending_bytes > self.max_pending_bytes and len(self._chunks) > 1:
            self._drop_head()

    def flush(self, now: float) -> int:
        """Write the chunks due by ``now``, in order, as far as the fd takes them; the bytes written."""
        chunks = self._chunks
        written = 0
        while chunks and chunks[0][0] <= now:
            if self.fd is None:  # no cable: what the device sends now is lost
                self._drop_head()
                continue
            data = chunks[0][1]
            view = memoryview(data)[self._head_offset:]
            try:
                n = write_nonblocking(self.fd, view)
            except OSError as exc:
                self.write_errors[errno.errorcode.get(exc.errno or 0, str(exc.errno))] += 1
                while chunks and chunks[0][0] <= now:  # the line is dead: what was due is lost
                    self._drop_head()
                break
            written += n
            self.bytes_written += n
            self._pending_bytes -= n
            if n < len(view):
                self._head_offset += n
                self.would_block += 1
                break
            chunks.popleft()
            self._head_offset = 0
        return written

    def clear(self) -> None:
        """Drop everything queued (counted in ``bytes_dropped``)."""
        while self._chunks:
            self._drop_head()

    def pending(self) -> int:
        return len(self._chunks)

    @property
    def pending_bytes(self) -> int:
        return self._pending_bytes

    def _drop_head(self) -> None:
        _, data = self._chunks.popleft()
        lost = len(data) - self._head_offset
        self.bytes_dropped += lost
        self._pending_bytes -= lost
        self._head_offset = 0

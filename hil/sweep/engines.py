"""The distributed engines a sweep runs on: Dask distributed (the default) and Ray.

Both start an embedded local cluster sized to the machine (one single-threaded worker process per
core, or ``--jobs``), or join a running one with ``--address`` (``dask scheduler`` + ``dask worker``,
or ``ray start --head``; the workers must import this project: install it or set PYTHONPATH).  The
sweep sees one interface: ``submit`` a row, ``wait`` for some to finish, ``result``, and ``kill``
for a run that no longer answers (its worker process is restarted: Dask's nanny, Ray's
``cancel(force=True)``).  docs/sweeps.md has the measurements that made Dask the default.
"""

from __future__ import annotations

import logging
import os
import signal
import threading
from typing import Any, Callable, Protocol


# The embedded Dask cluster's settings.  A run that takes its worker down is a row with its error, not
# retried on the next worker.  The runs are pure Python holding the GIL: every wake-up of a worker's
# event loop (its 20 ms tick, 500 ms system monitor, 100 ms memory monitor, the profiler's 10 ms
# stack samples) takes the GIL from the run, and on a loaded machine each hand-back can wait for a
# time slice; these wake it up far less often (docs/sweeps.md).
DASK_CONFIG: dict[str, object] = {
    "distributed.scheduler.allowed-failures": 0,
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "5s",
}
# The same as the environment of `dask scheduler` / `dask worker` for a cluster to join (hyphens kept:
# the underscore form loses to distributed's own defaults; in a shell, `env NAME=VALUE dask worker ...`).
WORKER_ENV = {"DASK_" + k.upper().replace(".", "__"): str(v) for k, v in DASK_CONFIG.items()}


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


class EngineError(RuntimeError):
    """The engine cannot be started or joined (one line for the command line)."""


class Engine(Protocol):
    name: str
    slots: int  # runs that can execute at once

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any: ...
    def wait(self, handles: list[Any], timeout_s: float) -> list[Any]: ...
    def result(self, handle: Any) -> Any: ...
    def kill(self, handle: Any) -> None: ...
    def cancel(self, handle: Any) -> None: ...
    def workers(self) -> int: ...
    def gone(self, exc: BaseException) -> str | None:
        """Why the engine itself is lost, when a handle's ``result`` raised ``exc`` for that reason
        and not for the run's own (None: the run crashed, a row with its error)."""
    def close(self) -> None: ...


def _processing_on(dask_scheduler: Any, key: str) -> str | None:  # runs on the scheduler
    ts = dask_scheduler.tasks.get(key)
    return ts.processing_on.address if ts is not None and ts.processing_on is not None else None


HANDSHAKE_S = 5.0  # --address: the connection, then the scheduler's answer, each within this


async def _dask_identity(address: str, timeout_s: float) -> dict[str, Any]:
    """What answers at ``address``: Dask's handshake, then its ``identity`` (raises ``OSError`` for
    nothing listening, ``TimeoutError`` for a listener that does not answer in Dask's protocol)."""
    import asyncio

    from distributed.comm import connect

    comm = await asyncio.wait_for(connect(address, timeout=timeout_s), timeout_s + 3)
    try:
        await asyncio.wait_for(comm.write({"op": "identity", "reply": True}), timeout_s)
        answer = await asyncio.wait_for(comm.read(), timeout_s)
    finally:
        comm.abort()
    return answer if isinstance(answer, dict) else {}


def check_dask_address(address: str, timeout_s: float = HANDSHAKE_S) -> None:
    """Refuse, in one line, an ``--address`` that is no Dask scheduler: a bad form (no port, another
    scheme), nothing listening, or a listener that does not answer Dask's handshake within a bounded
    time (an HTTP server, the dashboard's port, a silent or garbage-sending one)."""
    import asyncio

    from distributed.comm.addressing import get_address_host_port, parse_address
    from distributed.comm.registry import get_backend

    try:
        scheme, _ = parse_address(address)
        get_backend(scheme)
        get_address_host_port(address)
    except ValueError as exc:
        raise EngineError(f"--address {address}: not a Dask address ({exc}); expected tcp://HOST:PORT") from None
    try:
        identity = asyncio.run(_dask_identity(address, timeout_s))
    except asyncio.TimeoutError:  # (an OSError: first)
        raise EngineError(f"--address {address}: something listens there but does not answer as a Dask scheduler "
                          f"within {timeout_s:g} s (the dashboard's port? the scheduler's is 8786 by default)") from None
    except OSError as exc:
        raise EngineError(f"--address {address}: cannot reach the Dask scheduler ({' '.join(str(exc).split())[:200]})") from None
    except Exception as exc:  # noqa: BLE001 - whatever the listener sent could not be read as Dask's protocol
        raise EngineError(f"--address {address}: what answers there is not a Dask scheduler "
                          f"({type(exc).__name__}: {' '.join(str(exc).split())[:120]})") from None
    kind = identity.get("type")
    if kind != "Scheduler":
        raise EngineError(f"--address {address}: a Dask {kind or 'peer'} answers there, not the scheduler")


# HTTP/2's client preface and an empty SETTINGS frame: a gRPC server (Ray's head, its GCS) answers
# with a SETTINGS frame of its own (RFC 9113, Sec. 3.4); an HTTP/1 server, or anything else, does not.
_H2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])
_H2_SETTINGS = 4


def check_ray_address(address: str, timeout_s: float = HANDSHAKE_S) -> None:
    """Refuse, in one line, an ``--address`` that is no Ray head: a bad form, nothing listening, or a
    listener that does not answer as a gRPC server within a bounded time (``ray.init`` itself
    retries such an address without end).  ``auto`` and ``ray://`` (Ray Client) are Ray's to check."""
    import socket

    if address == "auto" or address.startswith("ray://"):
        return
    host, sep, port_text = address.rpartition(":")
    if not sep or not host or "/" in address or not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise EngineError(f"--address {address}: not a Ray address; expected HOST:PORT, the head's GCS port "
                          "(`ray start --head` says it; 6379 by default)")
    try:
        with socket.create_connection((host.strip("[]"), int(port_text)), timeout=timeout_s) as conn:
            conn.settimeout(timeout_s)
            conn.sendall(_H2_PREFACE)
            header = b""
            while len(header) < 9:
                chunk = conn.recv(9 - len(header))
                if not chunk:
                    break
                header += chunk
    except socket.timeout:
        raise EngineError(f"--address {address}: something listens there but does not answer as a Ray head "
                          f"within {timeout_s:g} s (the dashboard's port? the head's GCS port is 6379 by default)") from None
    except OSError as exc:
        raise EngineError(f"--address {address}: cannot reach the Ray head ({' '.join(str(exc).split())[:200]})") from None
    if len(header) < 9 or header[3] != _H2_SETTINGS:
        raise EngineError(f"--address {address}: what answers there is not a Ray head (no gRPC); the head's GCS "
                          "port is 6379 by default")


def preflight(name: str, address: str | None) -> None:
    """What can be checked before the sweep's directory is made: the engine is installed, and
    ``--address`` is one of its schedulers (``EngineError``, one line)."""
    if name == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise EngineError("ray is not installed: pip install -e '.[sweep-ray]'") from None
        if address is not None:
            check_ray_address(address)
        return
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise EngineError("dask distributed is not installed: pip install -e '.[sweep]'") from None
    if address is not None:
        check_dask_address(address)


# Run on each worker by value (its module is not importable there, so cloudpickle ships its code):
# it must work where the project does not import, to say why.
_PROBE_SOURCE = """
def probe():
    import sys
    try:
        from hil.sweep.task import row_code
        row_code()
        return None
    except BaseException as exc:
        return f"{type(exc).__name__}: {exc} (python {sys.version.split()[0]})"
"""


def _probe() -> Callable[[], str | None]:
    namespace: dict[str, Any] = {"__name__": "hil_sweep_worker_probe"}
    exec(_PROBE_SOURCE, namespace)  # noqa: S102 - our own constant source
    return namespace["probe"]


class DaskEngine:
    name = "dask"

    def __init__(self, address: str | None, jobs: int | None) -> None:
        try:
            import dask
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise EngineError("dask distributed is not installed: pip install -e '.[sweep]'") from None
        self._cluster = None
        self._unable: tuple[dict[str, str], int] = ({}, 0)
        try:
            if address is None:
                dask.config.set(DASK_CONFIG)
                # The worker processes start with SIGINT ignored (inherited), so a Ctrl+C in a terminal,
                # which reaches the whole process group, interrupts the sweep and not them (their
                # tracebacks); the sweep then closes them.
                # The workers log nothing to the sweep's terminal: a row's failure comes back as its row,
                # and at close a worker's heartbeat in flight logs a traceback at ERROR that means nothing.
                previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if _main_thread() else None
                try:
                    self._cluster = LocalCluster(n_workers=jobs or os.cpu_count() or 1, threads_per_worker=1,
                                                 processes=True, dashboard_address=None,
                                                 silence_logs=logging.CRITICAL)
                finally:
                    if previous is not None:
                        signal.signal(signal.SIGINT, previous)
                self.client = Client(self._cluster)
            else:
                self.client = Client(address, timeout="5s")
        except Exception as exc:  # noqa: BLE001 - any failure to start or join is one line
            where = f"--address {address}: cannot join the Dask scheduler" if address else "cannot start the Dask cluster"
            raise EngineError(f"{where} ({type(exc).__name__}: {' '.join(str(exc).split())[:200]})") from None
        self.slots = max(1, sum(self.client.nthreads().values(), 0))

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        return self.client.submit(fn, *args, pure=False)

    def wait(self, handles: list[Any], timeout_s: float) -> list[Any]:
        from dask.distributed import wait

        try:
            done, _ = wait(handles, timeout=timeout_s, return_when="FIRST_COMPLETED")
        except TimeoutError:
            return []
        return list(done)

    def result(self, handle: Any) -> Any:
        return handle.result()

    def kill(self, handle: Any) -> None:
        try:
            where = self.client.run_on_scheduler(_processing_on, key=handle.key)
            handle.cancel()
            if where is not None:
                self.client.restart_workers([where], timeout=60)
        except Exception:  # noqa: BLE001 - a worker without a nanny cannot be restarted; the row is recorded anyway
            handle.cancel()

    def cancel(self, handle: Any) -> None:
        handle.cancel()

    def unable(self) -> tuple[dict[str, str], int]:
        """The workers that cannot import this project, with their exception; and how many answered
        (while none answers, a dead worker being restarted, the last answer)."""
        answers: dict[str, Any] = {}
        for attempt in range(2):
            try:
                if attempt:  # a worker that died is being restarted: wait for it a little
                    self.client.wait_for_workers(1, timeout=10)
                answers = self.client.run(_probe(), on_error="return")
            except Exception:  # noqa: BLE001,S112 - a diagnosis only
                continue
            if answers:
                break
        if not answers:
            return self._unable
        bad = {w: str(a) if not isinstance(a, Exception) else f"{type(a).__name__}: {a}"
               for w, a in answers.items() if a is not None}
        self._unable = bad, len(answers)
        return self._unable

    def workers(self) -> int:
        nthreads = self.client.nthreads()
        self.slots = max(1, sum(nthreads.values(), 0))  # workers that join later get rows too
        return len(nthreads)

    def gone(self, exc: BaseException) -> str | None:
        return None  # a scheduler that went away leaves no worker: the no-worker stop (command.execute)

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


class RayEngine:
    name = "ray"

    def __init__(self, address: str | None, jobs: int | None) -> None:
        try:
            import ray
        except ImportError:
            raise EngineError("ray is not installed: pip install -e '.[sweep-ray]'") from None
        from hil.sweep.grid import REPO_ROOT

        self._ray = ray
        env = {"env_vars": {"PYTHONPATH": os.pathsep.join(filter(None, [str(REPO_ROOT), os.environ.get("PYTHONPATH")]))}}
        try:
            if address is None:
                # address="local": a new cluster, even where `ray start` left a current-cluster file behind.
                ray.init(address="local", num_cpus=jobs or os.cpu_count() or 1, include_dashboard=False, log_to_driver=False,
                         runtime_env=env, logging_level=logging.ERROR)
            else:
                ray.init(address=address, log_to_driver=False, runtime_env=env, logging_level=logging.ERROR)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise EngineError(f"ray: cannot start or join the cluster ({' '.join(str(exc).split())[:200]})") from None
        self.slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._remote: dict[Callable[..., Any], Any] = {}

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        if fn not in self._remote:
            self._remote[fn] = self._ray.remote(max_retries=0)(fn)
        return self._remote[fn].remote(*args)

    def wait(self, handles: list[Any], timeout_s: float) -> list[Any]:
        ready, _ = self._ray.wait(handles, num_returns=1, timeout=timeout_s)
        return list(ready)

    def result(self, handle: Any) -> Any:
        return self._ray.get(handle)

    def kill(self, handle: Any) -> None:
        self._ray.cancel(handle, force=True)

    def cancel(self, handle: Any) -> None:
        self._ray.cancel(handle)

    def workers(self) -> int:
        self.slots = max(1, int(self._ray.cluster_resources().get("CPU", 1)))  # nodes that join later get rows too
        return sum(1 for node in self._ray.nodes() if node.get("Alive") and node.get("Resources", {}).get("CPU"))

    def gone(self, exc: BaseException) -> str | None:
        # This process's own raylet, or the head, is gone: every handle fails so, run or not.
        # (A NodeDiedError or WorkerCrashedError is one run's: its node or worker died under it.)
        errors = self._ray.exceptions
        if isinstance(exc, (errors.LocalRayletDiedError, errors.RaySystemError)):
            return f"{type(exc).__name__}: {' '.join(str(exc).split())[:160]}"
        return None

    def close(self) -> None:
        self._ray.shutdown()


ENGINES: dict[str, type] = {"dask": DaskEngine, "ray": RayEngine}


def start(name: str, address: str | None, jobs: int | None) -> Engine:
    return ENGINES[name](address, jobs)

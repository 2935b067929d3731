"""Where a sweep's chunks run: this process (the fast engine's threads) or a Dask cluster.

Each executor takes the chunks' run ranges and yields ``(start, stop, results)`` as chunks
finish (in any order). The runs of a chunk are independent and deterministic, so where a chunk
ran does not change its results. On Dask, the client builds each chunk's overrides (a few
numbers per run) and sends them with the scenario; at most :data:`IN_FLIGHT` chunks per worker
thread are submitted at a time, so the client's memory stays flat in the number of runs.

Every wait for a scheduler given by address is bounded by :data:`SCHEDULER_TIMEOUT`, whatever
answers: the address is parsed first (``tcp://HOST:PORT`` or ``HOST:PORT``), then this process
reads the handshake a Dask scheduler sends on connection, with a deadline and a size limit (a
port that accepts and never answers, an HTTP server, a server that speaks another protocol),
then the client connects, and a scheduler with no workers is refused after the same time.
"""

from __future__ import annotations

import logging
import os
import socket
import struct
import threading
import time
from contextlib import contextmanager
from itertools import islice
from typing import Iterator, Sequence
from urllib.parse import urlsplit

import numpy as np

from ..errors import OscadaptError, ParameterError, ScenarioError
from ..scenarios import Scenario
from .dataset import run_chunk
from .spec import Plan

#: Seconds to wait for a scheduler given by address (to answer, and to have a worker).
SCHEDULER_TIMEOUT = 5
#: The largest handshake read from a scheduler (a Dask scheduler's is a few hundred bytes).
HANDSHAKE_MAX_BYTES = 2**20
#: Schemes oscadapt connects to (TLS and UCX need settings it does not pass).
SCHEMES = ("tcp",)
ADDRESS_FORM = "an address tcp://HOST:PORT or HOST:PORT, e.g. tcp://127.0.0.1:8786"
#: Chunks submitted per worker thread ahead of the results.
IN_FLIGHT = 2
#: One chunk at a time per worker process: the fast engine's thread pool is not re-entrant.
_ENGINE_LOCK = threading.Lock()

Ranges = Sequence[tuple[int, int]]
Finished = Iterator[tuple[int, int, dict[str, np.ndarray]]]


def run_here(plan: Plan, ranges: Ranges) -> Finished:
    """Run the chunks one after the other in this process, each on the fast engine's threads."""
    for start, stop in ranges:
        yield start, stop, run_chunk(plan.scenario, plan.overrides(np.arange(start, stop)))


def _dask_task(scenario: Scenario, overrides: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """One chunk on a Dask worker, with as many engine threads as the worker has threads."""
    import numba
    from distributed import get_worker

    with _ENGINE_LOCK:
        numba.set_num_threads(max(1, min(get_worker().state.nthreads, numba.config.NUMBA_NUM_THREADS)))
        try:
            return run_chunk(scenario, overrides)
        except OscadaptError as exc:  # travels back as a plain message (picklable)
            raise ScenarioError(str(exc)) from None


def parse_scheduler(address: str) -> tuple[str, int, str]:
    """The host, port and ``tcp://`` address of a scheduler's address, or
    :class:`ParameterError` saying how it is malformed."""
    text = address.strip()
    scheme, sep, rest = text.partition("://")
    if not sep:
        scheme, rest = "tcp", text
    if scheme.lower() not in SCHEMES:
        raise ParameterError("--scheduler", address, f"{ADDRESS_FORM} ({scheme}:// addresses need "
                             "security or transport settings that oscadapt does not pass)")
    try:
        parts = urlsplit(f"//{rest}")
        host, port = parts.hostname, parts.port
    except ValueError:
        host = port = None
    if (not host or port is None or not 0 < port < 65536 or parts.path or parts.query
            or parts.fragment or "@" in rest):
        raise ParameterError("--scheduler", address, ADDRESS_FORM)
    return host, port, f"tcp://{rest}"


def _handshake(address: str, host: str, port: int, timeout: float) -> None:
    """Read the handshake a Dask scheduler sends on connection, within ``timeout`` seconds and
    :data:`HANDSHAKE_MAX_BYTES`; :class:`OscadaptError` saying what answered instead."""
    where = f"--scheduler {address!r}"
    deadline = time.monotonic() + timeout

    def receive(sock: socket.socket, n: int) -> bytes:
        data = b""
        while len(data) < n:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError
            sock.settimeout(left)
            part = sock.recv(n - len(data))
            if not part:
                raise ConnectionResetError("the connection was closed")
            data += part
        return data

    try:
        with socket.create_connection((host, port), timeout=timeout) as sock:
            (length,) = struct.unpack("<Q", receive(sock, 8))
            if not 8 <= length <= HANDSHAKE_MAX_BYTES:
                raise OscadaptError(f"{where}: the server there answered, but not as a Dask "
                                    "scheduler does")
            receive(sock, length)
    except OscadaptError:
        raise
    except (TimeoutError, socket.timeout):
        raise OscadaptError(f"{where}: no Dask scheduler answered within {timeout:g} s (the "
                            "address may be another kind of server, or blocked)") from None
    except OSError as exc:
        raise OscadaptError(f"{where}: no Dask scheduler answered ({exc.strerror or exc})") from None


def _connect(address: str, timeout: float):
    """A ``distributed.Client`` of the scheduler at ``address`` that has at least one worker,
    within about ``timeout`` seconds (a watchdog bounds the client's own waits)."""
    from distributed import Client

    where = f"--scheduler {address!r}"
    host, port, url = parse_scheduler(address)
    _handshake(address, host, port, timeout)
    found: dict = {}

    def connect() -> None:
        try:
            found["client"] = Client(url, timeout=timeout)
        except BaseException as exc:  # reported by the caller
            found["error"] = exc

    # the handshake above bounds the usual waits; this bounds the client's own (a server that
    # answers the handshake and then stalls): past it, the thread is left to its socket
    thread = threading.Thread(target=connect, name="oscadapt-dask-connect", daemon=True)
    thread.start()
    thread.join(2 * timeout + 1)
    if "client" not in found:
        exc = found.get("error")
        detail = f" ({type(exc).__name__}: {exc})".replace("\n", " ") if exc else ""
        raise OscadaptError(f"{where}: no Dask scheduler answered within {timeout:g} s{detail}")
    client = found["client"]
    try:
        client.wait_for_workers(1, timeout=timeout)
    except BaseException as exc:
        client.close(timeout=timeout)
        if isinstance(exc, KeyboardInterrupt):
            raise
        raise OscadaptError(f"{where}: the scheduler has no workers (none joined within "
                            f"{timeout:g} s); start some with: dask worker {address.strip()}") from None
    return client


def cpus() -> int:
    """The CPUs this process may use: the most ``--workers`` a LocalCluster gets."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


@contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None,
                scratch: str | os.PathLike | None = None):
    """A ``distributed.Client``: of a new LocalCluster of ``workers`` processes on 127.0.0.1
    (one thread each, their scratch space in ``scratch``, else in a temporary folder removed
    after), or of the scheduler at ``scheduler``.

    Raises
    ------
    OscadaptError
        For a malformed address, or when no Dask scheduler with a worker answers within
        :data:`SCHEDULER_TIMEOUT` seconds.
    """
    if workers is not None:
        import tempfile

        import dask
        from distributed import Client, LocalCluster

        if scratch is None:  # no folder of the caller's: a temporary one, removed after
            with tempfile.TemporaryDirectory(prefix="oscadapt-dask-") as tmp, \
                    dask_client(workers, scratch=tmp) as client:
                yield client
            return
        # every scratch file of the cluster (the workers' spill space and lock files) in scratch
        with dask.config.set({"temporary-directory": os.fspath(scratch)}), \
                LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                             host="127.0.0.1", dashboard_address=None, local_directory=scratch,
                             silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
            yield client
        return
    import distributed  # noqa: F401  (configures its loggers on import)

    # a lost scheduler is reported once, by ClusterLost, not by the client's logs of its retries
    quiet = [logging.getLogger(name) for name in list(logging.root.manager.loggerDict)
             if name == "distributed" or name.startswith("distributed.")]
    levels = [q.level for q in quiet]
    for q in quiet:
        q.setLevel(logging.CRITICAL)
    try:
        client = _connect(scheduler, SCHEDULER_TIMEOUT)
        try:
            yield client
        finally:
            try:
                client.close(timeout=SCHEDULER_TIMEOUT)
            except Exception:  # the scheduler is gone: nothing to close
                pass
    finally:
        for q, level in zip(quiet, levels):
            q.setLevel(level)


class ClusterLost(OscadaptError):
    """The Dask scheduler or its connection was lost while a sweep ran."""


def run_on_dask(plan: Plan, ranges: Ranges, client) -> Finished:
    """Run the chunks as tasks of a Dask cluster, yielding each as it finishes.

    Raises
    ------
    ClusterLost
        When the scheduler is lost (killed, or its connection cut): the chunks already yielded
        are whole, the others never arrive.
    """
    try:
        yield from _run_on_dask(plan, ranges, client)
    except OscadaptError:
        raise
    except BaseException as exc:  # asyncio's CancelledError is a BaseException
        from asyncio import CancelledError as AsyncCancelled
        from concurrent.futures import CancelledError

        from distributed.comm.core import CommClosedError

        if isinstance(exc, (CancelledError, AsyncCancelled, CommClosedError, OSError, TimeoutError)):
            raise ClusterLost(f"the Dask scheduler was lost mid-sweep ({type(exc).__name__})") from None
        raise


def _run_on_dask(plan: Plan, ranges: Ranges, client) -> Finished:
    from distributed import as_completed

    window = IN_FLIGHT * max(1, sum(client.nthreads().values()))
    todo = iter(ranges)
    running: dict = {}
    finished = as_completed()

    def submit(r: tuple[int, int]) -> None:
        future = client.submit(_dask_task, plan.scenario, plan.overrides(np.arange(*r)),
                               pure=False)
        running[future] = r
        finished.add(future)

    for r in islice(todo, window):
        submit(r)
    for future in finished:
        start, stop = running.pop(future)
        results = future.result()
        future.release()
        yield start, stop, results
        nxt = next(todo, None)
        if nxt is not None:
            submit(nxt)


def check_executor(workers: int | None, scheduler: str | None) -> None:
    """Refuse a bad ``workers`` / ``scheduler`` choice."""
    if workers is not None and scheduler is not None:
        raise ScenarioError("--workers and --scheduler exclude each other: give one (or neither, "
                            "to run in this process)")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, (int, np.integer))
                                or not 1 <= workers <= cpus()):
        raise ParameterError("--workers", workers, f"a whole number from 1 to {cpus()}, the CPUs "
                             "this process may use (or --scheduler, for a cluster of more)")
    if scheduler is not None:
        if not isinstance(scheduler, str) or not scheduler.strip():
            raise ParameterError("--scheduler", scheduler, ADDRESS_FORM)
        parse_scheduler(scheduler)

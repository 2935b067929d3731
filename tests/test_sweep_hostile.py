"""Sweeps and their folders under hostile and careless input, and faults (issue 16).

One test per class of defect, each over several members of its class: the folder's path policy
(symbolic links, the marker's record, temporaries), chunks that are corrupt or foreign, chunk
sizes sharing a folder, a broken definition, one key under two spellings, the dataset before
the figure, bounded waits for a scheduler, budgets before allocation, and the API's errors.
Every CLI case asserts its exit status and one line on stderr without a traceback; every API
case an :class:`oscadapt.OscadaptError` naming the argument. Cluster cases use in-process
servers and a short :data:`oscadapt.sweeps.execute.SCHEDULER_TIMEOUT`.
"""

from __future__ import annotations

import hashlib
import os
import socket
import subprocess
import sys
import threading
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import oscadapt as oa
from oscadapt.cli import main
from oscadapt.errors import BudgetError, OscadaptError, OutputError, SweepWarning
from oscadapt.output import MARKER
from oscadapt.sweeps import Plan, execute
from oscadapt.sweeps.plot import plot_sweep, wilson
from oscadapt.sweeps.spec import grid_axis, values_axis

HS = "hardening-spring"
VALUES = {"controller.p": [1.0, 2.0, 3.0, 4.0]}
ARGV = ["sweep", HS, "--values", "controller.p=1,2,3,4", "--chunk", "2"]
DEAD = 2**22 + 12345  # above Linux's default pid_max: a killed writer's pid
MIMO = str(Path(__file__).resolve().parents[1] / "examples" / "mimo-theorem1.toml")


@pytest.fixture(scope="module")
def reference() -> xr.Dataset:
    return oa.sweep(HS, values=VALUES)


def snapshot(root: Path, skip: Path | None = None) -> dict[str, str]:
    """Every entry under ``root`` (links as their target, not followed), except ``skip``."""
    found = {}
    for path in sorted(root.rglob("*")):
        if skip is not None and (path == skip or skip in path.parents):
            continue
        key = str(path.relative_to(root))
        if path.is_symlink():
            found[key] = "link -> " + os.readlink(path)
        elif path.is_file():
            found[key] = hashlib.sha1(path.read_bytes()).hexdigest()
        else:
            found[key] = "dir"
    return found


def cli(capsys, *argv: str) -> tuple[int, str]:
    code = main(list(argv))
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("oscadapt: error: "), err
    return lines[0]


def api_error(call, key: str, exc_type=OscadaptError) -> str:
    with pytest.raises(exc_type) as info:
        call()
    message = str(info.value)
    assert isinstance(info.value, OscadaptError) and key in message and "\n" not in message, message
    return message


def finished(tmp_path: Path, name: str = "s") -> Path:
    out = tmp_path / name
    oa.sweep(HS, values=VALUES, chunk=2, out=out)
    return out


# -- 1. one path policy: links, the marker's record, temporaries ---------------------------------
@pytest.mark.parametrize("name", ["chunks", "sweep.nc", "sweep.png", "sweep.json", MARKER,
                                  "chunks/runs-000000000000-000000000002.npz"])
def test_no_symbolic_link_inside_out_is_followed_or_replaced(tmp_path, capsys, name):
    out = finished(tmp_path)
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / ".keep.tmp").write_text("a user's temporary")
    (victim / f".runs-000000000000-000000000002.npz.{DEAD}.abc.tmp").write_text("looks like ours")
    target = victim if name == "chunks" else victim / ".keep.tmp"
    entry = out / name
    if entry.is_dir():
        for p in entry.iterdir():
            p.unlink()
        entry.rmdir()
    else:
        entry.unlink()
    entry.symlink_to(target)
    if name != "sweep.nc":
        (out / "sweep.nc").unlink()  # the rerun has to write
    before = snapshot(tmp_path)
    code, err = cli(capsys, *ARGV, "--out", str(out))
    assert code == 2 and "symbolic link" in one_line(err) and name.split("/")[-1] in err
    assert snapshot(tmp_path) == before
    api_error(lambda: oa.sweep(HS, values=VALUES, out=out), "symbolic link", OutputError)


@pytest.mark.parametrize("name, content", [("sweep.nc", b"mine"), ("sweep.png", b"mine"),
                                           ("sweep.json", b"{}"), ("chunks", None)])
def test_sweep_keeps_to_the_record_of_what_oscadapt_wrote(tmp_path, capsys, name, content):
    """After ``oscadapt run --out D``, a user's file at a sweep's name in D is never replaced."""
    out = tmp_path / "d"
    assert cli(capsys, "run", HS, "--out", str(out))[0] == 0
    (out / ".notes.tmp").write_text("a user's notes")
    if content is None:
        (out / name).mkdir()
    else:
        (out / name).write_bytes(content)
    before = snapshot(tmp_path)
    code, err = cli(capsys, *ARGV, "--out", str(out))
    assert code == 2 and "oscadapt did not write it" in one_line(err) and name in err
    assert snapshot(tmp_path) == before
    (out / name).rmdir() if content is None else (out / name).unlink()
    assert cli(capsys, *ARGV, "--out", str(out))[0] == 0  # beside the run's files, it is fine
    assert (out / ".notes.tmp").read_text() == "a user's notes" and (out / "sweep.nc").exists()
    assert {"hardening-spring.csv", "sweep.nc", "chunks"} <= set(
        (out / MARKER).read_text().splitlines())


def test_temporaries_are_matched_by_their_writers_names_only(tmp_path):
    out = finished(tmp_path)
    ours = [out / f".sweep.nc.{DEAD}.abc123.tmp", out / f".{MARKER}.{DEAD}.x_1.tmp",
            out / "chunks" / f".runs-000000000000-000000000002.npz.{DEAD}.q.tmp"]
    theirs = [out / ".notes.tmp", out / f".mine.csv.{DEAD}.abc123.tmp", out / ".sweep.nc.tmp",
              out / "chunks" / ".notes.tmp", out / "chunks" / f".other.{DEAD}.abc.tmp",
              out / "chunks" / "notes.txt", out / f".sweep.png.{os.getpid()}.live.tmp"]
    for p in ours + theirs:
        p.write_text("x")
    oa.sweep(HS, values=VALUES, chunk=2, out=out)
    assert not any(p.exists() for p in ours)
    assert all(p.read_text() == "x" for p in theirs)


@pytest.mark.parametrize("name, make", [("chunks", "file"), ("sweep.nc", "dir"), ("sweep.png", "dir"),
                                        ("sweep.json", "dir")])
def test_a_recorded_name_of_the_wrong_kind_is_refused_up_front(tmp_path, capsys, name, make):
    out = finished(tmp_path)
    path = out / name
    if path.is_dir():
        for p in path.iterdir():
            p.unlink()
        path.rmdir()
    else:
        path.unlink()
    path.write_text("x") if make == "file" else path.mkdir()
    before = snapshot(tmp_path)
    code, err = cli(capsys, *ARGV, "--out", str(out))
    assert code == 2 and f"{name} is not a" in one_line(err)
    assert snapshot(tmp_path) == before


def test_out_that_cannot_be_a_sweeps_folder_is_one_line(tmp_path, capsys):
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    (tmp_path / "file").write_text("x")
    for out, text in [("dangling", "symbolic link to nothing"), ("file", "is a file"),
                      (".", "did not write")]:
        code, err = cli(capsys, *ARGV, "--out", str(tmp_path / out))
        assert code == 2 and text in one_line(err)
    assert not (tmp_path / "nowhere").exists()


def test_stale_scratch_of_a_killed_cluster_is_removed_and_links_left(tmp_path):
    out = finished(tmp_path)
    marker = out / MARKER
    marker.write_text(marker.read_text() + "dask-scratch\n")  # as a run with --workers records it
    stale = out / f".dask-scratch.{DEAD}.abc.tmp"
    (stale / "worker-1").mkdir(parents=True)
    (stale / "worker-1" / "spill").write_text("x")
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "keep").write_text("x")
    (out / f".dask-scratch.{DEAD}.lnk.tmp").symlink_to(victim)
    oa.sweep(HS, values=VALUES, chunk=2, out=out)
    assert not stale.exists() and (victim / "keep").exists()
    assert (out / f".dask-scratch.{DEAD}.lnk.tmp").is_symlink()


def test_disk_full_mid_sweep_names_the_chunk_and_the_rerun_resumes(tmp_path, capsys, monkeypatch,
                                                                   reference):
    import errno

    savez, calls = np.savez, []

    def full(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        return savez(*args, **kwargs)

    monkeypatch.setattr(np, "savez", full)
    out = tmp_path / "full"
    code, err = cli(capsys, *ARGV, "--out", str(out))
    assert code == 2 and "No space left on device" in one_line(err)
    assert "runs-000000000002-000000000004.npz" in err and ".tmp" not in err
    assert sorted(p.name for p in (out / "chunks").iterdir()) == ["runs-000000000000-000000000002.npz"]
    monkeypatch.setattr(np, "savez", savez)
    code, err = cli(capsys, *ARGV, "--out", str(out))
    assert code == 0 and "(2 resumed)" in err
    with xr.open_dataset(out / "sweep.nc") as back:
        assert back.load().identical(reference)


# -- 2. chunks carry their sweep's identity and are checked when read ----------------------------
def _corrupt(path: Path, how: str, foreign: Path) -> None:
    data = dict(np.load(path))
    if how == "truncated":
        path.write_bytes(path.read_bytes()[:len(path.read_bytes()) // 2])
    elif how == "random":
        path.write_bytes(np.random.default_rng(1).bytes(path.stat().st_size))
    elif how == "empty":
        path.write_bytes(b"")
    elif how == "flipped":  # one byte of the data: the zip's CRC catches it
        raw = bytearray(path.read_bytes())
        raw[len(raw) // 2] ^= 0xFF
        path.write_bytes(bytes(raw))
    elif how == "foreign":
        path.write_bytes(foreign.read_bytes())
    elif how in ("header-claims-huge", "header-fortran"):  # a .npy header that lies
        import io
        import zipfile

        head = io.BytesIO()
        np.lib.format.write_array_header_1_0(head, {
            "descr": "<f8", "fortran_order": how == "header-fortran",
            "shape": (10**12,) if how == "header-claims-huge" else (2,)})
        with zipfile.ZipFile(path, "w") as archive:
            for k, v in data.items():
                member = io.BytesIO()
                np.save(member, v)
                archive.writestr(f"{k}.npy", head.getvalue() + b"\0" * 16 if k == "err_final"
                                 else member.getvalue())
    else:
        if how == "short":
            data["err_final"] = data["err_final"][:1]
        elif how == "missing":
            del data["status"]
        elif how == "object":
            data["err_final"] = np.array([object(), object()], dtype=object)
        elif how == "dtype":
            data["steps"] = data["steps"].astype(np.float32)
        elif how == "renamed":
            data["runs"] = np.array([2, 4])
        elif how == "extra":
            data["more"] = np.zeros(2)
        elif how == "compressed-huge":
            data["err_final"] = np.zeros(10_000_000)
        with open(path, "wb") as fh:
            (np.savez_compressed if how == "compressed-huge" else np.savez)(fh, **data)


@pytest.mark.parametrize("how", ["truncated", "random", "empty", "flipped", "foreign", "short",
                                 "missing", "object", "dtype", "renamed", "extra",
                                 "compressed-huge", "header-claims-huge", "header-fortran"])
def test_corrupt_or_foreign_chunks_are_recomputed_with_a_warning(tmp_path, capsys, reference, how):
    out = finished(tmp_path)
    other = tmp_path / "other"
    oa.sweep(HS, values={"controller.p": [5.0, 6.0, 7.0, 8.0]}, chunk=2, out=other)
    name = "runs-000000000000-000000000002.npz"
    _corrupt(out / "chunks" / name, how, other / "chunks" / name)
    (out / "sweep.nc").unlink()
    code, err = cli(capsys, *ARGV, "--out", str(out))
    lines = err.strip().splitlines()
    assert code == 0 and len(lines) == 2, err
    assert lines[0].startswith("oscadapt: warning: ") and name in lines[0] and "recomputed" in lines[0]
    assert "4 runs (2 resumed)" in lines[1]
    with xr.open_dataset(out / "sweep.nc") as back:
        assert back.load().identical(reference)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # fixed now: no warning again
        assert oa.sweep(HS, values=VALUES, chunk=2, out=out).identical(reference)


def test_chunk_names_that_are_not_files_are_refused(tmp_path, capsys):
    out = finished(tmp_path)
    (out / "chunks" / "runs-000000000002-000000000004.npz").unlink()
    (out / "chunks" / "runs-000000000002-000000000004.npz").mkdir()
    code, err = cli(capsys, *ARGV, "--out", str(out))
    assert code == 2 and "runs-000000000002-000000000004.npz is not a file" in one_line(err)


def test_two_runs_with_different_chunks_share_a_folder(tmp_path, reference):
    """Run ranges are not an identity: two processes of one sweep, --chunk 1 and --chunk 3, at
    once into one folder, both finish with the same dataset, and the folder stays usable."""
    out = tmp_path / "c"
    argv = [sys.executable, "-m", "oscadapt", *ARGV[:-2], "--out", str(out)]
    procs = [subprocess.Popen(argv + ["--chunk", c], stderr=subprocess.PIPE, text=True)
             for c in ("1", "3")]
    for p in procs:
        assert p.wait(300) == 0, p.stderr.read()
        assert "warning" not in p.stderr.read()
    with xr.open_dataset(out / "sweep.nc") as back:
        assert back.load().identical(reference)
    assert oa.sweep(HS, values=VALUES, chunk=2, out=out).identical(reference)


def test_two_different_sweeps_started_at_once_into_one_new_folder(tmp_path):
    """One of them takes the folder; the other is refused naming what differs, and nothing of
    it is in the folder."""
    out = tmp_path / "j"
    base = [sys.executable, "-m", "oscadapt", "sweep", HS, "--out", str(out), "--values"]
    procs = [subprocess.Popen(base + [f"controller.p={v}"], stderr=subprocess.PIPE, text=True)
             for v in ("1,2,3", "4,5,6")]
    codes = sorted(p.wait(300) for p in procs)
    errs = [p.stderr.read() for p in procs]
    assert codes == [0, 2], errs
    assert any("holds a different sweep" in e and len(e.strip().splitlines()) == 1 for e in errs)
    assert [p.name for p in (out / "chunks").iterdir()] == ["runs-000000000000-000000000003.npz"]


def test_sigint_mid_sweep_exits_130_leaves_whole_chunks_and_resumes(tmp_path):
    import signal
    import time

    out = tmp_path / "i"
    # 500 chunks of one run each (about 20 ms a chunk here: 10 s in all), so the sweep cannot
    # finish between the second chunk and the signal (with 200 runs in chunks of 5 it once did,
    # on a loaded machine)
    argv = [sys.executable, "-c", "import signal, sys; signal.signal(signal.SIGINT, "
            "signal.default_int_handler); from oscadapt.cli import main; sys.exit(main(sys.argv[1:]))",
            "sweep", HS, "--grid", "controller.p=0.5:4:500", "--chunk", "1", "--out", str(out)]
    proc = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120

    def written() -> int:  # whole chunks (a chunk being written is a .tmp file, removed by Ctrl-C)
        return len(list((out / "chunks").glob("*.npz"))) if (out / "chunks").is_dir() else 0

    while written() < 2:
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(60) == 130 and proc.stderr.read().strip() == "oscadapt: interrupted"
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]
    done = written()
    assert 2 <= done < 500 and done == len(list((out / "chunks").iterdir()))
    ds = oa.sweep(HS, grid={"controller.p": "0.5:4:500"}, chunk=1, out=out)
    assert ds.identical(oa.sweep(HS, grid={"controller.p": "0.5:4:500"}))


@pytest.mark.parametrize("text", ["[1, 2]", "null", "{}", '{"scenario": 1}', "7", '"sweep"',
                                  "\udcff", "[" * 100_000, '{"scenario": "x", "scenario_data": [],'
                                  ' "axes": [], "seed": 0}'])
def test_a_broken_definition_is_one_line(tmp_path, capsys, text):
    out = finished(tmp_path)
    (out / "sweep.json").write_bytes(text.encode("utf-8", "surrogateescape"))
    code, err = cli(capsys, *ARGV, "--out", str(out))
    assert code == 2 and "sweep.json is not the definition of a sweep" in one_line(err)
    (out / "sweep.json").unlink()
    (out / "sweep.json").mkdir()
    code, err = cli(capsys, *ARGV, "--out", str(out))
    assert code == 2 and "sweep.json is not a file" in one_line(err)


# -- 3. one key, one spelling ----------------------------------------------------------------------
def test_an_array_entry_has_one_spelling():
    sc = oa.load_scenario(MIMO)
    for a, b in [("plant.A[0][0]", "plant.A[00][0]"), ("plant.A[0][0]", "plant.A[0][000]"),
                 ("plant.A[1][2]", " plant.A[01][2] "), ("plant.b", "plant.b ")]:
        with pytest.raises(OscadaptError, match=r"is given as more than one axis"):
            Plan(sc, [values_axis(a, "0.1,0.2"), grid_axis(b, "0.1:0.2:2")])
    plan = Plan(sc, [values_axis("plant.A[002][0000]", "0.1,0.2")])
    assert plan.dims == ("plant.A[2][0]",)
    for key in ["plant.A[\u0660][0]", "plant.A[0x0][0]", "plant.A[-0][0]", "plant.A[ 0][0]"]:
        api_error(lambda: Plan(sc, [values_axis(key, "0.1")]), "not a dotted key")


# -- 4. the dataset before the figure; figures of every outcome ------------------------------------
def test_a_figure_error_is_a_warning_never_a_lost_study(tmp_path, capsys, monkeypatch, reference):
    from oscadapt.sweeps import plot

    def broken(ds, fh):
        raise ValueError("cannot draw\nthis")

    monkeypatch.setattr(plot, "plot_sweep", broken)
    out = tmp_path / "f"
    code, err = cli(capsys, *ARGV, "--out", str(out))
    lines = err.strip().splitlines()
    assert code == 0 and len(lines) == 2 and lines[0].startswith("oscadapt: warning: ")
    assert "sweep.png could not be drawn (ValueError: cannot draw this)" in lines[0]
    assert not (out / "sweep.png").exists() and not list(out.glob(".sweep.png*"))
    with xr.open_dataset(out / "sweep.nc") as back:
        assert back.load().identical(reference)
    with pytest.warns(SweepWarning, match="could not be drawn"):
        assert oa.sweep(HS, values=VALUES, out=out).identical(reference)


def test_wilson_interval_holds_its_fraction_for_every_count():
    n = np.arange(1, 2001)
    for k in (np.zeros_like(n), n, n // 3):
        lo, hi = wilson(k, n)
        assert np.all((0 <= lo) & (lo <= k / n) & (k / n <= hi) & (hi <= 1))


def _dataset(dims: dict[str, int], coords: dict[str, np.ndarray], converged: bool | None,
             value: float | None = None) -> xr.Dataset:
    shape = tuple(dims.values())
    rng = np.random.default_rng(0)
    err = rng.lognormal(-4, 2, shape) if value is None else np.full(shape, value)
    conv = err < 0.01 if converged is None else np.full(shape, converged)
    data = {"converged": conv, "err_final": err, "settle_time": np.full(shape, value or 3.0),
            "max_abs_u": err, "max_abs_gain": err, "diverged": ~conv}
    c = {d: (d, coords.get(d, np.linspace(0, 1, n)), {"axis": f"--values {d}"})
         for d, n in dims.items() if d != "sample"}
    return xr.Dataset({k: (tuple(dims), v) for k, v in data.items()}, coords=c)


@pytest.mark.parametrize("dims", [{"sample": 1}, {"sample": 3}, {"sample": 613}, {"a": 2, "sample": 10},
                                  {"a": 2}, {"a": 2, "b": 2}])
@pytest.mark.parametrize("converged", [True, False])
@pytest.mark.parametrize("coords, value", [({}, None), ({"a": np.array([-1.7e308, 1.7e308])}, None),
                                           ({"a": np.array([1e308, 1.7e308])}, 1.7e308),
                                           ({"a": np.array([5e-324, 1e-323])}, 1.0000000000000002),
                                           ({}, np.inf), ({}, np.nan)])
def test_figures_of_every_outcome_are_drawn(tmp_path, dims, converged, coords, value):
    """All or none converged, huge, tiny, infinite and NaN values: a figure, and no warning."""
    import io

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        buf = io.BytesIO()
        plot_sweep(_dataset(dims, coords, converged, value), buf)
    assert buf.getvalue()[:4] == b"\x89PNG"


def test_huge_axis_values_give_a_dataset_and_a_figure(tmp_path, capsys):
    out = tmp_path / "h"
    code, err = cli(capsys, "sweep", HS, "--values", "initial.r=-1.7e308,1.7e308", "--out", str(out))
    assert code == 0 and len(err.strip().splitlines()) == 1 and "warning" not in err, err
    assert (out / "sweep.png").read_bytes()[:4] == b"\x89PNG" and (out / "sweep.nc").exists()


# -- 5. a bounded wait for any scheduler ---------------------------------------------------------
class Server:
    """A TCP server on 127.0.0.1 that accepts and then: stays silent, sends a banner, claims a
    huge frame, answers HTTP-like garbage once spoken to, or closes."""

    def __init__(self, kind: str):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.kind, self.conns = kind, []
        self.address = f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(conn)
            if self.kind == "banner":
                conn.sendall(b"SSH-2.0-OpenSSH_9.6\r\n")
            elif self.kind == "huge-frame":
                conn.sendall((2**62).to_bytes(8, "little"))
            elif self.kind == "short-frame":
                conn.sendall((100).to_bytes(8, "little") + b"x" * 10)  # then nothing
            elif self.kind == "close":
                conn.close()

    def close(self) -> None:
        self.sock.close()
        for c in self.conns:
            c.close()


def bounded(call, seconds: float = 60):
    """Run ``call`` in a thread; fail (not hang) if it has not returned in ``seconds``."""
    found = {}

    def target():
        try:
            found["value"] = call()
        except BaseException as exc:
            found["error"] = exc

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(seconds)
    assert not thread.is_alive(), f"still waiting after {seconds} s"
    if "error" in found:
        raise found["error"]
    return found["value"]


class HTTPServer:
    """An HTTP server on 127.0.0.1 (it waits for a request line that Dask never sends)."""

    def __init__(self):
        import http.server

        self.server = http.server.ThreadingHTTPServer(("127.0.0.1", 0),
                                                      http.server.BaseHTTPRequestHandler)
        self.address = f"tcp://127.0.0.1:{self.server.server_address[1]}"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


@pytest.mark.parametrize("kind", ["silent", "banner", "huge-frame", "short-frame", "close", "http"])
def test_a_scheduler_that_is_not_one_is_refused_in_bounded_time(tmp_path, monkeypatch, kind):
    monkeypatch.setattr(execute, "SCHEDULER_TIMEOUT", 1)
    server = HTTPServer() if kind == "http" else Server(kind)
    out = tmp_path / "s"
    try:
        message = api_error(lambda: bounded(lambda: oa.sweep(HS, values=VALUES, scheduler=server.address,
                                                              out=out)), "--scheduler")
    finally:
        server.close()
    assert "answered" in message
    assert not out.exists()  # refused before the folder is created


def test_a_scheduler_without_workers_is_refused_and_one_lost_mid_sweep_is_one_line(
        tmp_path, monkeypatch, capsys):
    from distributed import LocalCluster

    from oscadapt.sweeps import store

    monkeypatch.setattr(execute, "SCHEDULER_TIMEOUT", 1)
    kw = dict(n_workers=0, processes=False, protocol="tcp", host="127.0.0.1",
              dashboard_address=None)
    with LocalCluster(**kw) as empty:
        message = api_error(lambda: bounded(lambda: oa.sweep(HS, values=VALUES, scheduler=empty.scheduler_address,
                                                              out=tmp_path / "e")), "no workers")
        assert "dask worker" in message and not (tmp_path / "e").exists()
    import dask

    kw["n_workers"] = 1
    # the worker left without its scheduler gives up after 1 s, not the default 30 s
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}), \
            LocalCluster(**kw, threads_per_worker=1) as cluster:
        write = store.Store.write_chunk

        def write_then_lose(self, start, stop, results):
            write(self, start, stop, results)
            if start == 0:
                cluster.sync(cluster.scheduler.close)

        monkeypatch.setattr(store.Store, "write_chunk", write_then_lose)
        out = tmp_path / "l"
        code, err = bounded(lambda: cli(capsys, *ARGV[:-1], "1", "--scheduler",
                                        cluster.scheduler_address, "--out", str(out)))
    assert code == 1 and "scheduler was lost mid-sweep" in one_line(err) and "resumes" in err
    monkeypatch.setattr(store.Store, "write_chunk", write)
    code, err = cli(capsys, *ARGV, "--out", str(out))
    assert code == 0 and "resumed)" in err and "(0 resumed)" not in err


@pytest.mark.parametrize("address", ["garbage", "tls://127.0.0.1:8786", "ucx://127.0.0.1:8786",
                                     "inproc://x", "http://127.0.0.1:80", "tcp://127.0.0.1",
                                     "tcp://:8786", "tcp://127.0.0.1:0", "tcp://127.0.0.1:70000",
                                     "tcp://127.0.0.1:87a6", "127.0.0.1:8786/path", "tcp://",
                                     "tcp://[::1", "tcp://u:p@127.0.0.1:8786",
                                     "tcp://127.0.0.1:8786#x", "tcp://127.0.0.1:8786?a=1", "  "])
def test_malformed_scheduler_addresses_are_one_line(tmp_path, capsys, address):
    out = tmp_path / "m"
    code, err = cli(capsys, *ARGV, "--scheduler", address, "--out", str(out))
    line = one_line(err)
    assert code == 2 and "--scheduler" in line and "is not allowed" in line
    assert "answered" not in line and not out.exists()


def test_dask_leaves_no_scratch_outside_out(tmp_path, monkeypatch, reference):
    import tempfile

    system = tmp_path / "system-tmp"
    system.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(system))
    monkeypatch.setenv("TMPDIR", str(system))
    out = tmp_path / "w"
    assert oa.sweep(HS, values=VALUES, workers=1, chunk=2, out=out).identical(reference)
    assert list(system.iterdir()) == []
    assert not [p for p in out.iterdir() if "dask" in p.name]
    assert oa.sweep(HS, values=VALUES, workers=1).identical(reference)  # no out: cleaned
    assert list(system.iterdir()) == []


# -- 6. sizes checked before allocation ----------------------------------------------------------
@pytest.mark.parametrize("argv, names", [
    (["--sample", "plant.b=uniform:2:4", "--samples", "10000000000"], "--max-runs"),
    (["--grid", "controller.p=0.5:4:1000000000000"], "--max-runs"),
    (["--grid", "controller.p=0.5:4:20000", "--grid", "controller.lambda3=1:9:20000"], "--max-runs"),
    (["--grid", "controller.p=0.5:4:100", "--max-memory-mb", "1",
      "--sample", "plant.b=uniform:2:4", "--samples", "1000"], "--max-memory-mb"),
    (["--grid", "controller.p=0.5:4:3", "--max-runs", "2"], "--max-runs 2"),
    (["--grid", "controller.p=0.5:4:1000000", "--chunk", "1"], "--chunk"),
    (["--grid", "controller.p=0.5:4:3", "--workers", "1000"], "--workers"),
    (["--grid", "controller.p=0.5:4:3", "--max-runs", "0"], "--max-runs"),
    (["--sample", "plant.b=uniform:-1e308:1e308", "--samples", "3"], "--sample plant.b"),
    (["--sample", "plant.b=normal:1e308:1e308", "--samples", "30"], "--sample plant.b"),
    (["--sample", "plant.b=lognormal:1:1e300", "--samples", "3"], "--sample plant.b"),
    (["--grid", "controller.p=1e308:-1e308:3"], "--grid controller.p"),
    (["--grid", "controller.p=-1.7e308:1.7e308:2"], "--grid controller.p"),
])
def test_sizes_are_checked_before_allocation(tmp_path, capfd, argv, names):
    out = tmp_path / "z"
    code = main(["sweep", HS, *argv, "--out", str(out)])
    err = capfd.readouterr().err  # the file descriptor: numpy's warnings would show here
    assert code == 2 and names in one_line(err) and "Warning" not in err, err
    assert not out.exists()


def test_budgets_name_the_number_and_raising_them_admits_the_plan():
    sc = oa.load_scenario(HS)
    axes = [grid_axis("controller.p", "0.5:4:20000"), grid_axis("controller.lambda3", "1:9:20000")]
    message = api_error(lambda: Plan(sc, axes), "--max-runs", BudgetError)
    assert "400000000 runs (20000 x 20000)" in message and "10000000" in message
    message = api_error(lambda: Plan(sc, axes, max_runs=4 * 10**8), "--max-memory-mb", BudgetError)
    assert "MiB" in message
    plan = Plan(sc, [grid_axis("controller.p", "0.5:4:20000")], max_runs=20000, max_memory_mb=10)
    assert plan.size == 20000 and plan.grid_axes[0].values.size == 20000


# -- 7. the API raises only OscadaptError subclasses ---------------------------------------------
@pytest.mark.parametrize("kw, key", [
    (dict(grid={"controller.p": 5}), "grid controller.p"),
    (dict(grid=[("controller.p", "1:2:2")]), "grid"),
    (dict(values={"plant.b": 3.0}), "values plant.b"),
    (dict(values={"plant.b": None}), "values plant.b"),
    (dict(values={"plant.b": np.ones((2, 2))}), "values plant.b"),
    (dict(values={"plant.b": [True]}), "values plant.b"),
    (dict(values={5: [1.0]}), "values key"),
    (dict(grid={None: "1:2:2"}), "grid key"),
    (dict(values="plant.b=1"), "values"),
    (dict(samples={"plant.b": 5}, n=3), "samples plant.b"),
    (dict(samples={"plant.b": "uniform:2:4"}, n=10**10), "--max-runs"),
    (dict(grid={"controller.p": "0.5:4:1000000000000"}), "--max-runs"),
    (dict(values=VALUES, out=123), "--out"),
    (dict(values=VALUES, out=""), "--out"),
    (dict(values=VALUES, out=b"dir"), "--out"),
    (dict(values=VALUES, out="a\0b"), "--out"),
    (dict(values=VALUES, chunk=2.0), "--chunk"),
    (dict(values=VALUES, workers=10**6), "--workers"),
    (dict(values=VALUES, scheduler=8786), "--scheduler"),
    (dict(values=VALUES, max_runs=2.5), "--max-runs"),
    (dict(values=VALUES, max_memory_mb=True), "--max-memory-mb"),
])
def test_api_bad_arguments_raise_oscadapt_errors(kw, key):
    api_error(lambda: oa.sweep(HS, **kw), key)

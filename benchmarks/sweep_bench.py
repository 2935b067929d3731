"""Benchmarks of ``oscadapt sweep`` (issue 9); each call appends a section to SWEEP_RESULTS.md.

    python benchmarks/sweep_bench.py million   # 1 000 000-run hardening-spring grid, and a
                                               # 100 000-run one: wall time, peak memory
    python benchmarks/sweep_bench.py cluster   # 100 000 runs: 2-worker LocalCluster vs threads
    python benchmarks/sweep_bench.py chunk     # the cost per chunk
    python benchmarks/sweep_bench.py all

Each sweep runs in a child process (``oscadapt sweep ... --out`` in a temporary folder), so its
wall time includes start-up and writing sweep.nc and sweep.png, and its peak memory is the
child's maximum resident set. Ratios compare runs made one after the other in this call; the
machine may be shared, so its load average is recorded beside them.
"""

from __future__ import annotations

import datetime
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "SWEEP_RESULTS.md"
SCENARIO = "hardening-spring"


def grid(n_lambda: int, n_p: int) -> list[str]:
    """The benchmark's grid: lambda3 log-spaced over [1, 100], p over [0.5, 4]."""
    return ["--grid", f"controller.lambda3=1:100:{n_lambda}:log", "--grid", f"controller.p=0.5:4:{n_p}"]


def run_child(args: list[str]) -> tuple[float, float, float, str]:
    """(wall seconds, CPU seconds of the child and its descendants, peak resident MiB of the
    child, its final stderr line) of ``oscadapt sweep`` in a child process."""
    code = ("import resource, sys; from oscadapt.cli import main; rc = main(sys.argv[1:]); "
            "print('MAXRSS', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr); "
            "sys.exit(rc)")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", code, "sweep", SCENARIO, *args, "--out",
                               f"{tmp}/out"], capture_output=True, text=True)
        wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if proc.returncode:
        raise RuntimeError(proc.stderr)
    lines = proc.stderr.strip().splitlines()
    rss = next(float(line.split()[1]) / 1024 for line in lines if line.startswith("MAXRSS"))
    return wall, cpu, rss, next(line for line in lines if line.startswith("sweep "))


def header() -> str:
    import numba
    import numpy

    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return (f"\n## {{title}} ({datetime.datetime.now().isoformat(timespec='seconds')})\n\n"
            f"- Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
            f"load average before: {load}; Python {platform.python_version()}, numpy "
            f"{numpy.__version__}, numba {numba.__version__}\n")


def bench_million() -> str:
    out = header().format(title="1 000 000-run hardening-spring grid, this process's threads")
    out += "\n| runs | grid | wall time | peak memory | per run |\n|---|---|---|---|---|\n"
    for n_lambda, n_p in ((100, 1000), (1000, 1000)):
        n = n_lambda * n_p
        wall, _, rss, line = run_child(grid(n_lambda, n_p))
        out += (f"| {n:,} | lambda3 {n_lambda} x p {n_p} | {wall:.0f} s | {rss:.0f} MiB | "
                f"{wall / n * 1e3:.3f} ms |\n")
        print(line, flush=True)
    return out + ("\nAims: under 10 minutes and 2 GiB for 1 000 000 runs, memory flat in the number "
                  "of runs (compare the two rows).\n")


def bench_cluster(n_lambda: int = 100, n_p: int = 1000) -> str:
    n = n_lambda * n_p
    out = header().format(title=f"{n:,} runs: 2-worker LocalCluster vs this process's threads")
    here, here_cpu, _, line_here = run_child(grid(n_lambda, n_p))
    print(line_here, flush=True)
    cluster, cluster_cpu, _, line_cluster = run_child(grid(n_lambda, n_p) + ["--workers", "2"])
    print(line_cluster, flush=True)
    return out + (f"\n| executor | wall time (start-up included) | CPU time (all processes) |\n"
                  f"|---|---|---|\n| this process, numba threads | {here:.1f} s | {here_cpu:.1f} s |\n"
                  f"| --workers 2 (LocalCluster, 2 processes x 1 thread, 127.0.0.1) | {cluster:.1f} s "
                  f"| {cluster_cpu:.1f} s |\n"
                  f"\nRatio cluster / threads: **{cluster / here:.2f}x** in wall time (aim: at most "
                  f"1.25x), {cluster_cpu / here_cpu:.2f}x in CPU time.\n")


def bench_chunk(n_lambda: int = 20, n_p: int = 500) -> str:
    """Wall time of one sweep at several chunk sizes; the slope against the number of chunks is
    the cost of a chunk (its scenario builds, batch set-up and checkpoint file)."""
    n = n_lambda * n_p
    out = header().format(title=f"cost per chunk ({n:,} runs)")
    out += "\n| --chunk | chunks | wall time |\n|---|---|---|\n"
    points = []
    for chunk in (5000, 1000, 250, 50):
        wall, _, _, line = run_child(grid(n_lambda, n_p) + ["--chunk", str(chunk)])
        chunks = -(-n // chunk)
        points.append((chunks, wall))
        out += f"| {chunk} | {chunks} | {wall:.1f} s |\n"
        print(line, flush=True)
    (c0, w0), (c1, w1) = points[0], points[-1]
    per_chunk = (w1 - w0) / (c1 - c0)
    return out + (f"\nCost per chunk (slope between {c0} and {c1} chunks): **{per_chunk * 1e3:.0f} ms**, "
                  f"i.e. {per_chunk / (w0 / n) :.0f} runs' worth at this sweep's mean cost per run.\n")


BENCHES = {"million": bench_million, "cluster": bench_cluster, "chunk": bench_chunk}


def main(argv: list[str]) -> None:
    names = list(BENCHES) if argv == ["all"] else argv
    if not names or any(n not in BENCHES for n in names):
        sys.exit(f"usage: {sys.argv[0]} {{{'|'.join(BENCHES)}|all}} ...")
    if not RESULTS.exists():
        RESULTS.write_text("# Benchmarks of oscadapt sweep\n\nAppended by "
                           "`python benchmarks/sweep_bench.py`; newest last.\n")
    for name in names:
        section = BENCHES[name]()
        with RESULTS.open("a") as fh:
            fh.write(section)
        print(section)


if __name__ == "__main__":
    main(sys.argv[1:])

"""Sweeps on Dask (a LocalCluster; a scheduler and a worker as separate processes, on 127.0.0.1)
and sweeps killed with SIGKILL at random moments, then resumed."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import oscadapt as oa
from oscadapt.errors import OscadaptError

HS = "hardening-spring"
KW = dict(values={"controller.lambda3": [2.0, 20.0, 200.0]}, samples={"plant.b": "uniform:2:4"},
          n=20, seed=11)
DASK = str(Path(sys.executable).with_name("dask"))


@pytest.fixture(scope="module")
def reference():
    return oa.sweep(HS, **KW)


def test_local_cluster_gives_the_same_dataset(reference, tmp_path):
    ds = oa.sweep(HS, workers=2, chunk=7, out=tmp_path / "d", **KW)
    assert ds.identical(reference)
    with xr.open_dataset(tmp_path / "d" / "sweep.nc") as back:
        assert back.load().identical(reference)
    assert oa.sweep(HS, workers=1, chunk=60, **KW).identical(reference)


def test_unreachable_scheduler_is_refused_quickly(capsys, tmp_path):
    from oscadapt.cli import main

    t0 = time.perf_counter()
    code = main(["sweep", HS, "--grid", "controller.p=1:2:2", "--scheduler", "tcp://127.0.0.1:9",
                 "--out", str(tmp_path / "s")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "--scheduler 'tcp://127.0.0.1:9'" in err
    assert time.perf_counter() - t0 < 10


def _wait_for(path: Path, seconds: float) -> None:
    end = time.monotonic() + seconds
    while not path.exists():
        if time.monotonic() > end:
            raise TimeoutError(f"{path} did not appear")
        time.sleep(0.1)


@pytest.mark.slow
def test_scheduler_and_worker_as_separate_processes(reference, tmp_path):
    file = tmp_path / "scheduler.json"
    common = ["--no-dashboard", "--host", "127.0.0.1"]
    procs = [subprocess.Popen([DASK, "scheduler", "--port", "0", "--scheduler-file", str(file),
                               *common], stderr=subprocess.DEVNULL)]
    try:
        _wait_for(file, 30)
        procs.append(subprocess.Popen([DASK, "worker", "--scheduler-file", str(file), "--nthreads",
                                       "2", *common], stderr=subprocess.DEVNULL))
        address = json.loads(file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        ds = oa.sweep(HS, scheduler=address, chunk=9, **KW)
        assert ds.identical(reference)
    finally:
        for p in reversed(procs):
            p.terminate()
            p.wait(30)


@pytest.mark.slow
def test_sigkill_at_random_moments_then_resume_gives_the_same_dataset(tmp_path):
    grid = {"controller.lambda3": "1:100:20:log", "controller.p": "0.5:4:80"}
    axes = [a for k, v in grid.items() for a in ("--grid", f"{k}={v}")]
    out = tmp_path / "k"
    argv = [sys.executable, "-m", "oscadapt.cli", "sweep", HS, *axes, "--chunk", "40",
            "--out", str(out)]
    reference = oa.sweep(HS, grid=grid)
    seed = int(os.environ.get("SWEEP_KILL_SEED", time.time_ns() % 10_000))
    rng = random.Random(seed)
    kills = 0
    for _ in range(8):  # each start resumes; one that finishes before its kill ends the loop
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            proc.wait(rng.uniform(0.1, 2.5))
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            kills += 1
        else:
            break
    final = subprocess.run(argv, capture_output=True, text=True)
    assert final.returncode == 0, final.stderr
    assert kills >= 1, f"no kill landed (seed {seed})"
    with xr.open_dataset(out / "sweep.nc") as back:
        assert back.load().identical(reference), f"seed {seed}"
    done = sorted((out / "chunks").iterdir())
    assert sum(int(p.stem.split("-")[2]) - int(p.stem.split("-")[1]) for p in done) == 1600
    print(f"seed {seed}: {kills} kills")


def test_worker_errors_come_back_as_one_line():
    """An error a chunk raises on a worker comes back as the same one-line message."""
    from oscadapt.sweeps import execute

    with execute.dask_client(workers=1) as client:
        future = client.submit(execute._dask_task, oa.load_scenario(HS),
                               {"plant.b": np.array([np.nan])})
        with pytest.raises(OscadaptError, match=r"^plant\.b(\[\d+\])? = .*nan.* is not allowed: expected (a )?finite"):
            future.result()

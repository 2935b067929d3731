"""Hostile input and faults (issue 8): the compiled engine's side, pending its new version.

The engine-independent side (validation, budgets checked before any engine runs, the
``SolverOptions`` fields, the reference engine) is in ``test_hostile.py`` and holds already.
What the fast engine (``oscadapt.sim.fast``: ``simulate_fast`` and ``simulate_many``) is
expected to do, exactly:

- **Divergence at the start and at every step.** A state beyond ``solver.divergence_bound``
  (or non-finite) at t = 0 stops the run there: ``status == "diverged"``, ``t_stop == 0.0``,
  one sample (t = 0, the initial state, every column), message starting
  ``"diverged at t = 0: the initial state r = 1e+09 exceeds the divergence bound 1e+06"``
  (the reference engine's wording). In a batch the run's summary status is ``"diverged"``,
  ``diverged`` True and ``t_diverged`` 0.0.
- **Runs that stop before their first step** (``solver.atol=1e-300``,
  ``controller.lambda3=1e300``) never raise (no ZeroDivisionError, no SystemError in a batch):
  status ``"diverged"`` with ``"integration failed at t = 0"`` and the initial sample.
- **Budgets stop the run with a status, never an exception.** ``solver.max_steps`` (the
  accepted steps of the run) and ``solver.min_step`` (10 steps in a row shorter than it;
  0 = off) stop with ``status == "failed"``, the samples up to there kept, and the messages
  ``"stopped at t = {t:.6g} after solver.max_steps = {n} steps; raise solver.max_steps if
  this is expected"`` and ``"stopped at t = {t:.6g}: 10 steps in a row shorter than
  solver.min_step = {h:g}"``. Zeno switching and more than ``solver.max_events`` events are
  also ``status == "failed"`` with the trajectory kept (they raised ``SimulationError``), with
  the reference engine's messages (``"more than solver.max_events = {n} switching events by
  t = ..."``). Batch summary statuses: ``"failed"`` for these (the codes ``zeno`` and
  ``max_events`` may stay as distinct names if preferred; then the docstring of
  ``BatchSummary`` says so).
- **The event log is not allocated from ``solver.max_events``**: it grows (or is sized from
  what the run needs), so ``max_events=10**8`` with the default ``solver.max_memory_mb``
  allocates nothing large; ``Schedule.check_budget`` already refuses ``max_events`` whose
  log would pass ``solver.max_memory_mb`` (32 bytes an event), before any engine runs.
- **The new ``SolverOptions`` fields** ``min_step`` (float >= 0, default 0.0), ``max_steps``
  (int, default 10 000 000), ``max_samples`` (int, default 1 000 000) and ``max_memory_mb``
  (float, default 4096) are read by the fast engine (``min_step`` and ``max_steps`` encoded
  in the option row), and can vary in a batch; integer options may arrive as integral floats
  (``1000.0``) from an override array and are accepted (``errors.check_integer``).
- **Ctrl-C** inside the compiled kernel: checked every few thousand steps of a run and between
  chunks of a batch; stops within a second, ``KeyboardInterrupt`` raised in Python, the CLI
  exits 130 with ``"oscadapt: interrupted"`` and no partial file.
- ``oscadapt.simulate_many`` checks its arguments first (``oscadapt._check_batch``): the
  kernel receives plain lists of Python numbers, all validated at their extremes.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

import oscadapt as oa
from oscadapt.cli import main
from oscadapt.output import MARKER




def _sc(**overrides):
    return oa.load_scenario("hardening-spring").with_overrides(overrides)


def _fast(sc):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", oa.DivergenceWarning)
        return oa.simulate(sc, engine="fast")


@pytest.mark.parametrize("overrides", [{"initial.r": 1e9}, {"solver.divergence_bound": 0.5},
                                       {"initial.rdot": -2e6}])
def test_fast_state_beyond_the_bound_at_the_start(overrides):
    traj = _fast(_sc(**overrides))
    ref = _fast_reference(_sc(**overrides))
    assert traj.status == "diverged" and traj.t_stop == 0.0 and traj.t.tolist() == [0.0]
    assert traj.columns == ref.columns and traj.message == ref.message


def _fast_reference(sc):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", oa.DivergenceWarning)
        return oa.simulate(sc)


def test_fast_bound_crossed_from_below():
    traj = _fast(_sc(**{"solver.divergence_bound": 2.5}))
    assert traj.diverged and 0 < traj.t_stop < 40


def test_batch_divergence_at_the_start():
    s = oa.simulate_many("hardening-spring", {"initial.r": [0.5, 1e9]}, summary=True)
    assert s.status.tolist() == ["ok", "diverged"] and s.t_diverged[1] == 0.0
    trajs = oa.simulate_many("hardening-spring", {"initial.r": [0.5, 1e9]})
    assert trajs[1].diverged and trajs[1].t.tolist() == [0.0]


@pytest.mark.parametrize("overrides", [{"solver.atol": 1e-300}, {"controller.lambda3": 1e300}])
def test_fast_failure_before_the_first_sample(overrides):
    traj = _fast(_sc(**overrides))
    assert traj.stopped and len(traj.t) >= 1 and traj.columns == _fast(_sc()).columns


def test_batch_with_a_run_failing_at_once():
    s = oa.simulate_many("hardening-spring", {"solver.atol": [1e-10, 1e-300]}, summary=True)
    assert s.status[0] == "ok" and s.status[1] in ("diverged", "failed")


def test_fast_step_budget_and_min_step():
    traj = _fast(_sc(**{"solver.max_step": 1.0, "solver.max_steps": 100}))
    assert traj.status == "failed" and "solver.max_steps = 100" in traj.message and traj.t_stop < 40
    traj = _fast(_sc(**{"solver.min_step": 0.04}))
    assert traj.status == "failed" and "solver.min_step = 0.04" in traj.message


def test_fast_max_events_keeps_the_trajectory():
    traj = _fast(oa.load_scenario("input-relay").with_overrides({"solver.max_events": 10}))
    assert traj.status == "failed" and "solver.max_events = 10" in traj.message and len(traj.t) > 1


def test_fast_event_log_is_not_allocated_from_max_events():
    import resource

    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    _fast(_sc(**{"solver.max_events": 100_000_000}))
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 500_000  # KiB


def test_batch_can_vary_max_events():
    s = oa.simulate_many("input-relay", {"solver.max_events": np.array([10.0, 100_000.0])}, summary=True)
    assert s.status.tolist()[1] == "ok" and s.status[0] != "ok"


def test_cli_fast_divergence_at_start_exits_1(tmp_path, capsys):
    code = main(["run", "hardening-spring", "--engine", "fast", "--set", "initial.r=1e9", "--out", str(tmp_path)])
    assert code == 1 and "diverged at t = 0" in capsys.readouterr().err


def _start(code: str, *args: str):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    return subprocess.Popen([sys.executable, "-c", code, *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


# The child takes Python's Ctrl-C handler explicitly: a Python started with SIGINT ignored (a
# background job of a non-interactive shell, and so every process it starts) does not
# install it, and a library call then cannot be interrupted at all.
BATCH = ("import faulthandler, signal, numpy as np, oscadapt as oa, sys\n"
         "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
         "faulthandler.register(signal.SIGUSR1, all_threads=True)\n"
         "print('started', flush=True)\n"
         "oa.simulate_many('input-relay', {'controller.lambda3': np.linspace(1e3, 2e3, 20000)}, summary=True)\n")


def _stacks_of_a_stuck(proc) -> str:
    """The stacks of every thread of a child that did not stop, and its stderr (then killed)."""
    proc.send_signal(signal.SIGUSR1)
    time.sleep(2.0)
    proc.kill()
    _, err = proc.communicate()
    return err[-6000:]


def test_sigint_stops_a_batch_within_a_second():
    proc = _start(BATCH)
    assert proc.stdout.readline().strip() == "started"
    time.sleep(3.0)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        pytest.fail("the batch did not stop within 30 s of SIGINT:\n" + _stacks_of_a_stuck(proc))
    assert time.monotonic() - t0 < 2.0 and "KeyboardInterrupt" in err


def test_a_threaded_batch_compiles_its_entry_on_the_calling_thread(monkeypatch):
    """The batch entry is compiled lazily (about 15 s, once per installation). That must happen
    on the calling thread, where Ctrl-C stops it at once: in a worker, the pool would wait for
    the compile to end before the KeyboardInterrupt got out (13 s measured, over 30 s on a
    loaded machine)."""
    import threading

    from oscadapt.sim.fast import engine

    calls = []
    real = engine.run_released

    def recorded(*args):
        calls.append((threading.current_thread() is threading.main_thread(), args[3].shape[0]))
        return real(*args)

    monkeypatch.setattr(engine, "run_released", recorded)
    monkeypatch.setattr(engine.numba, "get_num_threads", lambda: 2)
    summary = oa.simulate_many("hardening-spring", {"controller.lambda3": [1.0, 2.0, 3.0, 4.0]},
                               summary=True)
    assert calls[0] == (True, 0)  # first: no runs, on this thread
    assert sum(n for _, n in calls) == 4 and summary.status.tolist() == ["ok"] * 4


def test_sigint_stops_a_long_fast_run_exit_130(tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.Popen([sys.executable, "-m", "oscadapt", "run", "input-relay", "--engine", "fast",
                             "--set", "t_end=50000", "--set", "solver.max_events=10000000",
                             "--set", "solver.max_samples=10000000", "--out", str(tmp_path)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(8.0)  # past the first compile (or the cache load)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130 and time.monotonic() - t0 < 2.0
    assert [p.name for p in tmp_path.iterdir()] == [MARKER]


def test_sigkill_during_a_batch_leaves_nothing():
    proc = _start(BATCH)
    assert proc.stdout.readline().strip() == "started"
    time.sleep(2.0)
    proc.kill()
    proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL

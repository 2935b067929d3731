"""Zeno switching stops both engines with the run kept (the rule :func:`oscadapt.hybrid.is_zeno`).

A relay M sign(u) declared *without* sliding, on the input of r'' = f(u), u = -2 r - 4 r',
from (1, 0): until u = 0, reached at t_s = sqrt(6) - 2, f = -1 and r = 1 - t^2 / 2. From t_s
both modes' fields point back across u = 0. The catalogue's ideal relay slides there
(Filippov; tests/test_engine_reference.py); this one may not, so each switch is undone at
once (a grazing) and the next falls at the same instant: the run must stop there, with the
samples up to t_s, in both engines alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

import oscadapt as oa
from oscadapt.control import Constant, LinearStateFeedback
from oscadapt.hybrid import SAME_INSTANT, ZENO_SWITCHES
from oscadapt.nonlinear import IdealRelay, Linear
from oscadapt.plants import Oscillator
from oscadapt.sim import ClosedLoop, Schedule, Segment, SolverOptions, simulate_reference
from oscadapt.sim.fast.engine import simulate_fast

T_S = math.sqrt(6.0) - 2.0


@dataclass(frozen=True)
class ChatteringRelay(IdealRelay):
    """The catalogue's ideal relay M sign(v) without its sliding mode: modes -1 and +1 only."""

    modes = (-1, 1)
    slides = False


def _schedule() -> Schedule:
    plant = Oscillator(stiffness=Linear(0.0), input_map=ChatteringRelay(1.0))
    loop = ClosedLoop(plant, LinearStateFeedback((-2.0, -4.0)), Constant(0.0))
    return Schedule(segments=(Segment(0.0, 10.0, loop),), initial={"r": 1.0, "rdot": 0.0},
                    output_dt=0.01, options=SolverOptions(rtol=1e-10, atol=1e-12))


@pytest.fixture(scope="module")
def runs():
    out = {}
    for name, simulate in (("reference", simulate_reference), ("fast", simulate_fast)):
        with pytest.warns(oa.DivergenceWarning, match="Zeno switching"):
            out[name] = simulate(_schedule())
    return out


@pytest.mark.parametrize("engine", ["reference", "fast"])
def test_zeno_switching_stops_the_run_where_it_starts(runs, engine):
    traj = runs[engine]
    assert traj.status == "failed"
    assert traj.message.startswith("Zeno switching at t = 0.449489743: slot 'input' switches "
                                   "without time advancing")
    assert traj.t_stop == pytest.approx(T_S, abs=1e-9)
    times = np.array([e[0] for e in traj.events])
    assert len(times) > ZENO_SWITCHES
    assert np.all(np.abs(times - times[0]) <= SAME_INSTANT * len(times))  # one instant
    assert times[0] == pytest.approx(T_S, abs=1e-9)
    # each switch was undone at once: grazings, never a slide
    assert traj.diagnostics["grazings"] == len(times)
    assert traj.diagnostics["sliding_entries"] == 0


@pytest.mark.parametrize("engine", ["reference", "fast"])
def test_zeno_switching_keeps_the_samples_before_it(runs, engine):
    traj = runs[engine]
    assert traj.t[-1] <= traj.t_stop
    assert traj.t_stop - traj.t[-1] <= 0.01 + 1e-12
    np.testing.assert_allclose(traj["r"], 1.0 - traj.t**2 / 2.0, atol=1e-9)
    np.testing.assert_allclose(traj["f_u"], -1.0)


def test_both_engines_stop_alike(runs):
    ref, fast = runs["reference"], runs["fast"]
    assert len(ref.events) == len(fast.events)
    assert [e[1:] for e in ref.events] == [e[1:] for e in fast.events]
    assert ref.t_stop == pytest.approx(fast.t_stop, abs=1e-12)
    np.testing.assert_array_equal(ref.t, fast.t)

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


def _schedule(r0: float = 1.0, rtol: float = 1e-10, atol: float = 1e-12) -> Schedule:
    plant = Oscillator(stiffness=Linear(0.0), input_map=ChatteringRelay(1.0))
    loop = ClosedLoop(plant, LinearStateFeedback((-2.0, -4.0)), Constant(0.0))
    return Schedule(segments=(Segment(0.0, 10.0, loop),), initial={"r": r0, "rdot": 0.0},
                    output_dt=0.01, options=SolverOptions(rtol=rtol, atol=atol))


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


@pytest.mark.parametrize("engine", ["reference", "fast"])
@pytest.mark.parametrize("r0, rtol, atol", [(0.9, 1e-8, 1e-12), (1.1, 1e-8, 1e-13), (1.1, 1e-10, 1e-12),
                                            (0.9, 1e-10, 1e-13)])
def test_zeno_switching_is_found_on_whichever_side_of_the_firing_point_the_root_lies(engine, r0, rtol, atol):
    """Brent's root of the guard may lie a rounding error past its firing point; the grazing
    puts the relay's mode back, and at the restart the guard must fire there again
    (:func:`oscadapt.hybrid.restart_value`), not be stepped over with the relay left at -1
    while its input is positive: before that, these runs went on to t = 10 with status "ok"
    in one engine or both (47 of 72 variants of r0, rtol and atol on one machine)."""
    t_s = math.sqrt(4.0 + 2.0 * r0) - 2.0  # u = -2 r - 4 r' = 0 with r = r0 - t^2 / 2
    simulate = simulate_reference if engine == "reference" else simulate_fast
    with pytest.warns(oa.DivergenceWarning, match="Zeno switching"):
        traj = simulate(_schedule(r0, rtol, atol))
    assert traj.status == "failed"
    assert traj.t_stop == pytest.approx(t_s, abs=1e-7)
    assert traj.diagnostics["grazings"] > ZENO_SWITCHES

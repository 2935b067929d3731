"""The reference engine's evaluation of a loop: the generated loop functions run as plain
Python (:class:`oscadapt.sim.loopcode.PlainLoop`), with the constant indexing of their arrays
bound once per thread (:func:`oscadapt.sim.loopcode._framed`)."""

from __future__ import annotations

import threading
import warnings
from pathlib import Path

import numpy as np
import pytest

import oscadapt as oa
from oscadapt.sim import codes as C
from oscadapt.sim.loopcode import _framed, generate, packed_parameters

ROOT = Path(__file__).resolve().parents[1]
#: Loops of each family: memoryless and hysteretic slots, sliding, a robust law's gates and the
#: hold of a saturated input, noise, a disturbance, state-space plants (SISO and MIMO).
SCENARIOS = ["hardening-spring", "input-relay", "input-backlash", "stick-slip", "vanderpol-tracking",
             "drift", "disturbance", "hardening-projection", "hardening-hold", "unknown-sign-third-order",
             "mimo-theorem1"]
_VARIANTS = {
    "hardening-projection": ("hardening-spring", {"controller.robust": {"kind": "projection", "K_max": 0.5,
                                                                        "phi_max": 1.0}}),
    "hardening-hold": ("hardening-spring", {"plant.input": {"kind": "saturation", "limit": 2.0},
                                            "controller.hold_when_saturated": True,
                                            "controller.robust": {"kind": "deadzone", "width": 0.05}}),
    "mimo-theorem1": (str(ROOT / "examples" / "mimo-theorem1.toml"), {}),
}


def _loop(sid: str):
    name, overrides = _VARIANTS.get(sid, (sid, {}))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return oa.load_scenario(name).with_overrides(overrides).schedule().segments[0].loop


def _discrete(loop, rng):
    """Random modes (of each element's own) and memories of ``loop``'s slots."""
    modes = [int(rng.choice(s.element.modes)) if getattr(s.element, "modes", None) else 0
             for s in loop.slots]
    mems = [s.element.memory_value(rng.normal(size=max(s.element.memory_size(), 1)))
            for s in loop.slots]
    return modes, mems


@pytest.mark.parametrize("sid", SCENARIOS)
def test_the_framed_functions_equal_the_generated_text_run_as_it_is(sid):
    """The names that stand for constant slices and parameters compute what the indexing
    did: the framed loop functions against the generated text executed unchanged, at random
    states, modes and memories, bit for bit."""
    loop = _loop(sid)
    code = generate(loop)
    plain = loop._wiring
    namespace = dict(code.objects)
    exec(compile(code.python_source, "<as it is>", "exec"), namespace)
    rng = np.random.default_rng(7)
    for _ in range(12):
        y = rng.normal(size=len(loop.state_names))
        t = float(rng.uniform(0.0, 10.0))
        modes, mems = _discrete(loop, rng)
        frame = plain._frame(y, modes, mems)
        s, dy = np.zeros_like(frame.s), np.zeros(len(y))
        namespace["loop_inputs"](t, y.copy(), frame.modes.copy(), frame.mems.copy(), plain.p,
                                 bool(loop.adapting), dy, s)
        got = plain.evaluate(t, y, modes, mems, True)
        ns = len(loop.slots)
        np.testing.assert_array_equal(got[0], dy)
        for k, row in ((2, C.R_V), (3, C.R_W), (4, C.R_VD)):
            np.testing.assert_array_equal(got[k], s[row, :ns])
        row = np.zeros(frame.row.size)
        namespace["loop_record"](t, y.copy(), frame.modes.copy(), frame.mems.copy(), plain.p,
                                 bool(loop.adapting), np.zeros(len(y)), np.zeros_like(s), row)
        assert list(plain.outputs(t, y, modes, mems).values()) == row[len(y):len(code.columns)].tolist()


def test_only_the_functions_that_take_a_frames_arrays_are_framed():
    """loop_sample writes into y and a sampled controller's step map takes its own ``p``:
    their indexing stays as it is; the field's is all named."""
    text, names = _framed(generate(_loop("input-relay")).python_source)
    field = text[text.index("def loop_eval("):text.index("def loop_inputs(")]
    assert "p[" not in field and "y[0:" not in field and "s[R_" not in field
    assert "_y_0_2" in names and names["_p_12"] == ("p", 12)
    sample = text[text.index("def loop_sample("):]
    assert "_y_" not in sample and "_s_R" not in sample


def test_a_loop_evaluated_from_several_threads_gives_what_it_gives_alone():
    """Each thread has its own arrays: four threads evaluating the same loop at their own
    points agree with the same points evaluated one after the other."""
    loop = _loop("input-backlash")
    rng = np.random.default_rng(3)
    points = [(float(rng.uniform(0, 5)), rng.normal(size=len(loop.state_names)), *_discrete(loop, rng))
              for _ in range(400)]
    alone = [(loop.derivative(t, y, mo, me), loop.slot_inputs(t, y, mo, me)) for t, y, mo, me in points]
    results: dict[int, list] = {}

    def work(k: int) -> None:
        order = points[k::4] * 5
        results[k] = [(loop.derivative(t, y, mo, me), loop.slot_inputs(t, y, mo, me)) for t, y, mo, me in order]

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    for k in range(4):
        want = alone[k::4] * 5
        for (dy, inputs), (dy0, inputs0) in zip(results[k], want):
            np.testing.assert_array_equal(dy, dy0)
            assert inputs == inputs0


def test_what_a_call_returns_is_its_own():
    """The arrays returned are copies: a later call does not change them."""
    loop = _loop("hardening-spring")
    y = np.array([1.0, 0.5, 0.1, 0.2, 0.3])
    modes, mems = [0] * len(loop.slots), [0.0] * len(loop.slots)
    first = loop.derivative(0.0, y, modes, mems)
    kept = first.copy()
    loop.derivative(1.0, 2 * y, modes, mems)
    np.testing.assert_array_equal(first, kept)
    assert packed_parameters(loop).size == generate(loop).n_params


def _pendulum(t, x, u, params):
    return np.array([x[1], -params["g_l"] * np.sin(x[0]) - params["c"] * x[1] + params["b"] * u[0]])


def _pendulum_z(t, x, params):
    return np.array([x[0] + 0.5 * x[1]])


def test_two_python_plants_of_one_structure_each_take_their_own_parameters():
    """A plain-Python CallablePlant's f takes its dict: loops of the same structure (the same
    f) with other values give the field of their own values."""
    from oscadapt.control import theorem1
    from oscadapt.plants import CallablePlant
    from oscadapt.sim import StateSpaceLoop

    ctrl = theorem1(M=[[1.0]], Gamma=[[4.0]], Lambda=np.diag([3.0, 3.0]), lam=2.0)
    loops = [StateSpaceLoop(CallablePlant(_pendulum, n_states=2, params={"g_l": g, "c": 0.3, "b": 2.0},
                                          performance=_pendulum_z), ctrl)
             for g in (4.0, 9.0)]
    assert generate(loops[0]) is generate(loops[1]) and generate(loops[0]).refused
    y = np.zeros(len(loops[0].state_names))
    y[:2] = (0.5, 0.0)
    for loop, g in zip(loops, (4.0, 9.0)):
        dy = loop.derivative(0.0, y)
        assert dy[1] == pytest.approx(-g * np.sin(0.5) + 2.0 * loop.outputs(0.0, y)["u"])

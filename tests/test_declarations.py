"""Conformance of the one declaration per part: the reference engine's plain-Python calls and
the compiled engine's numba calls of every declared method agree, for every part of the
catalogue, on random (mode, inputs, memory, states), without integrating.

A new part whose declared methods numba cannot compile, or whose compiled result differs from
its Python result (integer division, a captured Python object, ...), fails here at once.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest

from oscadapt.control import AdaptiveStateFeedback, Constant, LinearStateFeedback, Sine, corollary2, theorem1
from oscadapt.nonlinear import CATALOGUE, HybridElement
from oscadapt.parts import declared_arity, register_helpers
from oscadapt.plants import CanonicalPlant, LinearDamping, LinearPlant, Oscillator, StickSlip, VanDerPolDamping

RNG = np.random.default_rng(20261214)
ELEMENT_METHODS = {"map": 4, "start": 3, "switch": 2, "surface": 6, "latch": 6, "rates": 6}


def _compiled(cls, name):
    register_helpers()  # as the fast engine does before it compiles anything
    return numba.njit(getattr(cls, name))


def _call(fn, cls, name, fixed, part):
    """``fn`` called with the fixed arguments and, if it takes them, the part's parameters."""
    if declared_arity(cls, name, len(fixed)) == len(fixed):
        return fn(*fixed)
    return fn(*fixed, *part.args())


def _element_inputs(el: HybridElement, mode):
    mem = RNG.normal(size=el.memory_size())
    z = RNG.normal(size=len(el.state_names()))
    v, vd = RNG.normal(scale=2.0), RNG.normal(scale=2.0)
    return mem, z, v, vd


def _modes(el: HybridElement):
    modes = list(el.modes)
    return modes if len(modes) <= 9 else [int(m) for m in RNG.choice(modes, 9, replace=False)]


@pytest.mark.parametrize("kind", sorted(CATALOGUE))
def test_every_declared_element_method_compiles_and_agrees_with_python(kind):
    cls = CATALOGUE[kind]
    el = cls()
    checked = 0
    for name, n_fixed in ELEMENT_METHODS.items():
        if not el.declares(name):
            continue
        jit = _compiled(cls, name)
        for _ in range(20):
            for mode in _modes(el):
                mem, z, v, vd = _element_inputs(el, mode)
                for j in range(max(1, el.guard_count())):
                    fixed = {"map": (mode, mem, z, v), "start": (v, vd, mem),
                             "switch": (mode, j), "surface": (mode, j, mem, z, v, vd),
                             "latch": (mode, j, mem, z, v, vd),
                             "rates": (mode, mem, z, v, vd, np.zeros(len(el.state_names())))}[name]
                    py_args = tuple(a.copy() if isinstance(a, np.ndarray) else a for a in fixed)
                    nb_args = tuple(a.copy() if isinstance(a, np.ndarray) else a for a in fixed)
                    expected = _call(getattr(cls, name), cls, name, py_args, el)
                    got = _call(jit, cls, name, nb_args, el)
                    assert np.all(np.asarray(got) == np.asarray(expected)), (kind, name, fixed)
                    for a, b in zip(py_args, nb_args):   # arrays written in place
                        if isinstance(a, np.ndarray):
                            np.testing.assert_array_equal(a, b)
                    checked += 1
    assert checked > 0


def _plant_cases():
    osc = Oscillator(stiffness=CATALOGUE["cubic"](), damping=LinearDamping(0.3), b=2.0, mass=1.5)
    return [(osc, ("inputs", "input_rates", "field", "extras")),
            (StickSlip(), ("inputs", "input_rates", "field", "extras"))]


@pytest.mark.parametrize("plant, methods", _plant_cases(), ids=["oscillator", "stick_slip"])
def test_slot_plant_methods_compile_and_agree(plant, methods):
    cls = type(plant)
    n, ns = len(plant.state_names), len(plant.slots)
    for _ in range(10):
        y, dy, w = RNG.normal(size=n), RNG.normal(size=n), RNG.normal(size=ns)
        y[3 % n] = abs(y[3 % n]) % 1.0
        u, udot, aux = RNG.normal(), RNG.normal(), RNG.normal(size=1)
        for name in methods:
            fixed = {"inputs": (y, u, np.zeros(ns)), "input_rates": (y, dy, u, udot, np.zeros(ns)),
                     "field": (y, u, w, aux, np.zeros(n)),
                     "extras": (y, u, w, aux, np.zeros(len(plant.extra_names)))}[name]
            a = tuple(x.copy() if isinstance(x, np.ndarray) else x for x in fixed)
            b = tuple(x.copy() if isinstance(x, np.ndarray) else x for x in fixed)
            _call(getattr(cls, name), cls, name, a, plant)
            _call(_compiled(cls, name), cls, name, b, plant)
            np.testing.assert_array_equal(a[-1], b[-1], err_msg=f"{cls.__name__}.{name}")


@pytest.mark.parametrize("damping", [LinearDamping(0.7), VanDerPolDamping(0.4)], ids=["linear", "vanderpol"])
def test_damping_laws_compile_and_agree(damping):
    y = RNG.normal(size=2)
    assert _call(_compiled(type(damping), "law"), type(damping), "law", (y,), damping) \
        == _call(type(damping).law, type(damping), "law", (y,), damping)


@pytest.mark.parametrize("command", [Constant(0.7), Sine(1.5, 2.0, 0.3, 0.1)], ids=["constant", "sine"])
def test_command_levels_compile_and_agree(command):
    cls = type(command)
    for k in range(6):
        t = float(RNG.uniform(0, 10))
        assert _call(_compiled(cls, "level"), cls, "level", (t, k), command) \
            == pytest.approx(_call(cls.level, cls, "level", (t, k), command), rel=1e-15, abs=1e-15)


def test_controller_and_statespace_laws_compile_and_agree():
    ctrls = [AdaptiveStateFeedback.second_order(1.0, 2.0, 3.0, 4.0, lambda12=0.5),
             LinearStateFeedback((-2.0, -4.0)),
             theorem1(M=np.eye(2), Gamma=[[2.0, 0.3], [0.3, 1.0]], Lambda=[[2.0, 0.5], [0.5, 2.0]], lam=5.0),
             corollary2(sign_b=-1, poles=[-1.0, -2.0, -3.0], Lambda=np.eye(3), lam=2.0)]
    for ctrl in ctrls:
        cls = type(ctrl)
        if cls is AdaptiveStateFeedback or cls is LinearStateFeedback:
            x, xd = RNG.normal(size=2), RNG.normal(size=2)
            c, dc = RNG.normal(size=len(ctrl.state_names)), RNG.normal(size=len(ctrl.state_names))
            for name, fixed in (("feedback", (x, c)), ("feedback_rate", (x, xd, c, dc))):
                assert _call(_compiled(cls, name), cls, name, fixed, ctrl) \
                    == pytest.approx(_call(getattr(cls, name), cls, name, fixed, ctrl), rel=1e-14)
            continue
        yv, zv = RNG.normal(size=ctrl.ny), RNG.normal(size=ctrl.nz)
        c = RNG.normal(size=len(ctrl.state_names))
        a, b = np.zeros(ctrl.nu), np.zeros(ctrl.nu)
        cls.feedback(yv, c, a, *ctrl.args())
        _compiled(cls, "feedback")(yv, c, b, *ctrl.args())
        np.testing.assert_allclose(a, b, rtol=1e-14)
        a, b = np.zeros(c.size), np.zeros(c.size)
        cls.adapt(yv, zv, c, a, *ctrl.args())
        _compiled(cls, "adapt")(yv, zv, c, b, *ctrl.args())
        np.testing.assert_allclose(a, b, rtol=1e-14)
        # the closed form of Theorem 1's update, by numpy
        K, phi = ctrl.split(c)
        mz = ctrl.M @ zv
        np.testing.assert_allclose(a, np.concatenate([-np.outer(ctrl.Gamma @ mz, ctrl.Lambda @ yv).ravel(),
                                                      -ctrl.lam * mz]), rtol=1e-12)
        np.testing.assert_allclose(ctrl.control(yv, c), K @ yv + phi, rtol=1e-12)
    for plant in (LinearPlant(A=[[0.0, 1.0], [-2.0, -0.5]], B=[[0.0], [1.0]], d=[0.1, 0.2]),
                  CanonicalPlant(a=[1.0, -0.5, 0.2], b=2.0, d0=0.7)):
        cls = type(plant)
        n = len(plant.state_names)
        x, u = RNG.normal(size=n), RNG.normal(size=1)
        a, b = np.zeros(n), np.zeros(n)
        _call(cls.field, cls, "field", (0.3, x, u, a), plant)
        _call(_compiled(cls, "field"), cls, "field", (0.3, x, u, b), plant)
        np.testing.assert_allclose(a, b, rtol=1e-14)

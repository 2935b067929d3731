"""The declaration contract fails fast, naming the part and the method: parameters taken out of
order, a kind registered twice, defaults that are not plain numbers."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from oscadapt.nonlinear import CATALOGUE
from oscadapt.nonlinear.base import HybridElement, register
from oscadapt.parts import Part, declared_arity, param


@dataclass(frozen=True)
class _Swapped(HybridElement):
    """A relay whose map reads its parameters in the wrong order (M, delta swapped)."""

    M: float = param(1.0)
    delta: float = param(0.1)

    @staticmethod
    def map(mode, mem, z, v, delta, M):
        return M if v > delta else -M


@dataclass(frozen=True)
class _Partial(HybridElement):
    """A map that takes one of its two parameters."""

    a: float = param(1.0)
    b: float = param(2.0)

    @staticmethod
    def map(mode, mem, z, v, b):
        return b * v


@dataclass(frozen=True)
class _Plain(HybridElement):
    k: float = param(2.0)

    @staticmethod
    def map(mode, mem, z, v, k):
        return k * v


@pytest.mark.parametrize("cls, shown", [(_Swapped, "map(mode, mem, z, v, delta, M)"),
                                        (_Partial, "map(mode, mem, z, v, b)")])
def test_parameters_out_of_order_are_refused_when_the_part_is_made(cls, shown):
    with pytest.raises(TypeError, match=rf"{cls.__qualname__}\.{shown.replace('(', '[(]').replace(')', '[)]')}"):
        cls()


def test_parameters_out_of_order_are_refused_on_first_use_too():
    with pytest.raises(TypeError, match="out of order"):
        declared_arity(_Swapped, "map", 4)


def test_a_declaration_in_order_is_taken():
    assert _Plain(k=3.0).output(0, 2.0, 0.0) == 6.0


def test_a_kind_registered_twice_is_refused():
    assert "deadzone" in CATALOGUE
    with pytest.raises(TypeError, match="'deadzone'.*already"):
        register("deadzone")(_Plain)
    assert CATALOGUE["deadzone"] is not _Plain


def test_the_same_class_registered_again_is_taken():
    register("_test-plain")(_Plain)
    register("_test-plain")(_Plain)  # a reload of its module
    del CATALOGUE["_test-plain"]


@pytest.mark.parametrize("default", [np.zeros(2), [1.0, "a"], {"a": 1.0}, True, "text", [None]])
def test_a_default_that_is_not_a_plain_number_is_refused_at_import(default):
    with pytest.raises(TypeError, match="default"):
        param(default)


@pytest.mark.parametrize("default", [1, 0.5, -2.0, (1.0, 2.0), ((1.0, 0.0), (0.0, 1.0)), [1.0], None])
def test_plain_defaults_are_taken(default):
    param(default)


def test_every_part_of_the_package_keeps_the_contract():
    """Each part class of the package, made with its defaults where it has them, passes."""
    from oscadapt.parts import check_declaration

    def subclasses(c):
        for s in c.__subclasses__():
            yield s
            yield from subclasses(s)

    import oscadapt.control.robust  # noqa: F401 - the laws and gates
    import oscadapt.plants.statespace  # noqa: F401
    import oscadapt.plants.stickslip  # noqa: F401

    checked = [c for c in set(subclasses(Part)) if not c.__name__.startswith("_") and c.__module__.startswith("oscadapt")]
    assert len(checked) > 30
    for cls in checked:
        check_declaration(cls)


# --- a forgotten guard: the modes the guards walk through against the declared start() ------
def _walked_and_started(el: HybridElement, t: np.ndarray):
    """The modes of ``el`` along v(t) = 2.5 sin t + 0.3 sin 3.1t: walked from guard to guard
    (as the engines switch), and from the declared ``start`` at each sample."""
    v = 2.5 * np.sin(t) + 0.3 * np.sin(3.1 * t)
    vd = 2.5 * np.cos(t) + 0.93 * np.cos(3.1 * t)
    started = np.array([el.initial_state(a, b)[0] for a, b in zip(v, vd)])
    walked = np.empty_like(started)
    mode, memory = el.initial_state(v[0], vd[0])
    walked[0] = mode
    for k in range(1, t.size):
        for _ in range(el.guard_count() + 2):
            for guard in el.guards(mode):
                g0 = guard.surface(v[k - 1], vd[k - 1], memory)
                g1 = guard.surface(v[k], vd[k], memory)
                if (g0 < 0.0 <= g1) if guard.direction > 0 else (g0 > 0.0 >= g1):
                    mode = guard.target
                    break
            else:
                break
        walked[k] = mode
    return walked, started


def _disagreements(el: HybridElement) -> int:
    """Samples, away from the instants where start()'s mode changes, where the walked mode is
    not start()'s."""
    t = np.linspace(0.0, 20.0, 20001)
    walked, started = _walked_and_started(el, t)
    settled = np.ones(t.size, dtype=bool)
    changes = np.nonzero(np.diff(started))[0]
    for c in changes:
        settled[max(0, c - 1):c + 3] = False
    return int(np.sum((walked != started) & settled))


MEMORYLESS = sorted(k for k, cls in CATALOGUE.items()
                    if not cls.has_memory and not cls().state_names() and cls().guard_count())


@pytest.mark.parametrize("kind", MEMORYLESS)
def test_the_guards_of_every_memoryless_element_cover_its_mode_changes(kind):
    assert _disagreements(CATALOGUE[kind]()) == 0


@dataclass(frozen=True)
class _ForgetfulDeadzone(CATALOGUE["deadzone"]):
    """The deadzone with its last guard forgotten (n_guards one too small)."""

    n_guards = CATALOGUE["deadzone"].n_guards - 1


def test_a_forgotten_guard_is_caught():
    assert MEMORYLESS and "deadzone" in MEMORYLESS
    assert _disagreements(_ForgetfulDeadzone()) > 1000


# --- every claim measure is taken on every run, or says in one line why not ------------------
def _claims_of(sid, overrides, claim):
    import copy
    import warnings

    import oscadapt as oa
    from oscadapt.claims import check_claims

    sc = oa.load_scenario(sid)
    data = copy.deepcopy(sc.data)
    data["claims"] = [claim]
    sc = oa.Scenario(data).with_overrides(dict(overrides, t_end=2.0, events=[]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return check_claims(sc, {"main": oa.simulate(sc)})


@pytest.mark.parametrize("sid, overrides, claim, why", [
    ("hardening-spring", {"plant.stiffness": {"kind": "relay_hysteresis", "M": 1.0, "delta": 0.1}},
     {"id": "phi", "says": "s", "measure": "phi_static_force_error", "op": "<", "threshold": 0.01},
     "claims.phi: .*relay_hysteresis.* has memory"),
    ("stick-slip", {}, {"id": "sign", "says": "s", "measure": "sign_disagreement", "op": ">", "threshold": 0.01},
     "claims.sign: .*reads f_u"),
    ("hardening-spring", {}, {"id": "sig", "says": "s", "measure": "max", "signal": "zeta", "op": ">",
                              "threshold": 0.0, "window": [0.0, 1.0]},
     "claims.sig: .*reads zeta"),
])
def test_a_claim_that_cannot_be_measured_on_its_run_says_why_in_one_line(sid, overrides, claim, why):
    import oscadapt as oa

    try:
        _claims_of(sid, overrides, claim)
    except oa.ScenarioError as exc:
        assert "\n" not in str(exc)
        assert __import__("re").search(why, str(exc)), str(exc)
    else:
        pytest.fail("the claim was measured on a run that lacks what it reads")


# --- the hybrid semantics' tolerances are defined once ----------------------------------------
def test_every_tolerance_of_the_hybrid_semantics_is_defined_in_one_module_only():
    import ast
    from pathlib import Path

    import oscadapt
    from oscadapt import hybrid

    names = {n for n in vars(hybrid) if n.isupper()}
    assert {"GUARD_BAND", "SLIDE_BAND", "ON_SURFACE", "CROSSING_RATE", "FD_STEP", "SLIDE_KEPT",
            "SHORT_STEPS"} <= names
    package = Path(oscadapt.__file__).parent
    twice = []
    for path in package.rglob("*.py"):
        if path.name == "hybrid.py" and path.parent == package:
            continue
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            targets = node.targets if isinstance(node, ast.Assign) else (
                [node.target] if isinstance(node, ast.AnnAssign) else [])
            for target in targets:
                name = getattr(target, "id", "")
                if name.lstrip("_") in names:
                    twice.append(f"{path.relative_to(package)}: {name}")
    assert not twice, twice


def test_no_other_module_reads_a_tolerance_of_the_hybrid_semantics():
    """Both engines take their hybrid decisions through oscadapt.hybrid's functions (guard
    offsets, on the surface, crossing at once, a root at the restart, the same instant, ...):
    no other module of the package names one of its tolerances, so a decision cannot drift
    apart between the engines."""
    import ast
    from pathlib import Path

    import oscadapt
    from oscadapt import hybrid

    # SLIDE is the sliding mode's number, not a tolerance
    tolerances = {n for n, v in vars(hybrid).items() if n.isupper() and n != "SLIDE"
                  and isinstance(v, (int, float))}
    assert {"GUARD_BAND", "ON_SURFACE", "ROOT_AT_START", "SAMPLE_EDGE", "ZENO_SWITCHES"} <= tolerances
    package = Path(oscadapt.__file__).parent
    found = []
    for path in package.rglob("*.py"):
        if path.name == "hybrid.py" and path.parent == package:
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            name = (node.id if isinstance(node, ast.Name) else node.attr if isinstance(node, ast.Attribute)
                    else node.name if isinstance(node, ast.alias) else "")
            if name in tolerances:
                found.append(f"{path.relative_to(package)}:{getattr(node, 'lineno', '?')}: {name}")
    assert not found, found


def test_the_stop_messages_are_written_once():
    """Both engines word a stopped run with oscadapt.hybrid's functions: no other module of the
    package spells a stop reason out."""
    import ast
    from pathlib import Path

    import oscadapt

    phrases = ("exceeds the divergence bound", "integration failed at", "without time advancing",
               "switching events by", "steps in a row shorter than", "after solver.max_steps")
    package = Path(oscadapt.__file__).parent
    found = []
    for path in package.rglob("*.py"):
        if path.name == "hybrid.py" and path.parent == package:
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                      if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef)) and n.body
                      and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
                found += [f"{path.relative_to(package)}: {p!r}" for p in phrases if p in node.value]
    assert not found, found


def test_both_engines_take_the_hybrid_transitions_written_once():
    """The discrete state at a start and a scheduled change, a guard firing (latch, slide,
    graze) and the guards due at once are oscadapt.sim.transitions' functions in both engines:
    the reference engine runs them as Python and the compiled integrator compiles the same code
    (the same code objects), and no other module of the simulator defines a transition."""
    import ast
    from pathlib import Path

    import oscadapt.sim as sim
    from oscadapt.sim import reference, transitions
    from oscadapt.sim.fast import transitions as fast

    from oscadapt.sim import guard_model
    from oscadapt.sim.fast import events

    for name in transitions.TRANSITIONS:
        shared = getattr(transitions, name).__code__
        assert getattr(reference._transitions, name).__code__ is shared, name
        assert getattr(fast._bound, name).py_func.__code__ is shared, name
    # the search for an excursion inside a step likewise
    assert reference._search.excursion.__code__ is guard_model.excursion.__code__
    assert events._excursion.py_func.__code__ is guard_model.excursion.__code__
    root = Path(sim.__file__).parent
    shared_names = {*transitions.TRANSITIONS, "excursion", "event_value", "rate_along"}
    defined = [f"{path.relative_to(root)}: {node.name}"
               for path in root.rglob("*.py") if path.name not in ("transitions.py", "guard_model.py")
               or path.parent != root
               for node in ast.parse(path.read_text(encoding="utf-8")).body
               if isinstance(node, ast.FunctionDef) and node.name.lstrip("_") in shared_names]
    assert not defined, defined


def test_binding_the_transitions_refuses_a_primitive_missing_or_unknown():
    from oscadapt.sim import transitions

    some = {name: (lambda *a: 0) for name in transitions.PRIMITIVES}
    assert callable(transitions.bind(some).fire)
    with pytest.raises(TypeError, match=r"missing \['scale'\]"):
        transitions.bind({k: v for k, v in some.items() if k != "scale"})
    with pytest.raises(TypeError, match=r"not among them \['slot_value'\]"):
        transitions.bind({**some, "slot_value": len})
    with pytest.raises(TypeError, match="decisions: missing"):
        transitions.bind(some, decisions={"on_surface": abs})


def test_binding_the_excursion_search_refuses_a_primitive_missing_or_unknown():
    from oscadapt.sim import guard_model

    with pytest.raises(TypeError, match=r"the excursion search's primitives: missing \['rate_on_dense'\]"):
        guard_model.bind({"event_on_dense": abs})
    with pytest.raises(TypeError, match=r"not among them \['bump2'\]"):
        guard_model.bind({"event_on_dense": abs, "rate_on_dense": abs}, decisions={"bump": abs, "bump2": abs})


def test_the_excursion_search_finds_a_bump_across_the_surface_and_brackets_it():
    """guard_model.excursion on a guard g(x) = 0.1 - 4 (x - 0.6)^2 over [0, 1] (below 0 at both
    ends, above it around x = 0.6) with its exact rate: found, with a bracket [xa, xb] where g
    goes from below 0 to at or above it, and the values there; a guard that stays below (0.1
    lowered to -0.1) is not found."""
    from oscadapt.sim import guard_model

    for top, want in ((0.1, True), (-0.1, False)):
        def g(x, top=top):
            return top - 4.0 * (x - 0.6) ** 2

        search = guard_model.bind({"event_on_dense": lambda m, q, e, x: g(x),
                                   "rate_on_dense": lambda m, q, e, x: -8.0 * (x - 0.6)})
        found, xa, xb, ga, gb = search.excursion(None, None, 0, 1, 0.0, 1.0, g(0.0), g(1.0), 4.8, -3.2)
        assert found is want
        if want:
            assert 0.0 <= xa < xb <= 1.0 and g(xa) < 0.0 <= g(xb)
            assert (ga, gb) == (g(xa), g(xb))


def test_the_events_of_a_discrete_state_come_in_their_order():
    """Both engines list a discrete state's events with transitions.events_of: per slot the
    two ends of its slide (to +1, then -1) while it slides, else each guard its mode has, by
    index; the divergence bound last."""
    from oscadapt.hybrid import SLIDE
    from oscadapt.sim import transitions as T

    guards = {(1, 0): (1, 5, False), (1, 2): (-1, 6, True), (2, 0): (1, -1, False)}
    prims = {name: (lambda *a: None) for name in T.PRIMITIVES}
    prims.update(n_slots=lambda m: 3, slides=lambda m, i: i != 1, n_guards=lambda m, i: 3,
                 switch_of=lambda m, i, j, mode: guards.get((i, j), (0, mode, False)),
                 add_event=lambda m, rows, ne, *row: rows.append(row) or ne + 1)
    rows = []
    assert T.bind(prims).events_of(None, [SLIDE, 1, 1], rows) == 6
    assert rows == [(0, 0, T.EVENT_SLIDE_END, 1, 1, False), (0, 0, T.EVENT_SLIDE_END, -1, -1, False),
                    (1, 0, T.EVENT_GUARD, 1, 5, False), (1, 2, T.EVENT_GUARD, -1, 6, True),
                    (2, 0, T.EVENT_GUARD, 1, -1, False), (-1, 0, T.EVENT_DIVERGENCE, -1, 0, False)]


def _one_slot(slides: bool, fires_back: bool):
    """The transitions bound to a loop of one slot in mode 0 (the sliding mode's number) with
    guard 0 to mode 1, whose guard back to 0 is on its surface and, with ``fires_back``,
    crossing it at once; the log counts (events, sliding entries, grazings)."""
    from oscadapt.hybrid import SLIDE
    from oscadapt.sim import transitions

    def switch_of(m, i, j, mode):
        return (1, 1, False) if mode == SLIDE else (-1, SLIDE, False)

    def log_switch(m, log, nev, t, i, old, new, entered, grazed):
        log.append((old, new, entered, grazed))
        return nev + 1

    prims = dict(n_slots=lambda m: 1, slides=lambda m, i: slides, has_memory=lambda m, i: False,
                 uses_rate=lambda m, i: False, n_guards=lambda m, i: 1, provisional=lambda m, i: 1,
                 clear_memories=lambda m, mems: None, slot_inputs=lambda m, *a: ([0.0], [0.0]),
                 # the input is on the guard's surface at t = 1, falling through it there
                 slot_values=lambda m, t, *a: [1.0 - t], field=lambda m, *a: [0.0],
                 displaced=lambda m, y, f, h: y, switch_of=switch_of,
                 event_of=lambda m, events, e: events[e], max_abs=lambda y: 0.0,
                 # the guard back is the input when it fires back, else flat on its surface
                 surface=lambda m, i, j, mode, mems, y, v, vd: v if fires_back else 0.0,
                 start=lambda m, i, v, vd, mems: 1, latch=lambda m, *a: None,
                 copy_memories=lambda m, mems, out: None, save_memory=lambda m, i, mems: mems[i],
                 restore_memory=lambda m, i, mems, saved: mems.__setitem__(i, saved),
                 set_slide_value=lambda m, i, mems, a: mems.__setitem__(i, a),
                 scale=lambda y: 1.0, add_event=lambda m, *a: 0, log_switch=log_switch)
    return transitions.bind(prims)


@pytest.mark.parametrize("slides, fires_back, want", [
    (False, True, (0, 0.5, 0, 1)),                  # a kink only grazed: mode and memory kept
    (False, False, (1, 0.5, 0, 0)),                 # crossed: the new mode
    (True, False, (1, 0.5, 0, 0)),                  # a slide left
])
def test_a_switch_from_mode_0_grazes_unless_the_element_slides(slides, fires_back, want):
    """Leaving mode 0 skips the check of the guard back only for an element that slides (mode 0
    is then its slide); for any other element mode 0 is an ordinary mode, and a guard back that
    fires at once means the surface was only grazed. (The reference engine once skipped the
    check for every element in mode 0, and the compiled engine did not.)"""
    tr = _one_slot(slides, fires_back)
    modes, mems, log = [0], [0.5], []
    assert tr.fire(None, 0, 0, 1, True, 1.0, [0.0], modes, mems, log, 0) == 1
    assert (modes[0], mems[0], log[0][2], log[0][3]) == want


@pytest.mark.parametrize("thing, why", [
    (abs, "not a plain Python function"),
    (np.sin, "not a plain Python function"),
    (dict, "not a plain Python function"),
    (np.zeros((400, 400)), "not a plain Python function"),
    ("x" * 100_000, "not a plain Python function"),
    (lambda x, **kw: x, "takes \\*\\*kwargs"),
])
def test_helper_refuses_what_numba_cannot_compile_at_once(thing, why):
    from oscadapt.parts import helper

    with pytest.raises(TypeError, match=why) as err:
        helper(thing)
    assert str(err.value).startswith("helper: fn = ") and "\n" not in str(err.value)
    assert len(str(err.value)) < 300

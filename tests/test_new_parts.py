"""Parts added through the one declaration (Bouc-Wen, Prandtl-Ishlinskii, tanh), the
state-space loops in the compiled engine, and the compiled code's cache key.

Each new part is checked against an independent computation (a closed form, a sampled
recursion, scipy) and run from TOML in both engines, which must agree.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numba
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import oscadapt as oa
from oscadapt.nonlinear import BoucWen, PrandtlIshlinskii, Tanh
from test_nonlinear import play_recursion

TIGHT = {"solver.rtol": 1e-10, "solver.atol": 1e-12}
ROOT = Path(__file__).resolve().parents[1]


# -- the elements on their own -----------------------------------------------------------------
def test_prandtl_ishlinskii_is_the_weighted_sum_of_its_plays():
    widths, weights, linear = (0.1, 0.35, 0.8), (1.0, -0.5, 0.25), 0.3
    pi = PrandtlIshlinskii(widths=widths, weights=weights, linear=linear)
    t = np.linspace(0.0, 6 * np.pi, 2001)
    v = 1.5 * np.sin(t) * np.exp(-0.05 * t) + 0.2 * np.sin(5.3 * t)
    expected = linear * v + sum(wt * play_recursion(v, h) for h, wt in zip(widths, weights))
    np.testing.assert_allclose(pi.respond(v), expected, atol=2e-3)
    assert pi.memory_size() == 3 and pi.guard_count() == 6


def test_prandtl_ishlinskii_rejects_mismatched_weights():
    with pytest.raises(oa.ParameterError, match="weights .* 2 weights, one per width"):
        PrandtlIshlinskii(widths=(0.1, 0.2), weights=(1.0,))


def test_bouc_wen_loop_under_a_sine_matches_scipy():
    """z' = A v' - beta |v'| |z|^(n-1) z - gamma v' |z|^n for v = sin t, integrated by scipy."""
    bw = BoucWen(k=2.0, alpha=0.2, A=1.0, beta=0.6, gamma=0.2, n=1.5)

    def rhs(t, z):
        vd = np.cos(t)
        a = abs(z[0])
        return [vd * (1.0 - 0.6 * np.sign(vd) * z[0] * a ** 0.5 - 0.2 * a ** 1.5)]

    t = np.linspace(0.0, 12.0, 12001)
    sol = solve_ivp(rhs, (0, 12), [0.0], t_eval=t, rtol=1e-11, atol=1e-13)
    expected = 0.2 * 2.0 * np.sin(t) + 0.8 * 2.0 * sol.y[0]
    np.testing.assert_allclose(bw.respond(np.sin(t), t), expected, atol=2e-3)


def test_tanh_spring():
    assert Tanh(k=2.0, w=0.5)(0.25) == pytest.approx(2.0 * 0.5 * np.tanh(0.5))


# -- from TOML, in both engines -----------------------------------------------------------------
@pytest.mark.parametrize("stiffness, initial", [
    ({"kind": "bouc_wen", "k": 1.5, "alpha": 0.3, "A": 1.0, "beta": 0.5, "gamma": 0.3, "n": 1.0},
     {"stiffness_z": 0.2}),
    ({"kind": "prandtl_ishlinskii", "widths": [0.05, 0.15, 0.3], "weights": [1.0, 0.5, 0.5],
      "linear": 0.5}, {}),
    ({"kind": "tanh", "k": 2.0, "w": 0.4}, {}),
], ids=["bouc_wen", "prandtl_ishlinskii", "tanh"])
def test_new_stiffness_runs_in_both_engines_and_they_agree(stiffness, initial, tmp_path):
    sc = oa.load_scenario("relay-stiffness").with_overrides(
        {"plant.stiffness": stiffness, "t_end": 40.0, **{f"initial.{k}": v for k, v in initial.items()},
         **TIGHT})
    ref = oa.simulate(sc)
    fast = oa.simulate(sc, engine="fast")
    assert ref.status == fast.status == "ok"
    assert fast.columns == ref.columns
    assert [e[1:] for e in fast.events] == [e[1:] for e in ref.events]
    for col in ("r", "rdot", "K1", "K2", "phi"):
        np.testing.assert_allclose(fast[col], ref[col], atol=1e-6 * max(1.0, np.abs(ref[col]).max()))
    # the scenario file route: the same table written as TOML loads and runs
    path = tmp_path / "new.toml"
    text = oa.load_scenario("relay-stiffness").source
    table = ", ".join(f"{k} = {v!r}".replace("'", '"') for k, v in stiffness.items())
    text = text.replace('stiffness = { kind = "relay_hysteresis", M = 1.0, delta = 0.1 }',
                        f"stiffness = {{ {table} }}")
    path.write_text(text)
    assert oa.load_scenario(path).schedule().segments[0].loop.plant.stiffness.kind == stiffness["kind"]


# -- state-space loops in the compiled engine -----------------------------------------------------
@pytest.mark.parametrize("example", ["mimo-theorem1", "third-order-canonical"])
def test_state_space_examples_run_in_the_fast_engine_and_agree(example):
    sc = oa.load_scenario(str(ROOT / "examples" / f"{example}.toml"))
    ref = oa.simulate(sc)
    fast = oa.simulate(sc, engine="fast")
    assert fast.columns == ref.columns
    for col in ref.columns[1:]:
        np.testing.assert_allclose(fast[col], ref[col], atol=1e-6 * max(1.0, np.abs(ref[col]).max()),
                                   err_msg=col)


def test_simulate_many_on_a_state_space_loop_equals_single_runs():
    sc = oa.load_scenario(str(ROOT / "examples" / "third-order-canonical.toml"))
    values = [5.0, 20.0, 80.0]
    batch = oa.simulate_many(sc, {"controller.lambda": values})
    summary = oa.simulate_many(sc, {"controller.lambda": values}, summary=True)
    for v, traj, err in zip(values, batch, summary.err_final):
        single = oa.simulate(sc.with_overrides({"controller.lambda": v}), engine="fast")
        np.testing.assert_array_equal(traj["x1"], single["x1"])
        final = single.t >= 0.9 * single.t[-1] - 1e-12
        assert err == pytest.approx(np.max(np.abs(np.stack([single[f"x{i}"][final] for i in (1, 2, 3)]))))
    assert np.all(np.isfinite(summary.max_abs_gain)) and np.all(summary.max_abs_gain > 0)


@numba.njit
def pendulum(t, x, u, params):
    """A damped pendulum with a torque input, python-control's updfcn convention; params =
    (g/l, damping, input gain) as the array of the params dict's values."""
    return np.array([x[1], -params[0] * np.sin(x[0]) - params[1] * x[1] + params[2] * u[0]])


@numba.njit
def pendulum_z(t, x, params):
    return np.array([x[0] + 0.5 * x[1]])


def test_a_numba_callable_plant_runs_in_both_engines_and_they_agree():
    """Theorem 1 on a non-linear plant given as a function: y = x, z = x1 + 0.5 x2 (M = 1)."""
    from oscadapt.control import theorem1
    from oscadapt.plants import CallablePlant
    from oscadapt.sim import Schedule, Segment, StateSpaceLoop, simulate_reference
    from oscadapt.sim.fast import simulate_fast

    plant = CallablePlant(pendulum, n_states=2, params={"g_l": 4.0, "c": 0.3, "b": 2.0},
                          performance=pendulum_z)
    ctrl = theorem1(M=[[1.0]], Gamma=[[4.0]], Lambda=np.diag([3.0, 3.0]), lam=2.0)
    sched = Schedule((Segment(0.0, 20.0, StateSpaceLoop(plant, ctrl)),),
                     initial={"x": [2.5, 0.0]})
    ref, fast = simulate_reference(sched), simulate_fast(sched)
    assert fast.columns == ref.columns and fast.status == ref.status == "ok"
    for col in ref.columns[1:]:
        np.testing.assert_allclose(fast[col], ref[col], atol=1e-6 * max(1.0, np.abs(ref[col]).max()),
                                   err_msg=col)
    assert abs(ref["x1"][-1]) < 0.05   # the adaptive loop brings the pendulum up to x = 0


# -- the cache key: an edited declaration never runs stale compiled code ---------------------------
@pytest.mark.slow
def test_an_edited_declaration_is_compiled_afresh(tmp_path):
    """Copy the package, change Cubic's map in the copy, and run the fast engine there with the
    same cache folder as an unedited copy: the edit must show in the result."""
    cache = tmp_path / "cache"
    script = textwrap.dedent("""
        import sys, oscadapt as oa
        sc = oa.load_scenario("hardening-spring").with_overrides({"t_end": 5.0, "events": []})
        print(repr(float(oa.simulate(sc, engine="fast")["r"][-1])))
    """)

    def run(src: Path) -> float:
        env = {**os.environ, "PYTHONPATH": str(src), "OSCADAPT_CACHE_DIR": str(cache)}
        out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True,
                             timeout=600)
        assert out.returncode == 0, out.stderr
        return float(out.stdout.strip().splitlines()[-1])

    plain = tmp_path / "plain"
    shutil.copytree(ROOT / "src" / "oscadapt", plain / "oscadapt",
                    ignore=shutil.ignore_patterns("__pycache__"))
    edited = tmp_path / "edited"
    shutil.copytree(plain, edited)
    catalogue = edited / "oscadapt" / "nonlinear" / "catalogue.py"
    text = catalogue.read_text()
    assert "return k1 * v + k3 * v * v * v" in text
    catalogue.write_text(text.replace("return k1 * v + k3 * v * v * v", "return 3.0 * k1 * v + k3 * v * v * v"))
    r_plain, r_edited = run(plain), run(edited)
    # a stiffer spring changes the transient (r(5) is still 1e-3 away from r_des = 0.5)
    assert abs(r_plain - r_edited) > 1e-9
    assert r_plain == run(plain)        # the cached module of the unedited copy is reused


def test_the_integrator_digest_covers_every_module_its_code_imports():
    """COMPILED_FROM must name every module of the package that the integrator's code reaches
    through its imports (its parts, their constants and decisions): one left out could be
    edited without the integrator's cache being invalidated."""
    import ast

    from oscadapt.sim.fast import integrator

    package = ROOT / "src" / "oscadapt"
    reached, stack = set(), [package / "sim" / "fast" / "integrator.py"]
    while stack:
        path = stack.pop()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(node, ast.ImportFrom) or not node.level:
                continue
            base = path.parent
            for _ in range(node.level - 1):
                base = base.parent
            targets = [base / (node.module or "").replace(".", "/")]
            targets += [t / alias.name for t in targets[:1] for alias in node.names]
            for target in targets:
                module = target.with_suffix(".py")
                if not module.is_file():  # a package (``from ... import hybrid``)
                    continue
                name = module.relative_to(package).as_posix()
                if name not in reached:
                    reached.add(name)
                    stack.append(module)
    assert reached == set(integrator.COMPILED_FROM)


@pytest.mark.parametrize("edited", ["sim/codes.py", "sim/guard_model.py", "hybrid.py",
                                    "sim/fast/kernel.py", "sim/fast/events.py"])
def test_an_edit_of_what_the_integrator_compiles_in_stops_its_import(tmp_path, edited):
    """numba's cache of the integrator is invalidated by edits of integrator.py only; its parts,
    the constants of codes.py and the guard model are compiled into it, so a copy of the
    package with one of them edited refuses to import the integrator and says what to change,
    instead of loading stale machine code."""
    from oscadapt.sim.fast import integrator

    assert integrator.compiled_from_digest() == integrator.COMPILED_FROM_DIGEST
    copy = tmp_path / "src"
    shutil.copytree(ROOT / "src" / "oscadapt", copy / "oscadapt",
                    ignore=shutil.ignore_patterns("__pycache__"))
    path = copy / "oscadapt" / edited
    path.write_text(path.read_text() + "\n# an edit\n")
    env = {**os.environ, "PYTHONPATH": str(copy), "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    # the fast engine's entry point imports the integrator (importing the package alone does
    # not: a loop structure compiles without it)
    out = subprocess.run([sys.executable, "-c", "from oscadapt.sim.fast import simulate_fast"],
                         env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode != 0
    assert "set COMPILED_FROM_DIGEST = '" in out.stderr and edited in out.stderr


# -- bad values of the new parameters: one line naming the key ------------------------------------
@pytest.mark.parametrize("key, value, text", [
    ("plant.stiffness", {"kind": "prandtl_ishlinskii", "widths": {"a": 1}, "weights": [1.0]},
     r"plant\.stiffness\.widths = \{'a': 1\} .* a vector of real numbers"),
    ("plant.stiffness", {"kind": "prandtl_ishlinskii", "widths": [], "weights": []},
     r"plant\.stiffness\.widths = \[\] .* non-empty vector"),
    ("plant.stiffness", {"kind": "prandtl_ishlinskii", "widths": [-0.1], "weights": [1.0]},
     r"plant\.stiffness\.widths = -0\.1 .* > 0"),
    ("plant.stiffness", {"kind": "prandtl_ishlinskii", "widths": [0.1], "weights": [1.0, 2.0]},
     r"plant\.stiffness\.weights = \[1\.0, 2\.0\] .* 1 weight, one per width"),
    ("plant.stiffness", {"kind": "bouc_wen", "alpha": 1e300}, r"plant\.stiffness\.alpha = 1e\+300 .* \[0, 1\]"),
    ("plant.stiffness", {"kind": "bouc_wen", "n": 0.5}, r"plant\.stiffness\.n = 0\.5 .* >= 1"),
    ("plant.stiffness", {"kind": "bouc_wen", "beta": -1.0, "gamma": 0.5}, r"plant\.stiffness\.gamma .* beta \+ gamma > 0"),
    ("plant.stiffness", {"kind": "tanh", "w": 0.0}, r"plant\.stiffness\.w = 0\.0 .* > 0"),
    ("solver.guard_samples", 65, r"solver\.guard_samples = 65 .* \[0, 64\]"),
    ("solver.guard_samples", 1e300, r"solver\.guard_samples = 1e\+300 .* \[0, 64\]"),
    ("solver.guard_samples", "x", r"solver\.guard_samples = 'x' .* \[0, 64\]"),
])
def test_bad_values_of_the_new_parameters_name_the_key(key, value, text):
    with pytest.raises(oa.OscadaptError, match=text):
        oa.load_scenario("relay-stiffness").with_overrides({key: value})

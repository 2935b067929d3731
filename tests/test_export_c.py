"""oscadapt export-c: the C code of a discrete controller, compiled and checked against Python.

Compiled with the system's cc (-std=c99 -Wall -Wextra -Werror -pedantic): driven with the same
10 000 measurements as the Python step it agrees to 1e-12 (double) and 1e-5 (float), relative
to the largest |u| of the run;
loaded with ctypes inside a simulation of the hardening-spring plant (solve_ivp, rtol 1e-11,
between samples, u held) its trajectory agrees with the Python controller's to 1e-9.
"""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import oscadapt as oa
from oscadapt.cli import main
from oscadapt.digital import discretize
from oscadapt.digital.c_export import c_identifier, export_c

CC = shutil.which("cc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (cc) on this machine")
FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"]
EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SRC = Path(__file__).resolve().parent.parent / "src"
N_SAMPLES = 10_000

#: (scenario, variant): every controller kind and robust law a packaged scenario has.
SCENARIOS = [("hardening-spring", "main"), ("drift", "sigma"), ("drift", "e"), ("drift", "projection"),
             ("drift", "deadzone"), ("unknown-sign", "main"), ("unknown-sign-third-order", "main"),
             ("saturation", "hold"), (str(EXAMPLES / "mimo-theorem1.toml"), "main"),
             ("unknown-sign", "linear")]


def _build(folder: Path, *extra: str, shared: bool = False) -> Path:
    sources = sorted(str(p) for p in folder.glob("*.c") if not (shared and p.name == "main.c"))
    out = folder / ("libctl.so" if shared else "ctl")
    args = [CC, *FLAGS, *(["-shared", "-fPIC"] if shared else []), *extra, *sources, "-o", str(out), "-lm"]
    done = subprocess.run(args, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return out


def _measurements(nm: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(N_SAMPLES) * 0.01
    # a decaying oscillation with noise: what a converging loop measures
    base = np.exp(-0.05 * t)[:, None] * np.cos(np.outer(t, 1.0 + np.arange(nm)))
    return base + 0.02 * rng.standard_normal((N_SAMPLES, nm))


def _run_harness(exe: Path, meas: np.ndarray) -> np.ndarray:
    text = "\n".join(" ".join(repr(float(v)) for v in row) for row in meas) + "\n"
    done = subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True)
    return np.array([[float(v) for v in line.split()] for line in done.stdout.splitlines()])


def _python_run(ctrl, meas: np.ndarray) -> np.ndarray:
    return np.array([np.atleast_1d(ctrl.step(row)).copy() for row in meas])


def _scenario(sid, variant):
    return oa.load_scenario(sid).variant(variant)


#: The Nussbaum gain N(k) = k^2 cos k amplifies the rounding of k in float: those agree to 1e-4
#: (measured 4.9e-5 and 2.9e-5), the others to 1e-5 (measured below 1e-6).
NUSSBAUM_FLOAT = {"unknown-sign", "unknown-sign-third-order"}


@needs_cc
@pytest.mark.parametrize("real, rtol", [("double", 1e-12), ("float", 1e-5)])
@pytest.mark.parametrize("sid, variant", SCENARIOS, ids=[f"{Path(s).stem}:{v}" for s, v in SCENARIOS])
def test_c_agrees_with_python_on_10000_measurements(tmp_path, sid, variant, real, rtol):
    if real == "float" and sid in NUSSBAUM_FLOAT and variant == "main":
        rtol = 1e-4
    sc = _scenario(sid, variant)
    export_c(sc, tmp_path, real=real, Ts=0.01)
    exe = _build(tmp_path)
    ctrl = discretize(sc, 0.01, compiled=False)
    meas = _measurements(ctrl.form.nm)
    u_py = _python_run(ctrl, meas)
    u_c = _run_harness(exe, meas)
    assert u_c.shape == u_py.shape == (N_SAMPLES, ctrl.form.nu)
    err = np.max(np.abs(u_c - u_py)) / np.max(np.abs(u_py))  # relative to the largest |u|
    assert err <= rtol, err
    assert np.max(np.abs(u_py)) > 0  # the controller did something


@needs_cc
@pytest.mark.parametrize("method", ["euler", "tustin"])
def test_other_methods_and_the_adc_agree_too(tmp_path, method):
    sc = _scenario("drift", "sigma")
    adc = {"bits": 10, "range": 2.0}
    export_c(sc, tmp_path, Ts=0.02, method=method, quantization=adc)
    ctrl = discretize(sc, 0.02, method, quantization=adc, compiled=False)
    meas = _measurements(2, seed=4)
    u_py, u_c = _python_run(ctrl, meas), _run_harness(_build(tmp_path), meas)
    np.testing.assert_allclose(u_c, u_py, rtol=1e-12, atol=1e-12 * np.max(np.abs(u_py)))


def _every_scenario():
    from oscadapt.scenarios import all_ids

    return [(sid, v) for sid in all_ids() for v in ["main", *oa.load_scenario(sid).variant_names]]


@needs_cc
@pytest.mark.parametrize("sid, variant", _every_scenario(), ids=lambda x: str(x))
def test_every_packaged_scenario_exports_and_builds(tmp_path, sid, variant):
    export_c(_scenario(sid, variant), tmp_path)
    exe = _build(tmp_path)
    ctrl = discretize(_scenario(sid, variant), 0.01, compiled=False)
    meas = _measurements(ctrl.form.nm)[:50]
    np.testing.assert_allclose(_run_harness(exe, meas), _python_run(ctrl, meas), rtol=1e-12, atol=1e-12)


# -- the C controller inside the plant's simulation ---------------------------------------------
class _CController:
    """The exported controller as a shared library, stepped through ctypes."""

    def __init__(self, lib: Path, name: str, nc: int, nm: int, nu: int):
        self.lib = ctypes.CDLL(str(lib))

        class State(ctypes.Structure):
            _fields_ = [("c", ctypes.c_double * max(nc, 1)), ("k", ctypes.c_ulong)]

        self.state = State()
        self.meas = (ctypes.c_double * nm)()
        self.u = (ctypes.c_double * nu)()
        self.fn = getattr(self.lib, f"{name}_step")
        self.fn.restype = None
        getattr(self.lib, f"{name}_init")(ctypes.byref(self.state))

    def step(self, meas) -> float:
        for i, v in enumerate(meas):
            self.meas[i] = float(v)
        self.fn(ctypes.byref(self.state), self.meas, self.u)
        return self.u[0]


def _hardening_spring_loop(step, Ts: float, t_end: float, delay: float = 0.0):
    """r'' = -c r' - k1 r - k3 r^3 + b u (eq. (29), m = 1) between samples, u held, integrated by
    solve_ivp (DOP853, rtol 1e-11); at t_k the controller measures x = [r - r_des, r']."""
    b, c, k1, k3, r_des = 3.0, 0.2, 1.0, 1.0, 0.5

    def rhs(t, y, u):
        return [y[1], -c * y[1] - k1 * y[0] - k3 * y[0] ** 3 + b * u]

    y = np.array([-1.0, 0.0])
    u_prev, rows = 0.0, []
    for k in range(int(round(t_end / Ts))):
        t0 = k * Ts
        u = step(np.array([y[0] - r_des, y[1]]))
        rows.append((t0, y[0], y[1], u))
        pieces = ((t0, t0 + delay, u_prev), (t0 + delay, t0 + Ts, u)) if delay > 0 else ((t0, t0 + Ts, u),)
        for ta, tb, ui in pieces:
            if tb > ta:
                sol = solve_ivp(rhs, (ta, tb), y, method="DOP853", rtol=1e-11, atol=1e-12, args=(ui,))
                y = sol.y[:, -1]
        u_prev = u
    return np.array(rows)


@needs_cc
def test_c_controller_in_the_loop_agrees_with_python(tmp_path):
    sc = _scenario("hardening-spring", "main")
    Ts, t_end = 0.01, 20.0  # before the scenario's event at t = 20
    export_c(sc, tmp_path, Ts=Ts)
    name = c_identifier(sc.id)
    py = discretize(sc, Ts)
    lib = _build(tmp_path, shared=True)
    cc = _CController(lib, name, py.form.nc, py.form.nm, py.form.nu)
    a = _hardening_spring_loop(py.step, Ts, t_end)
    b = _hardening_spring_loop(cc.step, Ts, t_end)
    assert np.max(np.abs(a - b)) <= 1e-9
    np.testing.assert_allclose(np.frombuffer(cc.state.c, dtype=float)[:py.form.nc], py.state, rtol=1e-9, atol=1e-12)
    assert abs(a[-1, 1] - 0.5) < 0.01  # converged: r tracks r_des = 0.5
    assert np.max(np.abs(a[-200:, 1] - 0.5)) < 0.01


def test_a_delayed_sampled_loop_converges():
    sc = _scenario("hardening-spring", "main")
    rows = _hardening_spring_loop(discretize(sc, 0.02, delay=0.01).step, 0.02, 20.0, delay=0.01)
    assert np.max(np.abs(rows[-100:, 1] - 0.5)) < 0.01


# -- the files -------------------------------------------------------------------------------------
def test_files_use_nothing_beyond_math_h_and_name_every_parameter(tmp_path):
    sc = _scenario("drift", "e")
    paths = export_c(sc, tmp_path)
    name = c_identifier(sc.id)
    assert sorted(p.name for p in paths) == sorted([f"{name}.h", f"{name}.c", "main.c"])
    source = (tmp_path / f"{name}.c").read_text()
    header = (tmp_path / f"{name}.h").read_text()
    includes = re.findall(r"#include\s+(\S+)", source + header)
    assert includes == ["<math.h>", f'"{name}.h"']
    code = re.sub(r"/\*.*?\*/", "", source, flags=re.S)
    assert not re.search(r"\b(malloc|calloc|realloc|free|static\s+(?!const)\w+\s+\w+\s*[\[=;])\b", code)
    # file-scope objects are all const tables (no mutable global state)
    for line in source.splitlines():
        if re.match(r"^(static\s+)?(const\s+)?(real|double|float|int)\s+\w+\s*(\[|=|;)", line):
            assert "const" in line, line
    ctrl = discretize(sc, 0.01)
    for e in ctrl.form.layout:
        for j in range(e.size):
            label = e.name if e.size == 1 else f"{e.name}[{j}]"
            match = re.search(rf"^\s*(\S+), /\* p\[{e.offset + j}\] {re.escape(label)}[: ]", source, re.M)
            assert match, label
            assert float(match.group(1)) == ctrl.vector[e.offset + j]
    for st in ctrl.state_names:
        assert st in header


@needs_cc
def test_cli_export_c_builds_with_plain_cc(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    done = subprocess.run([sys.executable, "-m", "oscadapt", "export-c", "hardening-spring", "--out", "c"],
                          cwd=tmp_path, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    built = subprocess.run(f"{CC} -std=c99 c/*.c -lm -o ctl", shell=True, cwd=tmp_path,
                           capture_output=True, text=True)
    assert built.returncode == 0, built.stderr
    out = subprocess.run(["./ctl"], input="0.3 -0.2\n0.1 0.1\n", cwd=tmp_path, capture_output=True,
                         text=True, check=True).stdout.split()
    ctrl = discretize("hardening-spring", 0.01)
    expect = [ctrl.step(np.array([0.3, -0.2])), ctrl.step(np.array([0.1, 0.1]))]
    np.testing.assert_allclose([float(v) for v in out], expect, rtol=1e-15)


@pytest.mark.parametrize("args, key", [
    (["--ts", "0"], "Ts"), (["--ts", "-0.1"], "Ts"), (["--ts", "nan"], "Ts"), (["--ts", "inf"], "Ts"),
    (["--ts", "100"], "Ts"), (["--ts", "fast"], "Ts"), (["--method", "rk4"], "method"),
    (["--real", "long double"], "real"), (["--variant", "nope"], "nope")])
def test_cli_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, key):
    assert main(["export-c", "hardening-spring", "--out", str(tmp_path / "c"), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and key in err and "Traceback" not in err
    assert not (tmp_path / "c").exists()


def test_cli_refuses_a_folder_of_other_files_and_keeps_them(tmp_path, capsys):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "hardening_spring.c").write_text("my own code\n")
    assert main(["export-c", "hardening-spring", "--out", str(folder)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds files oscadapt did not write" in err
    assert (folder / "hardening_spring.c").read_text() == "my own code\n"
    assert sorted(p.name for p in folder.iterdir()) == ["hardening_spring.c"]
    # its own folder is rewritten; a symbolic link in it is never followed
    out = tmp_path / "c"
    assert main(["export-c", "hardening-spring", "--out", str(out)]) == 0
    assert main(["export-c", "hardening-spring", "--out", str(out), "--real", "float"]) == 0
    assert "typedef float" in (out / "hardening_spring.h").read_text()
    (out / "main.c").unlink()
    (out / "main.c").symlink_to(folder / "hardening_spring.c")
    assert main(["export-c", "hardening-spring", "--out", str(out)]) == 2
    assert "symbolic link" in capsys.readouterr().err
    assert (folder / "hardening_spring.c").read_text() == "my own code\n"

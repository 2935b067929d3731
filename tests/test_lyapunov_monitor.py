"""The Lyapunov monitor: V of Theorem 1 along runs of scenarios with a [model] table.

V = x'Px + tr(Gamma^-1 Khat Lambda^-1 Khat') + phihat'phihat / lambda must never rise (beyond
RISE_FACTOR * rtol * max V between samples) on the examples, in both engines; a modified law
(sigma-modification with a large sigma adds -2 sigma terms that V' no longer cancels) makes it
rise, and the monitor says so and where.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import oscadapt as oa
from oscadapt.cli import main
from oscadapt.control.lyapunov import LyapunovFunction, monitor

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.parametrize("engine", ["fast", "reference"])
@pytest.mark.parametrize("example", ["mimo-theorem1.toml", "third-order-canonical.toml"])
def test_V_never_rises_on_the_examples(example, engine):
    traj = oa.simulate(str(EXAMPLES / example), engine=engine)
    report = traj.diagnostics["lyapunov"]
    assert report["holds"], report
    assert report["max_rise"] <= 1e-10
    assert traj["V"][-1] < 0.5 * traj["V"][0]  # and it falls (to what the gains settle at)


def test_a_modified_law_makes_V_rise_and_the_monitor_says_where():
    sc = oa.load_scenario(str(EXAMPLES / "mimo-theorem1.toml")).with_overrides(
        {"controller.robust": {"kind": "sigma", "sigma": 2.0}})
    traj = oa.simulate(sc, engine="fast")
    report = traj.diagnostics["lyapunov"]
    assert not report["holds"] and report["max_rise"] > 100 * report["tolerance"]
    k = int(np.argmax(np.diff(traj["V"])))
    assert report["t_rise"] == pytest.approx(traj.t[k + 1])


def test_the_monitor_starts_when_adaptation_does():
    sc = oa.load_scenario(str(EXAMPLES / "mimo-theorem1.toml")).with_overrides({"controller.adapt_from": 1.0})
    report = oa.simulate(sc, engine="fast").diagnostics["lyapunov"]
    assert report["t_from"] == 1.0 and report["holds"]


def test_no_monitor_without_a_model_or_with_a_moving_command():
    assert "V" not in oa.simulate("hardening-spring", engine="fast")
    sc = oa.load_scenario(str(EXAMPLES / "third-order-canonical.toml")).with_overrides(
        {"command": {"kind": "sine", "amplitude": 0.5, "omega": 1.0}})
    traj = oa.simulate(sc, engine="fast")
    assert "V" not in traj and "lyapunov" not in traj.diagnostics


def test_V_is_the_formula():
    rng = np.random.default_rng(3)
    n, nu, ny, T = 3, 2, 2, 5
    Q = rng.normal(size=(n, n))
    G, L = np.diag([1.0, 2.0]), np.array([[2.0, 0.5], [0.5, 1.0]])
    V_of = LyapunovFunction(P=Q @ Q.T, K_s=rng.normal(size=(nu, ny)), phi_s=rng.normal(size=nu),
                            Gamma=G, Lambda=L, lam=0.7, A=np.eye(n), B=np.ones((n, nu)), d=np.zeros(n))
    x, K, phi = rng.normal(size=(T, n)), rng.normal(size=(T, nu, ny)), rng.normal(size=(T, nu))
    want = [x[t] @ V_of.P @ x[t]
            + np.trace(np.linalg.inv(G) @ (K[t] - V_of.K_s) @ np.linalg.inv(L) @ (K[t] - V_of.K_s).T)
            + (phi[t] + V_of.phi_s) @ (phi[t] + V_of.phi_s) / 0.7 for t in range(T)]
    np.testing.assert_allclose(V_of.values(x, K, phi), want, rtol=1e-12)


def test_monitor_finds_the_largest_rise():
    t = np.linspace(0.0, 1.0, 11)
    V = np.array([5, 4, 3, 3.5, 2, 1, 1.2, 1, 0.5, 0.4, 0.3])
    r = monitor(t, V, rtol=1e-8)
    assert r.max_rise == pytest.approx(0.5) and r.t_rise == pytest.approx(0.3) and not r.holds
    assert monitor(t, V, rtol=1e-8, t_from=0.4).max_rise == pytest.approx(0.2)
    assert monitor(t, np.sort(V)[::-1], rtol=1e-8).holds


def test_run_prints_the_monitor(capsys, tmp_path):
    code = main(["run", str(EXAMPLES / "mimo-theorem1.toml"), "--engine", "fast", "--out", str(tmp_path)])
    assert code == 0
    assert "Lyapunov monitor: V of Theorem 1 never rose" in capsys.readouterr().out

"""The state-space example scenarios (Theorem 1 and Corollary 2 on plants of any order): they load,
run, their claims hold, the CLI runs them, and bad scenario data gives errors naming the key."""

from __future__ import annotations

import copy
import re
from pathlib import Path

import numpy as np
import pytest

import oscadapt as oa
from oscadapt.claims import check_claims
from oscadapt.cli import main
from oscadapt.plants import CanonicalPlant, LinearPlant
from oscadapt.scenarios import Scenario
from oscadapt.sim import StateSpaceLoop

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
THIRD = EXAMPLES / "third-order-canonical.toml"
MIMO = EXAMPLES / "mimo-theorem1.toml"

_RUNS: dict[Path, tuple] = {}


def run(path: Path):
    if path not in _RUNS:
        sc = oa.load_scenario(path)
        _RUNS[path] = (sc, oa.simulate(sc))
    return _RUNS[path]


def numbers_in(text: str) -> list[float]:
    return [float(s) for s in re.findall(r"[-+]?\d+(?:\.\d*)?(?:e[-+]?\d+)?", text)]


def assert_lists_eigenvalues(message: str, eig) -> None:
    found = numbers_in(message[message.rindex("["):])
    for lam in np.atleast_1d(eig):
        assert any(abs(v - lam.real) <= 1e-3 * max(1.0, abs(lam.real)) for v in found), (lam, message)
        if abs(lam.imag) > 1e-9:
            assert any(abs(abs(v) - abs(lam.imag)) <= 1e-3 * max(1.0, abs(lam.imag)) for v in found), (lam, message)


# --------------------------------------------------------------------------------------------
# the examples run and their claims hold
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("path", [THIRD, MIMO], ids=["third-order", "mimo"])
def test_example_runs_and_its_claims_hold(path):
    sc, traj = run(path)
    assert traj.status == "ok", traj.message
    assert traj.t[-1] == pytest.approx(sc.t_end)
    loop = sc.schedule().segments[0].loop
    assert isinstance(loop, StateSpaceLoop)
    results = check_claims(sc, {"main": traj})
    assert results, "the example has claims"
    for r in results:
        assert r.holds and r.as_expected, (r.claim.id, r.measured, r.claim.threshold)


def test_third_order_example_rejects_the_disturbance():
    sc, traj = run(THIRD)
    plant = sc.schedule().segments[0].loop.plant
    assert isinstance(plant, CanonicalPlant)
    assert plant.state_names == ("r", "rdot", "rddot")
    r_des = sc.data["command"]["value"]
    a1, b, d0 = plant.a[0], plant.b, plant.d0
    # at rest r = r_des: 0 = a1 r_des + b phi + d0
    assert traj["phi"][-1] == pytest.approx(-(a1 * r_des + d0) / b, abs=1e-4)
    assert traj["r"][-1] == pytest.approx(r_des, abs=1e-4)
    assert np.max(np.abs(traj["x1"][traj.t > 0.9 * sc.t_end])) < 1e-3
    assert traj["x1"][0] == pytest.approx(-r_des)         # the tracking error is what is measured
    for col in ("r", "rdot", "rddot", "r_des", "x1", "x2", "x3", "K1", "K2", "K3", "phi", "u"):
        assert col in traj.columns


def test_mimo_example_phi_cancels_the_matched_disturbance():
    sc, traj = run(MIMO)
    plant = sc.schedule().segments[0].loop.plant
    assert isinstance(plant, LinearPlant)
    # R > 0, so x -> 0, and then A x + B (K y + phi) + d -> B phi + d = 0: phi -> -phi_s
    phi_s = np.linalg.lstsq(plant.B, plant.d, rcond=None)[0]
    assert [traj["phi1"][-1], traj["phi2"][-1]] == pytest.approx(list(-phi_s), abs=1e-4)
    for k in (1, 2, 3):
        assert abs(traj[f"x{k}"][-1]) < 1e-4
    assert traj.columns == ["t", "x1", "x2", "x3", "y1", "y2", "K1_1", "K1_2", "K2_1", "K2_2",
                            "phi1", "phi2", "u1", "u2", "V"]  # V: the [model]'s Lyapunov monitor


# --------------------------------------------------------------------------------------------
# the command line
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("path", [THIRD, MIMO], ids=["third-order", "mimo"])
def test_cli_run_writes_csv_and_png(path, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["run", str(path), "--out", str(out)])
    stdout, stderr = capsys.readouterr()
    assert code == 0, stderr
    sid = oa.load_scenario(path).id
    csv = (out / f"{sid}.csv").read_text().splitlines()
    header = csv[0].split(",")
    assert header[0] == "t" and ("phi" in header or "phi1" in header)
    assert len(csv) == 1 + int(round(oa.load_scenario(path).t_end / 0.01)) + 1
    assert (out / f"{sid}.png").read_bytes().startswith(b"\x89PNG")
    assert "wrote" in stdout


def test_cli_bad_lambda_is_one_line_naming_the_key(tmp_path, capsys):
    code = main(["run", str(MIMO), "--set", "controller.lambda=-1", "--out", str(tmp_path / "o")])
    stdout, stderr = capsys.readouterr()
    assert code == 2
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert "controller.lambda" in lines[0] and "-1" in lines[0] and "> 0" in lines[0]
    assert "Traceback" not in stderr
    assert not (tmp_path / "o" / "mimo-theorem1.csv").exists()


def test_cli_kyp_failure_is_one_line(tmp_path, capsys):
    code = main(["run", str(MIMO), "--set", "model.R=[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]",
                 "--out", str(tmp_path / "o")])
    _, stderr = capsys.readouterr()
    assert code == 2
    assert len(stderr.strip().splitlines()) == 1, stderr
    assert "KYP" in stderr and "model" in stderr


@pytest.mark.parametrize("path, setting, key", [
    (THIRD, "controller.Lambda=[[-1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]", "controller.Lambda"),
    (MIMO, "plant.B=[[1.0, 0.0], [0.0, 1.0]]", "plant.B"),
], ids=["corollary2-Lambda", "linear-plant-B"])
def test_cli_matrix_errors_are_one_line(path, setting, key, tmp_path, capsys):
    code = main(["run", str(path), "--set", setting, "--out", str(tmp_path / "o")])
    _, stderr = capsys.readouterr()
    assert code == 2
    assert key in stderr
    assert len(stderr.strip().splitlines()) == 1, stderr


# --------------------------------------------------------------------------------------------
# scenario errors: each an OscadaptError naming the key
# --------------------------------------------------------------------------------------------
def mimo():
    return oa.load_scenario(MIMO)


def third():
    return oa.load_scenario(THIRD)


def without(sc, table, key):
    data = copy.deepcopy(sc.data)
    del data[table][key]
    return lambda: Scenario(data)


@pytest.mark.parametrize("make, match", [
    (lambda: mimo().with_overrides({"controller.foo": 1.0}), r"controller\.foo is not a known key: expected one of .*M"),
    (lambda: third().with_overrides({"controller.M": [[1.0, 0.0, 0.0]]}), r"controller\.M is not a known key"),
    (lambda: without(mimo(), "controller", "M")(), r"controller\.M is missing"),
    (lambda: without(mimo(), "controller", "lambda")(), r"controller\.lambda is missing"),
    (lambda: without(third(), "controller", "Lambda")(), r"controller\.Lambda is missing"),
    (lambda: mimo().with_overrides({"controller.kind": "corollary3"}), r"controller\.kind = 'corollary3'"),
    (lambda: mimo().with_overrides({"model.foo": 1.0}), r"model\.foo is not a known key"),
    (lambda: without(mimo(), "model", "K_s")(), r"model\.K_s is missing"),
    (lambda: third().with_overrides({"controller.sign_b": 0}), r"controller\.sign_b = 0 .*\+1 or -1"),
    (lambda: third().with_overrides({"controller.a_s": [-3.0, -6.5, -4.5]}), r"controller\.a_s = .*exactly one of a_s and poles"),
    (lambda: mimo().with_overrides({"controller.Gamma": [[5.0]]}), r"controller\.Gamma = .*2 x 2 matrix \(M has 2 rows\)"),
    (lambda: mimo().with_overrides({"plant.B": [[1.0, 0.0], [0.0, 1.0]]}), r"(?s)plant\.B = .*3 x 2"),
])
def test_scenario_errors_name_the_key(make, match):
    with pytest.raises(oa.OscadaptError, match=match):
        make()


def test_lambda_of_the_wrong_size_does_not_fit_the_plant():
    with pytest.raises(oa.ScenarioError, match=r"controller does not fit the plant: controller\.Lambda = '3 x 3' "
                                               r".*2 x 2 \(y has 2 entries\)"):
        mimo().with_overrides({"controller.Lambda": np.eye(3).tolist()})
    with pytest.raises(oa.OscadaptError, match=r"(?s)controller\.Lambda = .*3 x 3 matrix \(got 2 x 2\)"):
        third().with_overrides({"controller.Lambda": np.eye(2).tolist()})
    with pytest.raises(oa.ScenarioError, match=r"controller does not fit the plant: controller\.M = '2 x 3'"):
        mimo().with_overrides({"controller.M": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]})
    with pytest.raises(oa.ScenarioError, match=r"controller does not fit the plant: controller = '1 input"):
        mimo().with_overrides({"controller.M": [[1.0, 0.0]], "controller.Gamma": [[1.0]]})


def test_model_with_non_hurwitz_K_s_lists_eigenvalues():
    with pytest.raises(oa.ScenarioError, match=r"model: A_s = A \+ B K_s C is not Hurwitz: eigenvalues") as exc:
        mimo().with_overrides({"model.K_s": [[0.0, 0.0], [0.0, 0.0]]})
    assert_lists_eigenvalues(str(exc.value), [0.5, -0.4 + 0.8j, -0.4 - 0.8j])
    K_s = [[1.0, -3.0, -2.35]]
    with pytest.raises(oa.ScenarioError, match="not Hurwitz") as exc:
        third().with_overrides({"model.K_s": K_s})
    A, B, _ = CanonicalPlant([1.0, -0.5, 0.2], 2.0, 0.7).companion()
    eig = np.linalg.eigvals(A + B @ np.array(K_s))
    assert eig.real.max() > 0
    assert_lists_eigenvalues(str(exc.value), eig)


def test_model_that_violates_kyp_gives_the_residual():
    R = np.eye(3)
    with pytest.raises(oa.ScenarioError, match=r"model: the KYP condition B\^T P = M E fails: relative residual") as exc:
        mimo().with_overrides({"model.R": R.tolist()})
    # the number in the message is what check_theorem1 computes
    from oscadapt.control import lyapunov_P

    pl = mimo().schedule().segments[0].loop.plant
    P = lyapunov_P(pl.A - 3 * pl.B @ pl.B.T, R)
    BtP = pl.B.T @ P
    expected = np.linalg.norm(BtP - np.eye(2) @ pl.E) / np.linalg.norm(BtP)
    stated = float(re.search(r"\|\| = ([0-9.e+-]+) \(allowed", str(exc.value)).group(1))
    assert stated == pytest.approx(expected, rel=2e-3)
    assert expected > 0.1


def test_corollary2_model_checks():
    # K_s matching the poles passes; a Hurwitz K_s for other poles fails the KYP condition
    assert isinstance(third().schedule().segments[0].loop, StateSpaceLoop)
    with pytest.raises(oa.ScenarioError, match="KYP"):
        third().with_overrides({"model.K_s": [[-2.0, -3.0, -2.0]]})
    # the wrong sign of b: M = -B^T P / |b|, caught by the KYP check
    with pytest.raises(oa.ScenarioError, match="KYP"):
        third().with_overrides({"controller.sign_b": -1})
    with pytest.raises(oa.OscadaptError, match=r"^controller\.poles = \[1\.0, -1\.5, -2\.0\] .*negative real parts"):
        third().with_overrides({"controller.poles": [1.0, -1.5, -2.0]})
    with pytest.raises(oa.OscadaptError, match=r"^controller\.a_s = .*Hurwitz.*eigenvalues") as exc:
        third().with_overrides({"controller.poles": None, "controller.a_s": [3.0, 0.5, -2.5]})
    assert_lists_eigenvalues(str(exc.value), [-2.0, -1.5, 1.0])
    with pytest.raises(oa.ScenarioError, match=r"\(A_s, R\) is not controllable"):
        third().with_overrides({"controller.R": [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]})


def test_unmatched_disturbance_in_the_model():
    with pytest.raises(oa.ScenarioError, match=r"model: B phi_s = d has no solution .*residual 1\b"):
        mimo().with_overrides({"plant.d": [0.0, 0.0, 1.0]})


def test_bad_lambda_override_names_the_key():
    with pytest.raises(oa.ParameterError, match=r"^controller\.lambda = -1 is not allowed: expected a number > 0"):
        mimo().with_overrides({"controller.lambda": -1})


def test_corollary1_scenario_runs_and_passes_its_model_check():
    """A full-state plant with the controller built from A_s and R (Corollary 1)."""
    data = {"id": "corollary1", "title": "Corollary 1", "t_end": 15.0,
            "plant": {"kind": "linear", "A": [[0.0, 1.0], [2.0, -1.0]], "B": [[0.0], [1.0]], "d": [0.0, 0.4]},
            "controller": {"kind": "corollary1", "A_s": [[0.0, 1.0], [-2.0, -3.0]], "Gamma": 4.0,
                           "Lambda": [[4.0, 0.0], [0.0, 4.0]], "lambda": 4.0},
            "initial": {"x": [1.0, 0.0]},
            "model": {"K_s": [[-4.0, -2.0]]}}
    sc = Scenario(data)
    traj = oa.simulate(sc)
    assert traj.status == "ok"
    assert abs(traj["y1"][-1]) < 1e-3
    assert traj["phi"][-1] == pytest.approx(-0.4, abs=1e-3)
    bad = copy.deepcopy(data)
    bad["model"]["K_s"] = [[-3.0, -2.0]]      # another Hurwitz A_s: B^T P no longer equals M
    with pytest.raises(oa.ScenarioError, match="KYP"):
        Scenario(bad)
    missing = copy.deepcopy(data)
    del missing["controller"]["A_s"]
    with pytest.raises(oa.ScenarioError, match="give P, or A_s"):
        Scenario(missing)


def test_adapt_from_releases_a_general_controller():
    sc = mimo().with_overrides({"controller.adapt_from": 5.0})
    segments = sc.schedule().segments
    assert [(s.t_start, s.t_end, s.loop.adapting) for s in segments] == [(0.0, 5.0, False), (5.0, 30.0, True)]
    traj = oa.simulate(sc)
    held = traj.t <= 5.0
    assert np.all(traj["K1_1"][held] == 0.0) and np.all(traj["phi1"][held] == 0.0)
    assert np.ptp(traj["K1_1"][~held]) > 0.1


def test_cli_scalar_non_hurwitz_pole_is_exit_2(tmp_path, capsys):
    path = tmp_path / "first-order.toml"
    path.write_text('id = "first-order"\ntitle = "first order"\nt_end = 5.0\n'
                    '[plant]\nkind = "canonical"\na = [1.0]\nb = 1.0\n'
                    '[controller]\nkind = "corollary2"\npoles = 1.0\nLambda = 1.0\nlambda = 1.0\n'
                    '[initial]\nr = 1.0\n')
    code = main(["run", str(path), "--out", str(tmp_path / "o")])
    _, stderr = capsys.readouterr()
    assert code == 2
    assert "controller.poles" in stderr and len(stderr.strip().splitlines()) == 1


def test_first_order_canonical_scenario_with_a_scalar_pole_runs(tmp_path):
    path = tmp_path / "first-order.toml"
    path.write_text('id = "first-order"\ntitle = "first order"\nt_end = 10.0\n'
                    '[plant]\nkind = "canonical"\na = [1.0]\nb = -2.0\nd0 = 0.5\n'
                    '[controller]\nkind = "corollary2"\nsign_b = -1\npoles = -2.0\nLambda = 5.0\nlambda = 5.0\n'
                    '[initial]\nr = 1.0\n[model]\nK_s = [[1.5]]\n')
    traj = oa.simulate(oa.load_scenario(path))
    assert traj.status == "ok"
    assert abs(traj["x1"][-1]) < 1e-3
    assert traj["phi"][-1] == pytest.approx(0.5 / 2.0, abs=1e-3)     # b phi + d0 = 0

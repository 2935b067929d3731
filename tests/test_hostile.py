"""Hostile and careless input, and faults (issue 8), on the reference engine.

Every CLI case asserts the exit status, one line on stderr naming the key, no traceback, no
temporary file named, and that no file outside ``--out`` changed; every API case asserts an
:class:`oscadapt.OscadaptError` subclass naming the key. Signals (SIGINT, SIGKILL) run the
console script in a subprocess. The fast engine's side is in ``test_hostile_fast.py``.
"""

from __future__ import annotations

import errno
import hashlib
import io
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

import oscadapt as oa
from oscadapt.cli import main
from oscadapt.output import MARKER

HUGE = "1" + "0" * 399  # a 400-digit integer literal
EXAMPLE = str(Path(__file__).resolve().parents[1] / "examples" / "third-order-canonical.toml")
OSCILLATOR = ('id = "mine"\ntitle = "mine"\nt_end = 2.0\n[plant]\nkind = "oscillator"\nb = 1.0\n'
              'stiffness = { kind = "linear", k = 1.0 }\n[controller]\nkind = "adaptive"\np = 1.0\n'
              'lambda1 = 1.0\nlambda2 = 1.0\nlambda3 = 1.0\n[initial]\nr = 1.0\nrdot = 0.0\n')


# --------------------------------------------------------------------------------------------
# the sandbox: --out is work/out; everything else under tmp_path must stay as it was
# --------------------------------------------------------------------------------------------
def _snapshot(root: Path, skip: Path) -> dict[str, str]:
    files = {}
    for path in sorted(root.rglob("*")):
        if skip in path.parents or path == skip:
            continue
        files[str(path.relative_to(root))] = (hashlib.sha1(path.read_bytes()).hexdigest()
                                              if path.is_file() else "dir")
    return files


class Sandbox:
    def __init__(self, root: Path):
        self.root = root
        self.work = root / "a" / "b" / "work"
        self.work.mkdir(parents=True)
        self.out = self.work / "out"
        (self.work / "mine.txt").write_text("mine")
        (root / "escape.csv").write_text("a user's file")

    def file(self, name: str, content: str | bytes) -> str:
        path = self.work / name
        path.write_bytes(content if isinstance(content, bytes) else content.encode())
        return str(path)

    def cli(self, capsys, *argv: str) -> tuple[int, str, str]:
        argv = list(argv)
        if argv[0] in ("run", "reproduce") and "--out" not in argv:
            argv += ["--out", str(self.out)]
        before = _snapshot(self.root, self.out)
        code = main(argv)
        out, err = capsys.readouterr()
        assert _snapshot(self.root, self.out) == before, "a file outside --out changed"
        assert "Traceback" not in err and ".tmp" not in err
        return code, out, err


@pytest.fixture
def box(tmp_path, monkeypatch) -> Sandbox:
    sandbox = Sandbox(tmp_path)
    monkeypatch.chdir(sandbox.work)
    return sandbox


def refused(box: Sandbox, capsys, key: str, *argv: str) -> str:
    """Run the CLI: exit 2, one line naming ``key``, nothing written to --out but its marker."""
    code, _, err = box.cli(capsys, *argv)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and err.startswith("oscadapt: error: "), err
    assert key in err, err
    written = [p.name for p in box.out.iterdir() if p.name != MARKER] if box.out.exists() else []
    assert not written
    return err


def stopped(box: Sandbox, capsys, fragment: str, *argv: str) -> list[str]:
    """Run the CLI: exit 1, the message on stderr, the CSV kept with every column; its rows."""
    code, out, err = box.cli(capsys, *argv)
    assert code == 1, err
    assert fragment in err and "the trajectory up to there is in" in err, err
    csv = next(box.out.glob("*.csv"))
    rows = csv.read_text().splitlines()
    assert rows[0].split(",")[:11] == ["t", "r", "rdot", "r_des", "rdot_des", "x1", "x2", "K1", "K2",
                                       "phi", "u"]
    assert len(rows) >= 2 and all(len(r.split(",")) == len(rows[0].split(",")) for r in rows)
    return rows


def api_error(call, exc_type, key: str):
    with pytest.raises(exc_type) as info:
        call()
    assert isinstance(info.value, oa.OscadaptError)
    message = str(info.value)
    assert key in message and "\n" not in message and len(message) < 1000, message
    return message


# --------------------------------------------------------------------------------------------
# 1. output names: never outside --out, never a file oscadapt did not write
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("value", ['"../../escape"', '"/tmp/oscadapt-abs"', '".hidden"', '"a b"',
                                   '""', '"x/y"', '"' + "a" * 101 + '"', "5"])
def test_id_that_is_not_a_plain_file_name_is_refused(box, capsys, value):
    refused(box, capsys, "id", "run", "input-relay", "--set", f"id={value}")
    assert not (box.root / "escape").exists() and not Path("/tmp/oscadapt-abs.csv").exists()


def test_id_line_of_a_downloaded_file_is_refused(box, capsys):
    path = box.file("shared.toml", OSCILLATOR.replace('id = "mine"', f'id = "{box.root / "escape"}"'))
    refused(box, capsys, "id", "run", path)
    assert (box.root / "escape.csv").read_text() == "a user's file"


@pytest.mark.parametrize("name", ['"../v"', '"main"', '".v"'])
def test_variant_names_are_plain_file_names(box, capsys, name):
    path = box.file("v.toml", OSCILLATOR + f'[variants.{name}]\nset = {{ "plant.b" = 2.0 }}\n')
    refused(box, capsys, "variants.", "run", path)


def test_a_file_oscadapt_did_not_write_is_never_replaced(box, capsys):
    code, _, _ = box.cli(capsys, "run", box.file("m.toml", OSCILLATOR))
    assert code == 0
    (box.out / "other.csv").write_text("the user's own")
    path = box.file("other.toml", OSCILLATOR.replace('id = "mine"', 'id = "other"'))
    err = refused_in_marked(box, capsys, path)
    assert "other.csv" in err and "did not write" in err
    assert (box.out / "other.csv").read_text() == "the user's own"
    assert box.cli(capsys, "run", box.file("m.toml", OSCILLATOR))[0] == 0  # its own: replaced


def refused_in_marked(box, capsys, path):
    code, _, err = box.cli(capsys, "run", path)
    assert code == 2 and len(err.strip().splitlines()) == 1
    return err


def test_api_with_overrides_refuses_a_path_as_id():
    api_error(lambda: oa.load_scenario("input-relay").with_overrides({"id": "../../escape"}),
              oa.ParameterError, "id")


# --------------------------------------------------------------------------------------------
# 2. divergence at the start and at every step
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("sets", [["initial.r=1e9"], ["solver.divergence_bound=0.5"],
                                  ["initial.rdot=-2e6"]])
def test_state_beyond_the_bound_at_the_start_is_diverged_at_t0(box, capsys, sets):
    argv = ["run", "hardening-spring"] + [a for s in sets for a in ("--set", s)]
    rows = stopped(box, capsys, "diverged at t = 0: the initial state", *argv)
    assert len(rows) == 2 and float(rows[1].split(",")[0]) == 0.0


def test_bound_crossed_from_below_during_the_run():
    with pytest.warns(oa.DivergenceWarning):
        traj = oa.simulate(oa.load_scenario("hardening-spring").with_overrides({"solver.divergence_bound": 2.5}))
    assert traj.diverged and 0 < traj.t_stop < 40 and "exceeds the divergence bound 2.5" in traj.message


def test_api_initial_divergence_keeps_the_initial_sample():
    sc = oa.load_scenario("deadzone-stiffness").with_overrides({"initial.r": 5e6})
    with pytest.warns(oa.DivergenceWarning):
        traj = oa.simulate(sc)
    assert traj.status == "diverged" and traj.t_stop == 0.0 and traj.t.tolist() == [0.0]
    assert traj["r"][0] == 5e6 and "f_u" in traj


# --------------------------------------------------------------------------------------------
# 3. a run that fails before its first sample
# --------------------------------------------------------------------------------------------
def test_failure_at_the_first_step_keeps_a_whole_csv(box, capsys):
    rows = stopped(box, capsys, "integration failed at t = 0", "run", "hardening-spring",
                   "--set", "solver.atol=1e-300")
    assert len(rows) == 2 and rows[0].endswith(",f_u")


def test_api_failure_at_the_first_step_has_every_column():
    full = oa.simulate(oa.load_scenario("hardening-spring").with_overrides({"t_end": 0.05, "events": []}))
    with pytest.warns(oa.DivergenceWarning):
        traj = oa.simulate(oa.load_scenario("hardening-spring").with_overrides({"solver.atol": 1e-300}))
    assert traj.stopped and traj.columns == full.columns and len(traj.t) == 1


# --------------------------------------------------------------------------------------------
# 4. budgets: sizes refused up front, naming the number and the key that raises the limit
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("sets, keys", [
    (["t_end=1e9"], ["1e+11", "solver.max_samples"]),
    (["output_dt=1e-9"], ["4e+10", "solver.max_samples"]),
    (["t_end=1e300", "output_dt=1e-300"], ["solver.max_samples"]),
    (["solver.max_events=1000000000"], ["solver.max_events = 1000000000", "solver.max_memory_mb"]),
    (["solver.max_step=1e-300"], ["4e+301", "solver.max_steps"]),
    (["solver.max_samples=0"], ["solver.max_samples"]),
])
def test_absurd_sizes_are_refused_up_front(box, capsys, sets, keys):
    err = refused(box, capsys, keys[-1], "run", "hardening-spring", *[a for s in sets for a in ("--set", s)])
    assert all(k in err for k in keys), err


def test_raising_the_limit_admits_the_run():
    sc = oa.load_scenario("hardening-spring").with_overrides({"output_dt": 1e-5, "solver.max_samples": 5_000_000})
    assert sc.schedule().n_samples() == 4_000_001


def test_oversized_scenario_file_is_refused_before_it_is_read(box, capsys):
    path = box.work / "huge.toml"
    with open(path, "wb") as fh:
        fh.truncate(17 * 2**20)  # sparse: costs no disk
    refused(box, capsys, "MiB", "run", str(path))


def test_batch_of_trajectories_beyond_the_memory_budget_is_refused():
    api_error(lambda: oa.simulate_many("hardening-spring", {"controller.lambda3": np.ones(100_000)}),
              oa.OscadaptError, "solver.max_memory_mb")


def test_nesting_beyond_the_limit_is_refused():
    deep: list = [1.0]
    for _ in range(40):
        deep = [deep]
    api_error(lambda: oa.load_scenario("hardening-spring").with_overrides({"controller.gains": deep}),
              oa.ScenarioError, "controller.gains")


# --------------------------------------------------------------------------------------------
# 5. runs that never end: step budget and minimum step, a clean stop; Ctrl-C
# --------------------------------------------------------------------------------------------
def test_step_budget_stops_the_run_with_its_trajectory(box, capsys):
    rows = stopped(box, capsys, "solver.max_steps = 100", "run", "hardening-spring",
                   "--set", "solver.max_step=1.0", "--set", "solver.max_steps=100")
    assert 2 < len(rows) < 4002


def test_minimum_step_stops_the_run(box, capsys):
    stopped(box, capsys, "shorter than solver.min_step = 0.04", "run", "hardening-spring",
            "--set", "solver.min_step=0.04")


def test_api_budget_stop_is_status_failed():
    with pytest.warns(oa.DivergenceWarning):
        traj = oa.simulate(oa.load_scenario("hardening-spring").with_overrides(
            {"solver.max_step": 1.0, "solver.max_steps": 100}))
    assert traj.status == "failed" and traj.stopped and not traj.diverged and traj.t_stop < 40


@pytest.mark.parametrize("sets, key", [(["solver.max_step=0.05", "solver.min_step=0.1"], "solver.min_step"),
                                       (["solver.min_step=-1"], "solver.min_step"),
                                       (["solver.max_steps=1.5"], "solver.max_steps"),
                                       (["solver.max_memory_mb=0"], "solver.max_memory_mb")])
def test_budget_options_are_checked(box, capsys, sets, key):
    refused(box, capsys, key, "run", "hardening-spring", *[a for s in sets for a in ("--set", s)])


# --------------------------------------------------------------------------------------------
# 6. wrong shapes of the scenario itself
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("key", ["controller", "solver", "variants", "claims", "plot", "plant",
                                 "command", "initial", "events", "model"])
def test_a_number_where_a_table_is_expected(box, capsys, key):
    refused(box, capsys, key, "run", "input-relay", "--set", f"{key}=5")


@pytest.mark.parametrize("sets, key", [
    (["controller.adapt_from=\"x\""], "controller.adapt_from"),
    (["variants.linear.set=5"], "variants.linear.set"),
    (['events=[{t = 1.0, set = 5}]'], "events[0].set"),
    (['events=[{t = 1.0}]'], "events[0]"),
    (['claims=[{id = "a", says = "b", measure = "err", op = "<", threshold = 1, window = 5}]'], "claims[0].window"),
    (['claims=[{id = "a", says = "b", measure = "abs_error_at", op = "<", threshold = 1}]'], "claims[0].t"),
    (["controller.kind=[1]"], "controller.kind"),
    (["figure=1e9"], "figure"),
    (['title="two\\nlines"'], "title"),
])
def test_wrong_shapes_inside_tables(box, capsys, sets, key):
    refused(box, capsys, key, "run", "hardening-spring", *[a for s in sets for a in ("--set", s)])


@pytest.mark.parametrize("overrides, exc_type, key", [
    ({"controller": 5}, oa.ScenarioError, "controller"),
    ({5: 1}, oa.ScenarioError, "5"),
    (None, oa.ScenarioError, "overrides"),
    ("controller.lambda3", oa.ScenarioError, "overrides"),
    ({"": 1}, oa.ScenarioError, "''"),
    ({"controller..p": 1}, oa.ScenarioError, "controller..p"),
    ({"controller.lambda3": None, "controller.p": object()}, oa.ParameterError, "controller.p"),
    ({"controller.lambda3": {1: 2}}, oa.ScenarioError, "controller.lambda3"),
    ({"controller.lambda3": 1 + 2j}, oa.ParameterError, "controller.lambda3"),
])
def test_api_with_overrides_of_the_wrong_shape(overrides, exc_type, key):
    api_error(lambda: oa.load_scenario("hardening-spring").with_overrides(overrides), exc_type, key)


@pytest.mark.parametrize("call, key", [
    (lambda: oa.simulate_many("hardening-spring", {"controller.lambda3": ["1.0", "x"]}), "controller.lambda3[0]"),
    (lambda: oa.simulate_many("hardening-spring", {"controller.lambda3": [1.0, True]}), "controller.lambda3[1]"),
    (lambda: oa.simulate_many("hardening-spring", {"controller.lambda3": 5.0}), "controller.lambda3"),
    (lambda: oa.simulate_many("hardening-spring", {"controller.lambda3": [[1.0, 2.0]]}), "controller.lambda3[0]"),
    (lambda: oa.simulate_many("hardening-spring", {"plant.b": [-1.0, 0.0, 1.0]}), "plant.b = 0"),
    (lambda: oa.simulate_many("hardening-spring", {"solver.max_events": [100, 150.5, 200]}), "solver.max_events"),
    (lambda: oa.simulate_many("hardening-spring", {"controller.lambda3": [1.0, np.nan]}), "controller.lambda3[1]"),
    (lambda: oa.simulate_many("hardening-spring", {"controller.lambda3": [1.0], "plant.b": [1.0, 2.0]}), "plant.b"),
    (lambda: oa.simulate_many("hardening-spring", {"colour": [1.0]}), "colour"),
    (lambda: oa.simulate_many("hardening-spring", {}), "overrides"),
    (lambda: oa.simulate_many("hardening-spring", {"controller.lambda3": [1.0]}, summary="yes"), "summary"),
    (lambda: oa.simulate(5), "scenario"),
    (lambda: oa.simulate("hardening-spring", engine=["fast"]), "engine"),
    (lambda: oa.load_scenario("hardening-spring").variant(5), "variant"),
])
def test_api_bad_arguments_raise_oscadapt_errors(call, key):
    api_error(call, oa.OscadaptError, key)


# --------------------------------------------------------------------------------------------
# 7. files that are not UTF-8
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("command", ["run", "show"])
@pytest.mark.parametrize("content", [b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe binary",
                                     OSCILLATOR.replace('"mine"', '"caf\xe9"').encode("latin-1")])
def test_non_utf8_files_give_one_line(box, capsys, command, content):
    path = box.file("enc.toml", content)
    err = refused(box, capsys, "UTF-8", command, path)
    assert "enc.toml" in err


@pytest.mark.parametrize("text, key", [("id = [\n", "malformed TOML"), ("\x00", "malformed TOML")])
def test_malformed_files_still_give_one_line(box, capsys, text, key):
    refused(box, capsys, key, "run", box.file("bad.toml", text))


# --------------------------------------------------------------------------------------------
# 8. Corollary 2 poles
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("poles, fragment", [
    ('["a", "b", "c"]', "[re, im] pair"), ("[[-1.0, -2.0, -3.0]]", "[re, im] pair"),
    ("{ a = 1.0 }", "[re, im] pair"), ("[[-1.0, 2.0], -1.0, -2.0]", "conjugate"),
    ("[[-1.0, 1.0], [-1.0, -1.1], -2.0]", "conjugate"), ("[true, -1.0, -2.0]", "[re, im] pair"),
    ("[[1.0, 1.0], [1.0, -1.0], -2.0]", "negative real parts"), ("[]", "non-empty"),
])
def test_bad_poles_give_one_line(box, capsys, poles, fragment):
    err = refused(box, capsys, "controller.poles", "run", EXAMPLE, "--set", f"controller.poles={poles}")
    assert fragment in err


def test_complex_poles_are_writable_as_pairs(box, capsys):
    text = Path(EXAMPLE).read_text().replace("poles = [-1.0, -1.5, -2.0]",
                                             "poles = [[-1.0, 1.0], [-1.0, -1.0], -2.0]")
    text = text[:text.index("\n[model]")] + text[text.index("\n[plot]"):]  # K_s was for other poles
    code, _, err = box.cli(capsys, "run", box.file("complex.toml", text))
    assert code == 0, err
    sc = oa.load_scenario(box.work / "complex.toml")
    api = sc.with_overrides({"controller.poles": np.array([-1 + 1j, -1 - 1j, -2.0])})
    assert api.data["controller"]["poles"] == [[-1.0, 1.0], [-1.0, -1.0], [-2.0, 0.0]]
    assert abs(oa.simulate(sc)["x1"][-1]) < 1e-6


# --------------------------------------------------------------------------------------------
# 9. integers too large for a float
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("key", ["plant.b", "t_end", "controller.lambda3", "solver.max_events", "initial.r"])
def test_400_digit_literal_in_set(box, capsys, key):
    refused(box, capsys, key, "run", "hardening-spring", "--set", f"{key}={HUGE}")


def test_400_digit_literal_in_a_file(box, capsys):
    refused(box, capsys, "t_end", "run", box.file("big.toml", OSCILLATOR.replace("t_end = 2.0", f"t_end = {HUGE}")))


def test_literal_beyond_python_int_conversion(box, capsys):
    refused(box, capsys, "digits", "run", box.file("big.toml", OSCILLATOR.replace("t_end = 2.0", "t_end = " + "9" * 5000)))
    refused(box, capsys, "digits", "run", "hardening-spring", "--set", "plant.b=" + "9" * 5000)


@pytest.mark.parametrize("call, key", [
    (lambda: oa.load_scenario("hardening-spring").with_overrides({"plant.b": 10**400}), "plant.b"),
    (lambda: oa.load_scenario("hardening-spring").with_overrides({"controller.gains": [10**400]}), "controller.gains[0]"),
    (lambda: __import__("oscadapt.nonlinear", fromlist=["Cubic"]).Cubic(k1=10**400, k3=1.0), "k1"),
    (lambda: __import__("oscadapt.control", fromlist=["theorem1"]).theorem1([[10**400]], 1.0, 1.0, 1.0), "M"),
    (lambda: oa.SolverOptions(max_events=10**400), "max_events"),
])
def test_api_huge_integers_raise_parameter_error(call, key):
    api_error(call, oa.ParameterError, key)


# --------------------------------------------------------------------------------------------
# 10. wrong input that used to be accepted without a word
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("sets, key", [
    (["plot.colour=1"], "plot.colour"), (['plot.layout="spiral"'], "plot.layout"),
    (["model.K_s=[[1.0, 1.0]]"], "model"),
])
def test_plot_and_model_tables_are_checked(box, capsys, sets, key):
    refused(box, capsys, key, "run", "hardening-spring", *[a for s in sets for a in ("--set", s)])


@pytest.mark.parametrize("sets, key", [
    (['controller.Lambda=[["20.0", 0, 0], [0, 20, 0], [0, 0, 20]]'], "controller.Lambda"),
    (["controller.Lambda=[[true, 0, 0], [0, 20, 0], [0, 0, 20]]"], "controller.Lambda"),
    (["initial.x=[0.1, 0.0, 0.0]", "initial.r=1.0"], "initial.x and initial.r"),
])
def test_state_space_inputs_are_checked(box, capsys, sets, key):
    refused(box, capsys, key, "run", EXAMPLE, *[a for s in sets for a in ("--set", s)])


def test_numpy_scalars_are_numbers_everywhere():
    sc = oa.load_scenario("deadzone-stiffness").with_overrides({
        "initial.r": np.float32(0.25), "t_end": np.int64(12), "controller.lambda3": np.float64(3.0),
        "solver.max_events": np.int32(5000), "plant.b": np.int16(5), "output_dt": np.float64(0.02)})
    traj = oa.simulate(sc)
    assert traj.status == "ok" and traj["r"][0] == 0.25 and traj.t[-1] == 12.0
    assert type(sc.data["t_end"]) is int and type(sc.data["initial"]["r"]) is float
    lin = oa.load_scenario("input-relay").variant("linear").with_overrides({"controller.gains": np.array([-2.0, -4.0])})
    assert lin.data["controller"]["gains"] == [-2.0, -4.0]


def test_integral_floats_are_integers_for_integer_options():
    sc = oa.load_scenario("hardening-spring").with_overrides({"solver.max_events": 1000.0})
    assert sc.schedule().options.max_events == 1000
    api_error(lambda: oa.load_scenario("hardening-spring").with_overrides({"solver.max_events": 1000.5}),
              oa.ParameterError, "solver.max_events")


# --------------------------------------------------------------------------------------------
# 11. messages
# --------------------------------------------------------------------------------------------
def test_huge_wrong_matrix_is_not_echoed():
    sc = oa.load_scenario(EXAMPLE)
    message = api_error(lambda: sc.with_overrides({"controller.Lambda": np.zeros((2000, 2000))}),
                        oa.ParameterError, "controller.Lambda")
    assert "2000 x 2000" in message
    message = api_error(lambda: sc.with_overrides({"controller.Lambda": [[0.0] * 300] * 300}),
                        oa.ParameterError, "controller.Lambda")
    assert "..." in message


def test_huge_string_value_is_cut(box, capsys):
    err = refused(box, capsys, "controller.lambda3", "run", "hardening-spring", "--set",
                  "controller.lambda3=" + "x" * 100_000)
    assert len(err) < 400


def test_bad_value_inside_a_variant_names_the_variant(box, capsys):
    path = box.file("v.toml", OSCILLATOR + '[variants.weak]\nset = { "plant.b" = 0.0 }\n')
    err = refused(box, capsys, "variants.weak", "run", path)
    assert "plant.b = 0.0" in err


def test_disk_full_names_the_file_not_the_temporary(box, capsys, monkeypatch):
    from oscadapt import output

    class Full(io.StringIO):
        def write(self, text):
            raise OSError(errno.ENOSPC, "No space left on device")

    def full_disk(path, *args, **kwargs):
        """The CSV's temporary file is made, then every write to it fails as on a full disk."""
        fh = open(path, *args, **kwargs)
        if ".csv." not in str(path):
            return fh
        fh.close()
        return Full()

    monkeypatch.setattr(output, "open", full_disk, raising=False)
    code, _, err = box.cli(capsys, "run", "deadzone-stiffness")
    assert code == 2 and "No space left on device" in err and "deadzone-stiffness.csv" in err
    assert len(err.strip().splitlines()) == 1
    assert [p.name for p in box.out.iterdir()] == [MARKER]  # no temporary, no partial file


def test_file_size_limit_names_the_file(box):
    """A real write error (RLIMIT_FSIZE) in a subprocess: the message names the CSV."""
    import resource

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))

    proc = subprocess.run([sys.executable, "-m", "oscadapt", "run", "deadzone-stiffness", "--out", str(box.out)],
                          capture_output=True, text=True, preexec_fn=limit, cwd=box.work, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "deadzone-stiffness.csv" in proc.stderr and ".tmp" not in proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not [p for p in box.out.iterdir() if p.name.endswith(".tmp")]


def test_stale_temporaries_are_removed_live_ones_kept(box, capsys):
    assert box.cli(capsys, "run", box.file("m.toml", OSCILLATOR))[0] == 0
    dead = box.out / ".mine.csv.999999999.abc123.tmp"
    live = box.out / f".mine.png.{os.getpid()}.abc123.tmp"
    dead.write_text("partial")
    live.write_text("being written")
    assert box.cli(capsys, "run", box.file("m.toml", OSCILLATOR))[0] == 0
    assert not dead.exists() and live.exists()


# --------------------------------------------------------------------------------------------
# the API raises only OscadaptError subclasses, and the contract holds as before
# --------------------------------------------------------------------------------------------
def test_foreign_out_folder_still_refused(box, capsys):
    refused(box, capsys, "did not write", "run", "hardening-spring", "--out", str(box.work))


def test_read_only_out_folder_still_refused(box, capsys):
    ro = box.root / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if os.access(ro, os.W_OK):
            pytest.skip("running as a user who can write anywhere")
        refused(box, capsys, "cannot write", "run", "hardening-spring", "--out", str(ro / "sub"))
    finally:
        ro.chmod(0o700)


def test_layouts_of_the_schema_are_the_drawn_ones():
    from oscadapt.plot import DRAW
    from oscadapt.scenarios.schema import LAYOUTS

    assert set(DRAW) == set(LAYOUTS)


# --------------------------------------------------------------------------------------------
# signals: SIGINT (exit 130, no partial file) and SIGKILL (no truncated file; temporaries
# removed by the next run), on run and reproduce
# --------------------------------------------------------------------------------------------
def _start(box, *argv):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    return subprocess.Popen([sys.executable, "-m", "oscadapt", *argv, "--out", str(box.out)], cwd=box.work,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(predicate, timeout=60.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return False


def _temporaries(box):
    return [p for p in box.out.iterdir() if p.name.endswith(".tmp")] if box.out.exists() else []


def _assert_whole(box):
    """Every file in --out is whole, and no temporary is left."""
    for p in box.out.iterdir():
        _assert_whole_file(p)
    assert not _temporaries(box)


LONG_RUN = ["run", "hardening-spring", "--set", "t_end=4000", "--set", "events=[]", "--set", "solver.max_step=1.0"]


@pytest.mark.parametrize("argv", [LONG_RUN, ["reproduce"]], ids=["run", "reproduce"])
def test_sigint_exits_130_without_a_partial_file(box, argv):
    proc = _start(box, *argv)
    assert _wait_for(lambda: (box.out / MARKER).exists())
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "oscadapt: interrupted" and "Traceback" not in err
    if argv[0] == "run":
        assert [p.name for p in box.out.iterdir()] == [MARKER]
    _assert_whole(box)


@pytest.mark.parametrize("argv", [["run", "input-relay"], ["reproduce"]], ids=["run", "reproduce"])
def test_sigkill_leaves_no_truncated_file_and_the_next_run_cleans_up(box, capsys, argv):
    proc = _start(box, *argv)
    _wait_for(lambda: bool(_temporaries(box)) or proc.poll() is not None, timeout=120)
    proc.kill()
    proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL, "the run ended before a file was being written"
    for p in box.out.iterdir():  # whatever was renamed into place is whole
        if not p.name.endswith(".tmp"):
            _assert_whole_file(p)
    code, _, err = box.cli(capsys, "run", box.file("m.toml", OSCILLATOR))
    assert code == 0, err
    _assert_whole(box)


def _assert_whole_file(p: Path):
    """A CSV with complete rows, a PNG with its end chunk."""
    if p.suffix == ".csv":
        text = p.read_text()
        rows = text.splitlines()
        assert text.endswith("\n") and all(len(r.split(",")) == len(rows[0].split(",")) for r in rows)
    elif p.suffix == ".png":
        assert p.read_bytes().endswith(b"IEND\xaeB`\x82")


def test_a_folder_left_with_only_the_markers_temporary_is_still_oscadapts(tmp_path):
    """A process killed while it wrote the marker of a new folder leaves only the marker's
    temporary (of a dead pid): the next run takes the folder; with any other file it refuses."""
    from oscadapt.output import MARKER, prepare_output_dir

    dead = 2**22 + 12345  # above Linux's default pid_max: nobody's
    out = tmp_path / "out"
    out.mkdir()
    (out / f".{MARKER}.{dead}.abc123.tmp").write_text("partial")
    prepare_output_dir(out)
    assert sorted(p.name for p in out.iterdir()) == [MARKER]
    other = tmp_path / "other"
    other.mkdir()
    (other / f".{MARKER}.{dead}.abc123.tmp").write_text("partial")
    (other / "notes.txt").write_text("mine")
    with pytest.raises(oa.OscadaptError, match="holds files oscadapt did not write"):
        prepare_output_dir(other)
    assert (other / "notes.txt").read_text() == "mine"

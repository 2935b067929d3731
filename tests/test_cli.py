"""The command line: every command, and bad input giving exit 2, a message and no traceback."""

from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys

import pytest

import oscadapt as oa
from oscadapt.cli import main, parse_value


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_list_shows_every_scenario(capsys):
    code, out, _ = run_cli(capsys, "list")
    assert code == 0
    lines = out.strip().splitlines()
    assert [line.split("\t")[0] for line in lines] == oa.scenarios.all_ids()
    assert lines[0].split("\t")[1].startswith("Fig. 1")


def test_show_prints_loadable_toml(capsys, tmp_path):
    code, out, _ = run_cli(capsys, "show", "input-relay")
    assert code == 0
    path = tmp_path / "copy.toml"
    path.write_text(out)
    assert oa.load_scenario(path).variant_names == ["linear", "linear-no-relay", "relay-M1"]


def test_run_writes_csv_and_png_with_set(capsys, tmp_path):
    out_dir = tmp_path / "out"
    code, out, _ = run_cli(capsys, "run", "deadzone-stiffness", "--set", "controller.lambda3=20",
                           "--set", "initial.rdot=0.1", "--out", str(out_dir))
    assert code == 0, out
    header = (out_dir / "deadzone-stiffness.csv").read_text().splitlines()[0].split(",")
    assert header == ["t", "r", "rdot", "r_des", "rdot_des", "x1", "x2", "K1", "K2", "phi", "u", "f_u"]
    assert (out_dir / "deadzone-stiffness.png").read_bytes().startswith(b"\x89PNG")
    # held part: r -> r(0) + r'(0)/c = 0.1 + 0.1
    rows = (out_dir / "deadzone-stiffness.csv").read_text().splitlines()
    r_at_10 = float(rows[1 + 1000].split(",")[1])
    assert r_at_10 == pytest.approx(0.2, abs=1e-3)


def test_run_of_a_diverging_variant_keeps_csv_and_says_so(capsys, tmp_path):
    code, out, err = run_cli(capsys, "run", "input-relay", "--variant", "relay-M1", "--out", str(tmp_path))
    assert code == 1
    assert "diverged at t =" in err
    assert len((tmp_path / "input-relay--relay-M1.csv").read_text().splitlines()) > 100


def test_output_folder_of_somebody_else_is_refused(capsys, tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    code, _, err = run_cli(capsys, "run", "deadzone-stiffness", "--out", str(tmp_path))
    assert code == 2 and "did not write" in err
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_reproduce_subset_writes_claims(tmp_path):
    from oscadapt.reproduce import reproduce

    rep = reproduce(tmp_path, ids=["deadzone-stiffness", "input-quadratic"])
    assert rep.all_as_expected
    text = (tmp_path / "claims.md").read_text()
    assert "adaptation held: r approaches 0.3" in text and "as expected" in text
    assert (tmp_path / "claims.json").read_text().startswith("[")
    assert (tmp_path / "fig16-input-quadratic.png").exists()
    assert (tmp_path / "input-quadratic--linear-input.csv").exists()


@pytest.mark.parametrize("argv, message", [
    (["run", "fig99"], "unknown scenario 'fig99'"),
    (["run", "hardening-spring", "--set", "plant.colour=3"], "plant.colour is not a known key"),
    (["run", "hardening-spring", "--set", "controller.lambda1=-5"], "controller.lambda1 = -5"),
    (["run", "hardening-spring", "--set", "plant.b=0"], "plant.b = 0"),
    (["run", "deadzone-stiffness", "--set", "t_end=0"], "t_end = 0"),
    (["run", "deadzone-stiffness", "--set", "t_end=-3"], "t_end = -3"),
    (["run", "hardening-spring", "--set", "controller.lambda3=fast"], "controller.lambda3 = 'fast'"),
    (["run", "hardening-spring", "--set", "controller.lambda3=nan"], "finite"),
    (["run", "hardening-spring", "--set", "lambda3"], "expected KEY=VALUE"),
    (["run", "{missing}"], "no scenario file"),
    (["run", "{malformed}"], "malformed TOML"),
    (["run", "hardening-spring", "--out", "{file}/sub"], "cannot write"),
    (["run", "hardening-spring", "--out", "{file}"], "is a file"),
    (["run", "hardening-spring", "--engine", "warp"], "--engine 'warp'"),
    (["run", "hardening-spring", "--variant", "nope"], "no variant 'nope'"),
    (["reproduce", "--engine", "warp"], "--engine 'warp'"),
    (["frobnicate"], "invalid choice"),
    (["run"], "required"),
])
def test_bad_input_exits_2_with_one_line(argv, message, capsys, tmp_path):
    (tmp_path / "bad.toml").write_text("id = [\n")
    (tmp_path / "plain").write_text("x")
    subs = {"{missing}": str(tmp_path / "absent.toml"), "{malformed}": str(tmp_path / "bad.toml"),
            "{file}": str(tmp_path / "plain")}
    argv = [next((a.replace(k, v) for k, v in subs.items() if k in a), a) for a in argv]
    if "--out" not in argv and argv[0] == "run":
        argv += ["--out", str(tmp_path / "out")]
    with pytest.raises(SystemExit) if message in ("invalid choice", "required") else _nothing():
        code, out, err = run_cli(capsys, *argv)
        assert code == 2
        assert message in err and "Traceback" not in err
        assert len(err.strip().splitlines()) == 1
    if message in ("invalid choice", "required"):
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_console_script_prints_no_traceback(tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.run([sys.executable, "-m", "oscadapt", "run", "hardening-spring", "--set",
                           "controller.p=-1", "--out", str(tmp_path)], capture_output=True, text=True, env=env)
    assert proc.returncode == 2
    assert proc.stderr.strip() == ("oscadapt: error: controller.p = -1 is not allowed: "
                                   "expected a number > 0")


def test_console_script_exits_0_with_its_output_whole(tmp_path):
    """The console script (cli.run) skips the garbage collector's walk at exit: what the
    command wrote and printed is whole, and the status is main's."""
    import tomllib

    script = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())["project"]["scripts"]
    assert script == {"oscadapt": "oscadapt.cli:run"}
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.run([sys.executable, "-m", "oscadapt", "run", "deadzone-stiffness", "--set", "t_end=2",
                           "--out", str(tmp_path)], capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.endswith("\n") and "deadzone-stiffness" in proc.stdout
    rows = (tmp_path / "deadzone-stiffness.csv").read_text().splitlines()
    assert rows[0].startswith("t,") and len(rows) > 100
    assert all(len(r.split(",")) == len(rows[0].split(",")) for r in rows)


@pytest.mark.parametrize("command", ["list", "show", "run", "reproduce"])
def test_help_on_every_command(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    assert "usage: oscadapt" in capsys.readouterr().out


def test_set_values_are_parsed():
    assert parse_value("10") == 10 and parse_value("1e-3") == 1e-3
    assert parse_value("true") is True and parse_value("[-2.0, -4.0]") == [-2.0, -4.0]
    assert parse_value("linear") == "linear" and parse_value('"x y"') == "x y"


def test_a_ctrl_c_swallowed_in_a_weakref_callback_prints_no_traceback(capsys):
    """Python reports a KeyboardInterrupt raised inside a garbage-collector callback as an
    'Exception ignored' traceback; the CLI remembers the signal and keeps stderr to its one line."""
    import gc
    import sys

    from oscadapt.cli import _Interrupt

    class Raises:
        def __init__(self, exc):
            self.exc = exc

        def __del__(self):
            raise self.exc

    before = sys.unraisablehook
    sys.unraisablehook = _Interrupt.unraisable
    _Interrupt.seen = True
    try:
        Raises(KeyboardInterrupt())
        gc.collect()
        assert capsys.readouterr().err == ""
        Raises(ValueError("boom"))  # any other exception is still reported
        gc.collect()
        assert "boom" in capsys.readouterr().err
    finally:
        _Interrupt.seen = False
        sys.unraisablehook = before

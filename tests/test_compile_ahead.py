"""A cold ``reproduce --engine fast`` compiles the other runs' loop structures in a process of
their own while its first run compiles the integrator: that process compiles each structure
once, not the first run's nor those the cache holds, skips what cannot be compiled, never
compiles the integrator, and is stopped with the command by Ctrl-C."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest


def _python(code: str, env: dict) -> str:
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                         text=True, timeout=900, env={**os.environ, **env})
    assert out.returncode == 0, out.stderr
    return out.stdout.strip().splitlines()[-1]


def test_the_loop_compiler_imports_without_the_integrator():
    out = _python("""
        import sys
        import oscadapt.sim.fast.codegen
        print("oscadapt.sim.fast.integrator" in sys.modules)
    """, {})
    assert out == "False"


def test_compiling_ahead_compiles_each_other_structure_once_and_skips_what_fails(tmp_path):
    out = _python("""
        import json, sys
        from oscadapt.reproduce import _compile_ahead
        from oscadapt.scenarios import load_scenario
        from oscadapt.sim.fast import codegen

        first = ("hardening-spring", "main")
        _compile_ahead([("deadzone-stiffness", "main"), ("no-such-scenario", "main"), first,
                        ("deadzone-stiffness", "main")], first)
        def name(sid):
            loop = load_scenario(sid).schedule().segments[0].loop
            return "loop_" + codegen.key(codegen.compiled(loop)) + ".py"
        folder = codegen.cache_dir()
        print(json.dumps({"files": sorted(p.name for p in folder.glob("loop_*.py")),
                          "deadzone": name("deadzone-stiffness"), "first": name("hardening-spring"),
                          "integrator": "oscadapt.sim.fast.integrator" in sys.modules}))
    """, {"OSCADAPT_CACHE_DIR": str(tmp_path / "cache"), "NUMBA_CACHE_DIR": str(tmp_path / "numba")})
    got = json.loads(out)
    assert got["files"] == [got["deadzone"]]
    assert got["first"] != got["deadzone"]
    assert got["integrator"] is False


def test_compiling_ahead_leaves_alone_what_the_cache_holds(tmp_path):
    env = {"OSCADAPT_CACHE_DIR": str(tmp_path / "cache"), "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    code = """
        import sys
        from oscadapt.reproduce import _compile_ahead
        _compile_ahead([("deadzone-stiffness", "main")], ("hardening-spring", "main"))
        print(sorted(m for m in sys.modules if m.startswith("oscadapt_loop_")))
    """
    first, again = _python(code, env), _python(code, env)
    assert first.startswith("['oscadapt_loop_") and again == "[]"


def _stat(pid: int) -> list[str]:
    """The fields of /proc/PID/stat after the command's name (state, parent, ...); [] when the
    process is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return []


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_ctrl_c_while_the_integrator_compiles_stops_the_process_compiling_ahead(tmp_path):
    env = {**os.environ, "OSCADAPT_CACHE_DIR": str(tmp_path / "cache"),
           "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    proc = subprocess.Popen([sys.executable, "-m", "oscadapt", "reproduce", "--engine", "fast",
                             "--out", str(tmp_path / "out")], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    children: list[int] = []
    for _ in range(300):
        children = [int(p) for p in os.listdir("/proc") if p.isdigit() and _stat(int(p))[1:2] == [str(proc.pid)]]
        if children or proc.poll() is not None:
            break
        time.sleep(0.1)
    assert children, "no process compiles ahead"
    time.sleep(2.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "oscadapt: interrupted" and "Traceback" not in err
    assert not any(_stat(c)[:1] not in ([], ["Z"]) for c in children)  # gone, or a zombie


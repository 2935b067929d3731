"""The compiled code's cache key follows the code a loop really runs: the declared methods it
wraps and, transitively, every helper they call, in whatever module, and nothing else.

Each key is computed in a fresh process (as a user's next run would), on element modules
written to a temporary folder and edited between the runs.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

HELPERS = textwrap.dedent("""
    from numba.extending import register_jitable

    @register_jitable
    def scale():
        return 2.0
""")

PARTS = textwrap.dedent("""
    from dataclasses import dataclass

    import ck_helpers
    from oscadapt.nonlinear.base import HybridElement, register
    from oscadapt.parts import param

    @register("ck-used")
    @dataclass(frozen=True)
    class Used(HybridElement):
        k: float = param(1.0, doc="the slope")

        @staticmethod
        def map(mode, mem, z, v, k):
            return ck_helpers.scale() * k * v

    @register("ck-unused")
    @dataclass(frozen=True)
    class Unused(HybridElement):
        k: float = param(1.0, doc="the slope")

        @staticmethod
        def map(mode, mem, z, v, k):
            return k * v
""")

SCRIPT = textwrap.dedent("""
    import sys, warnings
    sys.path.insert(0, sys.argv[1])
    import ck_parts, oscadapt as oa
    from oscadapt.sim.fast import codegen
    warnings.simplefilter("ignore")
    sc = oa.load_scenario("hardening-spring").with_overrides(
        {"plant.stiffness": {"kind": "ck-used", "k": 1.0}, "t_end": 3.0, "events": []})
    print(codegen.key(codegen.compiled(sc.schedule().segments[0].loop)))
    if "--run" in sys.argv:
        print(repr(float(oa.simulate(sc, engine="fast")["r"][-1])))
""")


@pytest.fixture
def modules(tmp_path):
    (tmp_path / "ck_helpers.py").write_text(HELPERS)
    (tmp_path / "ck_parts.py").write_text(PARTS)
    return tmp_path


def _key(folder: Path, run: bool = False) -> list[str]:
    """The loop's key (and with ``run`` its r at the end, by the fast engine) in a new process."""
    env = {**os.environ, "OSCADAPT_CACHE_DIR": str(folder / "cache")}
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(folder), *(["--run"] if run else [])],
                         env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    return out.stdout.split()


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))


def test_an_edit_of_an_element_the_loop_does_not_use_keeps_its_key(modules):
    (before,) = _key(modules)
    _edit(modules / "ck_parts.py", "        return k * v", "        return 2.0 * k * v")
    assert _key(modules) == [before]
    _edit(modules / "ck_parts.py", "return ck_helpers.scale() * k * v", "return ck_helpers.scale() * k * v + 0.0")
    assert _key(modules) != [before]


def test_an_edit_of_a_helper_in_another_module_changes_the_key(modules):
    (before,) = _key(modules)
    _edit(modules / "ck_helpers.py", "return 2.0", "return 3.0")
    assert _key(modules) != [before]


@pytest.mark.slow
def test_an_edited_helper_in_another_module_is_compiled_afresh(modules):
    """The helper's edit shows in the fast engine's result (not numba's cached machine code of
    the first version), and the unedited helper's result comes back from the cache."""
    key, r_before = _key(modules, run=True)
    _edit(modules / "ck_helpers.py", "return 2.0", "return 3.0")
    key_edited, r_edited = _key(modules, run=True)
    assert key_edited != key and abs(float(r_edited) - float(r_before)) > 1e-9  # a stiffer spring
    _edit(modules / "ck_helpers.py", "return 3.0", "return 2.0")
    assert _key(modules, run=True) == [key, r_before]

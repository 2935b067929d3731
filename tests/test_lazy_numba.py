"""numba is imported only where something is compiled: a command on the reference engine
(a run, its claims, its figure) starts without it, and the helpers that declared methods call
(:func:`oscadapt.parts.helper`) are still compiled in by the fast engine, also those declared
after it was first used."""

from __future__ import annotations

import subprocess
import sys
import textwrap


def _python(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                         text=True, timeout=900)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_a_reference_run_with_its_claims_and_figure_does_not_import_numba():
    out = _python("""
        import sys, warnings
        warnings.simplefilter("ignore")
        import oscadapt as oa, oscadapt.cli, oscadapt.reproduce
        from oscadapt.claims import check_claims
        from oscadapt.plot import figure_png
        sc = oa.load_scenario("stick-slip").with_overrides({"t_end": 2.0})
        runs = {"main": oa.simulate(sc)}
        check_claims(sc, runs)
        figure_png(sc, runs)
        print(sorted(m for m in sys.modules if m.split(".")[0] in ("numba", "llvmlite")))
    """)
    assert out == "[]"


def test_a_helper_declared_after_the_fast_engine_is_compiled_in():
    out = _python("""
        import numba
        import oscadapt.sim.fast
        from oscadapt.parts import helper

        @helper
        def twice(x):
            return 2.0 * x

        @numba.njit
        def caller(x):
            return twice(x) + 1.0

        print(caller(3.0), twice(3.0))
    """)
    assert out == "7.0 6.0"

"""The cost of one sampled-data controller step: Python (numba-compiled map and plain Python)
and the exported C code.

    PYTHONPATH=src python benchmarks/digital_step.py [--out benchmarks/DIGITAL_RESULTS.md]

Python: ``ctrl.step(x)`` in a loop (the best of 5 repeats of 100 000 calls, after a warm-up).
C: ``NAME_step`` called 10^7 times from a C loop (cc -O2, the best of 5), its measurements
varying so that nothing is hoisted out of the loop.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from conditions import load, machine  # noqa: E402

import oscadapt as oa  # noqa: E402
from oscadapt.digital import discretize  # noqa: E402
from oscadapt.digital.c_export import c_identifier, export_c  # noqa: E402

CASES = [("hardening-spring", "main", "the n = 2 law"), ("drift", "sigma", "sigma-modification"),
         ("drift", "projection", "projection"), ("unknown-sign", "main", "Nussbaum gain, n = 2"),
         ("unknown-sign-third-order", "main", "Nussbaum gain, Corollary 2, n = 3")]

C_BENCH = r"""
#include <stdio.h>
#include <time.h>
#include "NAME.h"
int main(void)
{
    NAME_state s;
    NAME_real meas[UP_NM], u[UP_NU];
    double best = 1e300, sink = 0.0;
    int rep, i;
    long k;
    for (rep = 0; rep < 5; rep++) {
        clock_t t0;
        double dt;
        NAME_init(&s);
        t0 = clock();
        for (k = 0; k < 10000000L; k++) {
            for (i = 0; i < UP_NM; i++) {
                meas[i] = (NAME_real)(1e-3 * (double)((k + i) % 1000) - 0.5);
            }
            NAME_step(&s, meas, u);
            sink += (double)u[0];
        }
        dt = (double)(clock() - t0) / CLOCKS_PER_SEC;
        if (dt < best) {
            best = dt;
        }
    }
    printf("%.3f %g\n", best / 1e7 * 1e9, sink);
    return 0;
}
"""


def python_us(ctrl, n: int = 100_000) -> float:
    x = np.array([0.3, -0.2, 0.1][:ctrl.form.nm])
    for _ in range(1000):
        ctrl.step(x)
    best = float("inf")
    for _ in range(5):
        ctrl.reset()
        t0 = time.perf_counter()
        for _ in range(n):
            ctrl.step(x)
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


def c_ns(scenario, folder: Path) -> float:
    name = c_identifier(scenario.id)
    export_c(scenario, folder, Ts=0.01)
    bench = folder / "bench.c"
    bench.write_text(C_BENCH.replace("NAME", name).replace("UP", name.upper()))
    exe = folder / "bench"
    subprocess.run(["cc", "-std=c99", "-O2", str(folder / f"{name}.c"), str(bench), "-o", str(exe), "-lm"],
                   check=True)
    return float(subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()[0])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    rows = ["| law | scenario | Python step, compiled map (us/call) | Python step, plain Python (us/call) "
            "| C step, double, -O2 (ns/call) |", "|---|---|---|---|---|"]
    for sid, variant, what in CASES:
        sc = oa.load_scenario(sid).variant(variant)
        fast = python_us(discretize(sc, 0.01))
        plain = python_us(discretize(sc, 0.01, compiled=False), n=20_000)
        if shutil.which("cc"):
            with tempfile.TemporaryDirectory() as tmp:
                ns = f"{c_ns(sc, Path(tmp) / 'c'):.1f}"
        else:
            ns = "no cc"
        rows.append(f"| {what} | {sc.name} | {fast:.2f} | {plain:.1f} | {ns} |")
        print(rows[-1], flush=True)
    text = ("# Sampled-data controller step (benchmarks/digital_step.py)\n\n"
            f"Machine: {machine()}; load averages before: {load()}.\n\n" + "\n".join(rows) + "\n")
    if args.out:
        Path(args.out).write_text(text, encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()

"""The describing function's predictions against the exact hybrid simulation: writes the table
of docs/analysis.md (between its ``<!-- table -->`` markers) and its Nyquist figures.

    python benchmarks/analysis_table.py            # reference engine (the exact hybrid one)

For each fixed loop of the paper's and the further scenarios (a linear variant, adaptation held,
or gains frozen), the cycles are predicted (oscadapt.analysis.limit_cycles) and the loop is
simulated to steady state (150 periods of the slowest stable predicted cycle, at least 100 s)
from the scenario's initial state; the fundamental of the non-linearity's input is measured
(oscadapt.analysis.measure_oscillation). Errors are (predicted - measured) / measured.
"""

from __future__ import annotations

import math
import re
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from oscadapt.analysis import (check_prediction, cycle_study, limit_cycles,  # noqa: E402
                               plot_cycle_study, plot_prediction)
from oscadapt.errors import OscadaptError  # noqa: E402

DOC = ROOT / "docs" / "analysis.md"
FIGURES = ROOT / "docs" / "figures"

#: (scenario, variant, frozen gains, initial values replaced): the fixed loops checked.
CASES = [
    ("relay-stiffness", "main", None, None),
    ("backlash-stiffness", "main", None, None),
    ("vanderpol-regulation", "main", None, None),
    ("deadzone-stiffness", "main", None, None),
    ("input-relay", "linear", None, None),
    ("input-relay", "linear", None, {"r": -2.6, "rdot": 0.0}),
    ("input-deadzone", "linear", None, None),
    ("input-backlash", "linear", None, None),
    ("relay-stiffness", "main", (-1.0, -0.3, 0.0), None),
    ("backlash-stiffness", "main", (-4.0, -0.1, 0.0), None),
    ("saturation", "main", (-2.0, -4.0, 0.0), None),
    ("input-relay", "main", (-2.0, -1.0, 0.0), None),
]
#: The scenarios where the method does not apply, with the reason the analysis gives.
REFUSED = [("hardening-spring", "main"), ("vanderpol-tracking", "main"), ("stick-slip", "main"),
           ("input-quadratic", "main"), ("drift", "main"), ("disturbance", "main"),
           ("unknown-sign", "linear"), ("unknown-sign-third-order", "main")]
#: The parameter study: scenario, key, values, figure.
STUDY = ("relay-stiffness", "plant.stiffness.delta", [0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4],
         "analysis-study-relay-delta.png")
#: The figures: (scenario, variant, frozen gains, file name).
FIGS = [("relay-stiffness", "main", None, "analysis-relay-stiffness.png"),
        ("input-relay", "linear", None, "analysis-input-relay-linear.png")]


def _fmt(x: float, spec: str = ".4g") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def _label(sid, variant, gains, initial) -> str:
    name = sid if variant == "main" else f"{sid}:{variant}"
    if gains is not None:
        name += " frozen (" + ", ".join(f"{g:g}" for g in gains) + ")"
    if initial:
        name += " from " + ", ".join(f"{k} = {v:g}" for k, v in initial.items())
    return name


def _verdict(ch) -> str:
    """Whether prediction and simulation agree on the existence of a (stable) cycle."""
    if ch.agrees:
        return "agree"
    if ch.measured.status == "diverged" and any(not c.stable for c in ch.prediction.cycles):
        return "agree: diverges from outside the unstable cycle"
    if ch.predicted is None:
        return "**cycle missed**"
    return "**cycle predicted, none simulated**"


def table() -> str:
    rows = ["| fixed loop | non-linearity (input) | predicted: A, omega, Loeb | simulated | "
            "A measured | omega measured | distortion | error A | error omega | verdict |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for sid, variant, gains, initial in CASES:
        t0 = time.perf_counter()
        ch = check_prediction(sid, variant, gains, initial=initial)
        lp = ch.prediction.loop
        pred = "; ".join(f"{c.amplitude:.4g}, {c.frequency:.4g}, {'stable' if c.stable else 'unstable'}"
                         for c in ch.prediction.cycles) or "no cycle"
        m = ch.measured
        sim = {"periodic": "cycle", "rest": f"rest ({lp.signal} = {m.mean:.3g})"}.get(m.status, m.status)
        rows.append(f"| {_label(sid, variant, gains, initial)} | {lp.where} {lp.element_text()} "
                    f"({lp.signal}) | {pred} | {sim} | {_fmt(m.amplitude)} | {_fmt(m.frequency)} | "
                    f"{_fmt(100 * m.distortion, '.2f') + ' %' if m.status == 'periodic' else '-'} | "
                    f"{_fmt(ch.amplitude_error, '+.2f')}{' %' if ch.predicted and m.status == 'periodic' else ''} | "
                    f"{_fmt(ch.frequency_error, '+.2f')}{' %' if ch.predicted and m.status == 'periodic' else ''} | "
                    f"{_verdict(ch)} |")
        print(f"{rows[-1]}  [{time.perf_counter() - t0:.1f} s]", file=sys.stderr)
    rows.append("")
    rows.append("Where the method does not apply (`oscadapt analyze` exits 2 with this line):")
    rows.append("")
    for sid, variant in REFUSED:
        try:
            limit_cycles(sid, variant)
            raise SystemExit(f"{sid}:{variant} was expected to be refused")
        except OscadaptError as exc:
            name = sid if variant == "main" else f"{sid}:{variant}"
            rows.append(f"- `{name}`: {str(exc).removeprefix(name + ': ')}")
    return "\n".join(rows)


def study() -> str:
    """The study's table; writes its figure."""
    sid, key, values, name = STUDY
    ds = cycle_study(sid, key, values)
    plot_cycle_study(ds, FIGURES / name)
    rows = [f"| {key} | A predicted | A simulated | error A | omega predicted | omega simulated "
            "| error omega | distortion |", "|---|---|---|---|---|---|---|---|"]
    for i, v in enumerate(values):
        a, am = float(ds.predicted_amplitude[i]), float(ds.simulated_amplitude[i])
        w, wm = float(ds.predicted_frequency[i]), float(ds.simulated_frequency[i])
        rows.append(f"| {v:g} | {a:.4g} | {am:.4g} | {100 * (a / am - 1):+.2f} % | {w:.4g} | "
                    f"{wm:.4g} | {100 * (w / wm - 1):+.2f} % | {100 * float(ds.distortion[i]):.2f} % |")
    return "\n".join(rows)


def _fill(text: str, what: str, body: str) -> str:
    start, end = f"<!-- {what}: written by benchmarks/analysis_table.py -->", f"<!-- end of {what} -->"
    if start not in text or end not in text:
        raise SystemExit(f"{DOC} has no {start} ... {end} markers")
    return re.sub(re.escape(start) + ".*?" + re.escape(end),
                  lambda _: f"{start}\n{body}\n{end}", text, flags=re.S)


def main() -> None:
    t0 = time.perf_counter()
    text = DOC.read_text(encoding="utf-8")
    text = _fill(_fill(text, "table", table()), "study", study())
    DOC.write_text(text, encoding="utf-8")
    for sid, variant, gains, name in FIGS:
        plot_prediction(limit_cycles(sid, variant, gains), FIGURES / name)
    print(f"wrote {DOC} and {len(FIGS) + 1} figures in {time.perf_counter() - t0:.0f} s", file=sys.stderr)


if __name__ == "__main__":
    main()

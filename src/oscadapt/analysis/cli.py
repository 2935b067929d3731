"""The ``oscadapt analyze`` subcommand: the limit cycles a scenario's fixed loop is predicted
to have, printed, with the Nyquist figure (and the prediction as JSON) in the output folder."""

from __future__ import annotations

import json
import math

from ..errors import ParameterError


def parse_gains(text: str) -> tuple[float, ...]:
    """``"-2,-4,0"`` as (-2.0, -4.0, 0.0); else :class:`ParameterError` naming --freeze-gains."""
    try:
        values = tuple(float(part) for part in text.split(","))
    except ValueError:
        values = ()
    if not values or not all(math.isfinite(v) for v in values):
        raise ParameterError("--freeze-gains", text, "finite numbers separated by commas, one per "
                             "gain, e.g. --freeze-gains=-2,-4,0 for K1, K2, phi")
    return values


def parse_amplitude(text: str) -> float:
    """``--amplitude`` as a float (its checks, > 0 and finite, are the describing function's)."""
    try:
        return float(text)
    except ValueError:
        raise ParameterError("--amplitude", text, "a finite number > 0") from None


def add_analyze_parser(sub) -> None:
    """The ``analyze`` subparser."""
    an = sub.add_parser(
        "analyze", help="predict the limit cycles of a scenario's fixed loop (describing function)",
        description="Close the scenario's loop with fixed gains (a linear controller, the gains "
                    "while adaptation is held, or --freeze-gains) through its one non-linearity, "
                    "find where G(jw) meets -1/N(A), classify each cycle by Loeb's criterion, "
                    "print them and write DIR/ID-nyquist.png and DIR/ID-cycles.json.")
    an.add_argument("scenario", metavar="ID|FILE")
    an.add_argument("--variant", default="main", help="analyze a named variant of the scenario")
    an.add_argument("--freeze-gains", default=None, metavar="K1,K2,phi",
                    help="freeze the adaptive gains at these values (write --freeze-gains=-2,-4,0 "
                         "when the first is negative)")
    an.add_argument("--amplitude", default=None, metavar="A",
                    help="also print the describing function N(A) of the loop's non-linearity at "
                         "the amplitude A of its input")
    an.add_argument("--out", default="oscadapt-out", metavar="DIR",
                    help="output folder (default: oscadapt-out)")


def cmd_analyze(args) -> int:
    """Run ``oscadapt analyze``; returns the exit status (0)."""
    from .. import load_scenario
    from ..output import prepare_output_dir, write_text_atomic
    from .limitcycles import limit_cycles, plot_prediction

    gains = None if args.freeze_gains is None else parse_gains(args.freeze_gains)
    amplitude = None if args.amplitude is None else parse_amplitude(args.amplitude)
    pred = limit_cycles(load_scenario(args.scenario), args.variant, gains)
    if amplitude is not None:
        try:
            N = pred.loop.N(amplitude)
        except ParameterError as exc:
            raise ParameterError("--amplitude", args.amplitude, exc.allowed) from None
        if pred.loop.where == "damping":
            print(f"N(A = {amplitude:g}, omega) = j omega ({N.real:.10g}) for the {pred.loop.element_text()} damping")
        else:
            print(f"N(A = {amplitude:g}) = {N.real:.10g} {'+' if N.imag >= 0 else '-'} "
                  f"{abs(N.imag):.10g}j for {pred.loop.element_text()}")
    out = prepare_output_dir(args.out)
    stem = pred.loop.name.replace(":", "--")
    png = plot_prediction(pred, out.file(f"{stem}-nyquist.png"))
    js = write_text_atomic(out.file(f"{stem}-cycles.json"), json.dumps(pred.as_dict(), indent=2) + "\n")
    print(pred.describe())
    print(f"wrote {png} and {js}")
    return 0

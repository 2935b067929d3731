"""The ``oscadapt`` command line: list, show, run and reproduce the paper's experiments, and
write their HTML report.

Exit status: 0 ok; 1 a run diverged or failed (its CSV is kept, and stderr says where it
stopped), a claim of ``reproduce`` is not as expected, or the scheduler of a ``sweep`` was lost
(its finished chunks are kept: the same command resumes); 2 bad usage or bad input, refused
before anything runs, or an output file that cannot be written (one line on stderr, no
traceback); 130 interrupted (Ctrl-C; no partial file is left).
"""

from __future__ import annotations

import argparse
import gc
import signal
import sys
import time
import tomllib
import warnings
from typing import Any, NoReturn, Sequence

from . import ENGINES, __version__, load_scenario, simulate
from .analysis.cli import add_analyze_parser, cmd_analyze
from .scenarios import all_ids
from .errors import CacheWarning, DivergenceWarning, OscadaptError, ScenarioError, SweepWarning, shown

EXIT_OK, EXIT_DIVERGED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
#: The longest message printed for an error.
MAX_MESSAGE = 1000


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, status 2
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def parse_value(text: str) -> Any:
    """A ``--set`` value: a TOML literal (number, boolean, quoted string, array, inline table),
    else the text itself as a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
    except ValueError as exc:  # an integer literal longer than Python converts
        raise ScenarioError(f"--set value {shown(text)}: {exc}") from None


def parse_sets(items: Sequence[str]) -> dict[str, Any]:
    """``["controller.lambda3=10", ...]`` as ``{"controller.lambda3": 10, ...}``."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ScenarioError(f"--set {item!r}: expected KEY=VALUE, e.g. --set controller.lambda3=10")
        out[key.strip()] = parse_value(value.strip())
    return out


def _build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="oscadapt", description="Direct adaptive control of non-linear oscillators "
                "(Hong & Bernstein 2001): simulate the paper's experiments and your own.")
    p.add_argument("--version", action="version", version=f"oscadapt {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    sub.add_parser("list", help="list the packaged scenarios: id, then title",
                   description="List the packaged scenarios (the paper's, then those beyond it), "
                               "one per line: id, a tab, its title.")

    show = sub.add_parser("show", help="print a scenario as TOML",
                          description="Print a scenario file (by id or path) as TOML; copy it to make your own.")
    show.add_argument("scenario", metavar="ID|FILE")

    run = sub.add_parser("run", help="simulate one scenario, write its CSV and PNG",
                         description="Simulate one scenario and write OUT/ID.csv and OUT/ID.png.")
    run.add_argument("scenario", metavar="ID|FILE")
    run.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                     help="override a dotted key, e.g. --set controller.lambda3=10 (repeatable)")
    run.add_argument("--variant", default="main", help="run a named variant of the scenario")
    run.add_argument("--engine", default="reference", help=f"one of {', '.join(ENGINES)}")
    run.add_argument("--out", default="oscadapt-out", metavar="DIR", help="output folder (default: oscadapt-out)")

    rep = sub.add_parser("reproduce", help="run every experiment: figures, CSVs, claims table",
                         description="Simulate every experiment of the paper, write one PNG per figure, "
                                     "the CSV of every run and claims.md / claims.json. Exits 0 exactly "
                                     "when every claim has its expected verdict.")
    rep.add_argument("--out", default="oscadapt-out", metavar="DIR", help="output folder (default: oscadapt-out)")
    rep.add_argument("--engine", default="reference", help=f"one of {', '.join(ENGINES)}")
    rep.add_argument("--all", action="store_true",
                     help="also run the scenarios beyond the paper (robust laws, unknown sign of b, "
                          "noise, disturbances, actuator limits)")
    rep.add_argument("--jobs", type=int, default=None, metavar="N",
                     help="worker processes that run the experiments (default: one per available core)")
    rep.add_argument("--report", action="store_true", help="also write the HTML report DIR/index.html")
    page = sub.add_parser("report", help="write the HTML report of experiments: DIR/index.html",
                          description="Simulate experiments (default: the paper's) and write one "
                                      "self-contained page, DIR/index.html: interactive figures, "
                                      "claims, diagnostics, event logs.")
    page.add_argument("scenarios", nargs="*", metavar="ID|FILE")
    page.add_argument("--out", required=True, metavar="DIR", help="output folder")
    page.add_argument("--all", action="store_true", help="the paper's experiments and those beyond it")
    page.add_argument("--engine", default="reference", help=f"one of {', '.join(ENGINES)}")
    page.add_argument("--jobs", type=int, default=None, metavar="N",
                      help="worker processes that run the experiments (default: one per available core)")
    _add_sweep_parser(sub)
    add_analyze_parser(sub)
    _add_export_c_parser(sub)
    _add_max_ts_parser(sub)
    return p


def _engine(name: str) -> str:
    """``--engine``'s value, checked: one of ENGINES."""
    if name not in ENGINES:
        raise ScenarioError(f"--engine {name!r} is not allowed: expected one of {', '.join(ENGINES)}")
    return name


def _cmd_list(args) -> int:
    for sid in all_ids():
        print(f"{sid}\t{load_scenario(sid).title}")
    return EXIT_OK


def _cmd_show(args) -> int:
    scenario = load_scenario(args.scenario)
    sys.stdout.write(scenario.source)
    return EXIT_OK


def _cmd_run(args) -> int:
    from .output import prepare_output_dir

    scenario = load_scenario(args.scenario).variant(args.variant)
    if args.sets:
        scenario = scenario.with_overrides(parse_sets(args.sets))
    _engine(args.engine)
    out = prepare_output_dir(args.out)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DivergenceWarning)
        traj = simulate(scenario, engine=args.engine)
    seconds = time.perf_counter() - t0
    from .plot import plot_run

    stem = scenario.name.replace(":", "--")  # id and variant names are plain file names
    csv_path = traj.to_csv(out.file(f"{stem}.csv"))
    png_path = plot_run(scenario, traj, out.file(f"{stem}.png"))
    d = traj.diagnostics
    print(f"{scenario.name}: {traj.status} in {seconds:.2f} s ({d.get('steps', 0)} steps, "
          f"{d.get('nfev', 0)} evaluations, {d.get('events', 0)} switches); final "
          + ", ".join(f"{k} = {traj[k][-1]:.6g}" for k in traj.columns[1:4]))
    if "lyapunov" in d:
        from .control.lyapunov import LyapunovReport

        print(LyapunovReport(**{k: v for k, v in d["lyapunov"].items() if k != "holds"}).describe())
    print(f"wrote {csv_path} and {png_path}")
    if d.get("short_excursions"):
        print(f"oscadapt: note: {d['short_excursions']} switching excursion(s) shorter than the mean "
              f"step (the shortest {d['shortest_excursion']:.3g} s, ending at t = "
              f"{d['shortest_excursion_at']:.6g}): the result may depend on solver.rtol; compare a "
              "run with a tighter solver.rtol", file=sys.stderr)
    if traj.stopped:
        print(f"oscadapt: {traj.message}; the trajectory up to there is in {csv_path}", file=sys.stderr)
        return EXIT_DIVERGED
    return EXIT_OK


def _cmd_reproduce(args) -> int:
    from .reproduce import reproduce

    _engine(args.engine)
    t0 = time.perf_counter()
    ids = all_ids() if args.all else None
    def progress(line: str) -> None:
        print(line, file=sys.stderr, flush=True)
        _Interrupt.check()

    rep = reproduce(args.out, engine=args.engine, ids=ids, progress=progress, jobs=args.jobs,
                    report=args.report, command=_command(args))
    bad = [r for r in rep.results if not r.as_expected]
    print(f"{len(rep.results) - len(bad)} of {len(rep.results)} claims have the expected verdict "
          f"({time.perf_counter() - t0:.1f} s); figures, CSVs and claims.md"
          f"{' and index.html' if args.report else ''} in {args.out}")
    for r in bad:
        print(f"NOT as expected: {r.scenario} {r.claim.id}: measured {r.measured:.4g}, "
              f"check {r.claim.measure} {r.claim.op} {r.claim.threshold:g}", file=sys.stderr)
    return EXIT_OK if not bad else EXIT_DIVERGED


def _command(args) -> str:
    """The command line that is running, for the report to show."""
    from .report import command_line

    return command_line(args.argv)


def _cmd_report(args) -> int:
    from .report import report

    _engine(args.engine)
    ids = args.scenarios or (all_ids() if args.all else None)

    def progress(line: str) -> None:
        print(line, file=sys.stderr, flush=True)
        _Interrupt.check()

    path = report(args.out, ids, engine=args.engine, jobs=args.jobs, command=_command(args), progress=progress)
    print(f"wrote {path}")
    return EXIT_OK


# -- sweep: the ``sweep`` subcommand; everything else lives in oscadapt.sweeps ------
class _AxisAction(argparse.Action):
    """Collect ``--grid``, ``--values`` and ``--sample`` in the order given: the dataset's
    dimensions follow it."""

    def __call__(self, parser, namespace, value, option_string=None):
        getattr(namespace, self.dest).append((option_string.lstrip("-"), value))


def _add_sweep_parser(sub) -> None:
    sw = sub.add_parser(
        "sweep", help="run a scenario over a grid or Monte-Carlo samples of its keys",
        description="Run a scenario over grids, value lists and Monte-Carlo samples of its dotted "
                    "keys (or array entries such as plant.A[0][1]) on the fast engine; write "
                    "DIR/sweep.nc (xarray/NetCDF) and DIR/sweep.png. Each finished chunk is kept "
                    "under DIR/chunks/: the same command again resumes.")
    sw.add_argument("scenario", metavar="ID|FILE")
    sw.add_argument("--variant", default="main", help="sweep a named variant of the scenario")
    sw.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="override a dotted key in every run (repeatable)")
    for flag, spec, what in (
            ("--grid", "KEY=START:STOP:NUM[:log]", "a grid axis, linear or logarithmic (repeatable; "
             "one dimension each, in the order given)"),
            ("--values", "KEY=V1,V2,...", "an axis of the values given (repeatable; as --grid)"),
            ("--sample", "KEY=uniform:LO:HI|normal:MEAN:SD|lognormal:MEDIAN:SIGMA",
             "--samples N draws of KEY (repeatable; all share the last dimension, 'sample')")):
        sw.add_argument(flag, dest="axes", action=_AxisAction, default=[], metavar=spec, help=what)
    sw.add_argument("--samples", type=int, default=None, metavar="N", help="Monte-Carlo draws")
    sw.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the draws (default 0)")
    sw.add_argument("--workers", type=int, default=None, metavar="N",
                    help="run on a Dask LocalCluster of N processes on 127.0.0.1")
    sw.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="run on the Dask scheduler at ADDRESS (e.g. tcp://127.0.0.1:8786)")
    sw.add_argument("--chunk", type=int, default=None, metavar="N",
                    help="runs per task (default: about 64 chunks of 500-5000 runs)")
    sw.add_argument("--max-runs", type=int, default=None, metavar="N",
                    help="budget of runs per sweep (default 10000000)")
    sw.add_argument("--max-memory-mb", type=int, default=None, metavar="MIB",
                    help="budget of the dataset's memory (default 4096)")
    sw.add_argument("--out", required=True, metavar="DIR", help="output folder (resumable)")
    sw.add_argument("--report", action="store_true", help="also write the HTML report DIR/index.html")


def _cmd_sweep(args) -> int:
    from .sweeps import MAX_MEMORY_MB, MAX_RUNS, Plan, parse_axis, run_plan
    from .sweeps.execute import ClusterLost

    scenario = load_scenario(args.scenario).variant(args.variant)
    sets = parse_sets(args.sets)
    if sets:
        scenario = scenario.with_overrides(sets)
    axes = [parse_axis(kind, text) for kind, text in args.axes]
    for axis in axes:
        if axis.key in sets:
            raise ScenarioError(f"{axis.key} is given both as --set and as {axis.argument}")
    plan = Plan(scenario, axes, n=args.samples, seed=args.seed,
                max_runs=MAX_RUNS if args.max_runs is None else args.max_runs,
                max_memory_mb=MAX_MEMORY_MB if args.max_memory_mb is None else args.max_memory_mb)
    if args.report:
        from .report import check_page

        check_page(args.out)  # a page oscadapt did not write is refused before anything runs
    with warnings.catch_warnings():
        warnings.simplefilter("always", SweepWarning)  # a recovered fault: one line each
        try:
            ds, done = run_plan(plan, workers=args.workers, scheduler=args.scheduler,
                                chunk=args.chunk, out=args.out, progress=True)
        except ClusterLost as exc:  # not bad input: the same command again resumes
            _error(str(exc))
            return EXIT_DIVERGED
    files = list(done.files)
    if args.report:
        from .output import prepare_output_dir
        from .report import SweepSection, write_report

        files.append(write_report(prepare_output_dir(args.out), [], [SweepSection.of(ds)], _command(args)))
    print(f"sweep {scenario.name}: {done.runs} runs ({done.resumed} resumed) in {done.seconds:.1f} s: "
          f"{int(ds.converged.sum())} converged, {int(ds.diverged.sum())} diverged; wrote "
          + " and ".join(str(p) for p in files), file=sys.stderr)
    return EXIT_OK
# -- end of sweep ------------------------------------------------------------------------------


# -- export-c: the C code of a scenario's sampled-data controller -------------------------------
def _add_export_c_parser(sub) -> None:
    ex = sub.add_parser(
        "export-c", help="write C99 code of a scenario's sampled-data controller",
        description="Write DIR/NAME.h, DIR/NAME.c (the discrete controller: one state struct, "
                    "init, reset, step; no malloc, nothing beyond <math.h>) and DIR/main.c (reads "
                    "measurements from stdin, writes u). Build: cc -std=c99 DIR/*.c -lm")
    ex.add_argument("scenario", metavar="ID|FILE")
    ex.add_argument("--variant", default="main", help="export a named variant of the scenario")
    ex.add_argument("--out", required=True, metavar="DIR", help="output folder")
    ex.add_argument("--real", default="double", help="the C type of numbers: double or float")
    ex.add_argument("--ts", default=None, metavar="TS",
                    help="the sampling period (default: the scenario's controller.sample_period, "
                         "else its output_dt)")
    ex.add_argument("--method", default=None,
                    help="exact, euler or tustin (default: the scenario's sample_method, else exact)")


def _cmd_export_c(args) -> int:
    from .digital.c_export import export_c

    ts = None if args.ts is None else parse_value(args.ts)
    paths = export_c(load_scenario(args.scenario).variant(args.variant), args.out, real=args.real,
                     Ts=ts, method=args.method)
    print("wrote " + ", ".join(str(p) for p in paths))
    return EXIT_OK
# -- end of export-c ---------------------------------------------------------------------------


def _add_max_ts_parser(sub) -> None:
    mt = sub.add_parser(
        "max-ts", help="the largest sampling period at which a scenario's claims still hold",
        description="Simulate the scenario's loop sampled (controller.sample_period = Ts), doubling "
                    "Ts until a claim of the run loses its expected verdict, then bisecting: print "
                    "the largest Ts that keeps them and the claim that fails beyond it "
                    "(docs/sampled.md).")
    mt.add_argument("scenario", metavar="ID|FILE")
    mt.add_argument("--variant", default="main", help="the run whose claims are kept (default main)")
    mt.add_argument("--method", default="exact", help="exact, euler or tustin (default exact)")
    mt.add_argument("--engine", default="fast", help="reference or fast (default fast)")


def _cmd_max_ts(args) -> int:
    from .digital.limits import sampling_limit

    engine = _engine(args.engine)
    print(sampling_limit(load_scenario(args.scenario), args.variant, args.method, engine).summary())
    return EXIT_OK


COMMANDS = {"list": _cmd_list, "show": _cmd_show, "run": _cmd_run, "reproduce": _cmd_reproduce,
            "report": _cmd_report, "sweep": _cmd_sweep, "analyze": cmd_analyze, "export-c": _cmd_export_c,
            "max-ts": _cmd_max_ts}


class _Interrupt:
    """Ctrl-C, remembered: Python prints and ignores a KeyboardInterrupt raised inside a
    ``__del__`` or weakref callback (the garbage collector runs them at any moment), so the
    handler also sets a flag that the long commands check between runs and main checks last."""

    seen = False

    @classmethod
    def handler(cls, signum, frame):
        cls.seen = True
        raise KeyboardInterrupt

    @classmethod
    def check(cls) -> None:
        """Raise KeyboardInterrupt if Ctrl-C was pressed (even if its exception was swallowed)."""
        if cls.seen:
            raise KeyboardInterrupt

    @classmethod
    def unraisable(cls, info) -> None:
        """``sys.unraisablehook``: the KeyboardInterrupt swallowed in a ``__del__`` or weakref
        callback is remembered (``seen``), so Python's traceback of it is not printed; any
        other unraisable exception is reported as Python would."""
        if issubclass(info.exc_type, KeyboardInterrupt) and cls.seen:
            return
        sys.__unraisablehook__(info)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``oscadapt`` console script; returns the exit status."""
    args = _build_parser().parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    _Interrupt.seen = False
    try:
        previous = signal.signal(signal.SIGINT, _Interrupt.handler)
    except ValueError:  # not the main thread: keep Python's handler
        previous = None
    hook, sys.unraisablehook = sys.unraisablehook, _Interrupt.unraisable
    show, warnings.showwarning = warnings.showwarning, _show_warning
    try:
        status = COMMANDS[args.command](args)
        _Interrupt.check()
        return status
    except OscadaptError as exc:
        _error(str(exc))
        return EXIT_USAGE
    except OSError as exc:
        _error(f"{exc.strerror or exc}: {exc.filename or ''}".rstrip(": "))
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("oscadapt: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        sys.unraisablehook = hook
        warnings.showwarning = show
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


def run() -> NoReturn:
    """The ``oscadapt`` console script and ``python -m oscadapt``: :func:`main`, then exit
    with its status.

    Before exiting, every object is moved out of the cyclic garbage collector's reach
    (:func:`gc.freeze`): Python's last collections at shutdown would otherwise walk all the
    objects numpy, scipy, numba and matplotlib made at import, about 0.4 s of a 10 s
    ``reproduce`` on a 2-core machine, to free memory the process is about to give back.
    Files are closed by then and the standard streams are still flushed at exit. (Not in
    :func:`main`, which tests and other programs call in their own processes.)"""
    status = main()
    gc.freeze()
    sys.exit(status)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """``warnings.showwarning``: a :class:`CacheWarning` or :class:`SweepWarning` (a fault
    recovered from: the command goes on) as one line of stderr; any other warning as Python
    shows it."""
    if issubclass(category, (CacheWarning, SweepWarning)):
        _error(str(message), "warning")
    else:
        out = sys.stderr if file is None else file
        out.write(warnings.formatwarning(message, category, filename, lineno, line))


def _error(message: str, kind: str = "error") -> None:
    """Print an error (or warning) on one line of stderr, cut at :data:`MAX_MESSAGE` characters."""
    line = message.replace("\r", " ").replace("\n", " ")
    if len(line) > MAX_MESSAGE:
        line = line[:MAX_MESSAGE - 3] + "..."
    print(f"oscadapt: {kind}: {line}", file=sys.stderr)


if __name__ == "__main__":
    run()

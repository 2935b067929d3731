"""The README's own commands, timed in fresh processes; writes ``benchmarks/README_TIMINGS.md``.

    python benchmarks/readme_timings.py                          # this checkout
    python benchmarks/readme_timings.py --baseline /path/to/other/checkout [--rounds 2]
    python benchmarks/readme_timings.py --update-readme          # also rewrite the README's numbers
    python benchmarks/readme_timings.py --suite                  # also time the whole test suite

Every command runs in a new process (``python -m oscadapt ...``, what the ``oscadapt`` script runs)
with ``PYTHONPATH`` set to the ``src`` folder of the tree measured, so one call can compare two
checkouts: with ``--baseline`` the two trees take turns (baseline first in odd rounds, this
checkout first in even ones), so a change of the machine's load hits both. Per tree and round:

1. ``oscadapt reproduce --engine fast --out TMP`` with empty caches (fresh ``NUMBA_CACHE_DIR``
   and ``OSCADAPT_CACHE_DIR``): the first run after installing, compiling the integrator and
   every paper loop;
2. the same command again with those caches filled (warm);
3. a new loop structure (hardening-spring with a ``tanh`` stiffness no paper scenario uses, its
   t = 20 event dropped) in a new process with those caches: its first ``simulate`` (generating
   and compiling the loop's functions) and its second (the run alone);
4. ``oscadapt reproduce --out TMP`` on the reference engine, with the per-scenario times the
   command prints;
5. with ``--suite``: ``python -m pytest -m "slow or not slow" -q -p no:cacheprovider`` in the tree.

Wall time is the parent's clock around the child; CPU time is the child's user + system time
(``RUSAGE_CHILDREN``), which depends less on the other users of a shared machine. The load
average is read before and after each command. Numbers in the README that are about time come
from this file's output; ``--update-readme`` rewrites the spans of README.md marked
``<!--rt:KEY-->...<!--/rt-->`` with this run's values for this checkout (keys: :data:`README_KEYS`).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import resource
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from conditions import machine  # benchmarks/conditions.py

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "README_TIMINGS.md"
#: The raw measurements of the last run (``--from-json`` writes the files again from them).
RAW = Path(tempfile.gettempdir()) / "oscadapt-readme-timings.json"
README = ROOT / "README.md"

#: The new loop structure of step 3 (the same as benchmarks/run.py's).
NEW_STRUCTURE = {"events": None, "plant.stiffness": {"kind": "tanh", "k": 1.0, "w": 0.5}}
PROGRESS = re.compile(r"^\[\s*\d+/\d+\]\s+(\S+)\s+(\d+) run\(s\) in\s+([0-9.]+) s")
SUITE_COMMAND = ["-m", "pytest", "-m", "slow or not slow", "-q", "-p", "no:cacheprovider"]


# -- child processes ---------------------------------------------------------------------------
def child_new_structure() -> None:
    """Run in a child (``--child new-structure``): the first and second run of a loop structure
    never compiled before, after one cached paper run has loaded the integrator."""
    t0 = time.perf_counter()
    import oscadapt as oa
    import oscadapt.sim.fast  # noqa: F401  (loads the integrator from the cache)

    imports = time.perf_counter() - t0
    oa.simulate(oa.load_scenario("hardening-spring"), engine="fast")
    sc = oa.load_scenario("hardening-spring").with_overrides(NEW_STRUCTURE)
    t0 = time.perf_counter()
    traj = oa.simulate(sc, engine="fast")
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    oa.simulate(sc, engine="fast")
    second = time.perf_counter() - t0
    print(json.dumps({"imports_s": imports, "first_s": first, "second_s": second,
                      "status": traj.status, "file": oa.__file__}))


# -- the parent ----------------------------------------------------------------------------------
@dataclass
class Timed:
    """One command in a child process."""

    wall: float
    cpu: float
    load_before: tuple[float, ...]
    load_after: tuple[float, ...]
    returncode: int
    stdout: str
    stderr: str

    def last_line(self) -> str:
        lines = (self.stdout or self.stderr).strip().splitlines()
        return lines[-1] if lines else ""


@dataclass
class Tree:
    """A source tree to measure: its ``src`` goes first on ``PYTHONPATH``."""

    label: str
    root: Path
    rounds: list[dict] = field(default_factory=list)

    @property
    def src(self) -> Path:
        return self.root / "src"

    def head(self) -> str:
        out = subprocess.run(["git", "-C", str(self.root), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True).stdout.strip()
        return f"commit {out}" if out else "not a git checkout"

    def describe(self) -> str:
        def git(*args: str) -> str:
            out = subprocess.run(["git", "-C", str(self.root), *args], capture_output=True, text=True)
            return out.stdout.strip()

        head = self.head()
        dirty = git("status", "--porcelain", "--", "src")
        subject = git("log", "-1", "--format=%s")
        subject = subject if len(subject) <= 90 else subject[:87].rsplit(" ", 1)[0] + " ..."
        state = "src/ clean" if not dirty else f"{len(dirty.splitlines())} uncommitted change(s) under src/"
        return f"`{self.root}` at {head} ({state}): {subject}"


def run(tree: Tree, args: list[str], env: dict | None = None, cwd: Path | None = None,
        timeout: float = 3600) -> Timed:
    """``python ARGS`` in a new process with ``tree``'s src first on the path."""
    full_env = {**os.environ, **(env or {}), "PYTHONPATH": str(tree.src)}
    before_load = os.getloadavg()
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, *args], capture_output=True, text=True, env=full_env,
                          cwd=str(cwd or tree.root), timeout=timeout)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return Timed(wall, cpu, before_load, os.getloadavg(), proc.returncode, proc.stdout, proc.stderr)


def reproduce(tree: Tree, tmp: Path, name: str, engine: str, env: dict) -> dict:
    """``oscadapt reproduce [--engine fast] --out TMP/NAME``: times, per-scenario times, verdict."""
    args = ["-m", "oscadapt", "reproduce", "--out", str(tmp / name)]
    if engine != "reference":
        args[3:3] = ["--engine", engine]
    r = run(tree, args, env)
    per = {m.group(1): (float(m.group(3)), int(m.group(2)))
           for m in map(PROGRESS.match, r.stderr.splitlines()) if m}
    return {"wall": r.wall, "cpu": r.cpu, "load": (r.load_before, r.load_after), "rc": r.returncode,
            "per": per, "claims": r.stdout.strip().splitlines()[-1] if r.stdout.strip() else r.last_line()}


def measure_tree(tree: Tree, suite: bool) -> dict:
    """Steps 1-5 of the module docstring for one tree, with caches of its own."""
    with tempfile.TemporaryDirectory(prefix="readme-timings-") as tmp_name:
        tmp = Path(tmp_name)
        env = {"NUMBA_CACHE_DIR": str(tmp / "numba-cache"), "OSCADAPT_CACHE_DIR": str(tmp / "oscadapt-cache")}
        where = run(tree, ["-c", "import oscadapt; print(oscadapt.__file__)"], env).stdout.strip()
        if not where.startswith(str(tree.src)):
            raise SystemExit(f"{tree.label}: oscadapt imports from {where!r}, not from {tree.src}")
        out: dict = {"cold": reproduce(tree, tmp, "cold", "fast", env)}
        out["warm"] = reproduce(tree, tmp, "warm", "fast", env)
        r = run(tree, [__file__, "--child", "new-structure"], env)
        out["new"] = {"wall": r.wall, "cpu": r.cpu, "load": (r.load_before, r.load_after), "rc": r.returncode,
                      **(json.loads(r.stdout.strip().splitlines()[-1]) if r.returncode == 0
                         else {"error": r.last_line()})}
        out["reference"] = reproduce(tree, tmp, "reference", "reference", env)
        if suite:
            r = run(tree, SUITE_COMMAND, {}, timeout=7200)
            out["suite"] = {"wall": r.wall, "cpu": r.cpu, "load": (r.load_before, r.load_after),
                            "rc": r.returncode, "summary": r.last_line(), "head": tree.head()}
    return out


# -- the report ----------------------------------------------------------------------------------
def fmt_s(s: float) -> str:
    """Seconds, 3 significant digits (whole seconds from 100 s), in ms below 1 s: '1234 s',
    '128 s', '6.62 s', '21.3 ms'."""
    if s != s:
        return "n/a"
    return f"{s * 1e3:.3g} ms" if s < 1 else (f"{s:.3g} s" if s < 100 else f"{s:.0f} s")


def fmt_load(load: tuple[float, ...]) -> str:
    return ", ".join(f"{x:.2f}" for x in load)


def med(tree: Tree, *path: str) -> float:
    """The median over rounds of ``round[path[0]][path[1]]...``."""
    values = []
    for rnd in tree.rounds:
        v = rnd
        for p in path:
            v = v[p]
        values.append(float(v))
    return statistics.median(values)


def readme_values(tree: Tree, meta: dict) -> dict[str, str]:
    """The numbers the README quotes, as this file writes them (medians over the rounds; the
    test suite's from an earlier run when this one did not time it)."""
    ref, warm = med(tree, "reference", "wall"), med(tree, "warm", "wall")
    return {
        "reproduce": fmt_s(ref),
        "reproduce_cpu": fmt_s(med(tree, "reference", "cpu")),
        "reproduce_fast": fmt_s(warm),
        "reproduce_fast_cold": fmt_s(med(tree, "cold", "wall")),
        "reproduce_fast_cold_cpu": fmt_s(med(tree, "cold", "cpu")),
        "fast_ratio": f"{ref / warm:.3g}x",
        "new_structure": fmt_s(med(tree, "new", "first_s")),
        "new_structure_run": fmt_s(med(tree, "new", "second_s")),
        "load": fmt_load(tree.rounds[0]["reference"]["load"][0][:1]),
        **({"suite": suite_minutes(med(tree, "suite", "wall")), "suite_cpu": suite_minutes(med(tree, "suite", "cpu"))}
           if "suite" in tree.rounds[0] else previous_suite_values(meta.get("suite_previous"))),
    }


def suite_minutes(seconds: float) -> str:
    return f"{seconds / 60:.0f} minutes"


def previous_suite_values(line: str | None) -> dict[str, str]:
    """``suite`` and ``suite_cpu`` from an earlier run's line (see :func:`write_results`)."""
    m = re.match(r"(\d+ minutes)\*\* \(.*?wall, .*?CPU = (\d+ minutes)", line or "")
    return {"suite": m.group(1), "suite_cpu": m.group(2)} if m else {}


#: How the results file starts its line on the test suite (read back by the next run).
SUITE_LINE = "Test suite: **"
SUITE_CARRIED = "Test suite, carried over from an earlier run of this script (not timed in this run): **"


def previous_suite(path: Path) -> str | None:
    """The test suite's line of an earlier results file, after its opening words, or None."""
    if not path.is_file():
        return None
    for line in path.read_text(encoding="utf-8").splitlines():
        for start in (SUITE_LINE, SUITE_CARRIED):
            if line.startswith(start):
                return line[len(start):]
    return None


#: What each README key is: where in this file its number is.
README_KEYS = {
    "reproduce": "`oscadapt reproduce --out TMP` (reference engine), wall",
    "reproduce_cpu": "the same, CPU time (user + system)",
    "reproduce_fast": "`oscadapt reproduce --engine fast --out TMP`, caches filled, wall",
    "reproduce_fast_cold": "`oscadapt reproduce --engine fast --out TMP`, empty caches, wall",
    "reproduce_fast_cold_cpu": "the same, CPU time (user + system)",
    "fast_ratio": "reference-engine reproduce / warm fast reproduce, wall, same run",
    "new_structure": "a new loop structure: first `simulate` (code generation and compilation)",
    "new_structure_run": "the same loop's second `simulate` (the run alone)",
    "load": "1-minute load average before the reference-engine reproduce",
    "suite": "the whole test suite (`--suite`), wall, in minutes",
    "suite_cpu": "the same, CPU time (user + system), in minutes",
}


def versions() -> str:
    import importlib.metadata as md

    found = [f"python {platform.python_version()}"]
    for name in ("numpy", "scipy", "numba", "matplotlib"):
        try:
            found.append(f"{name} {md.version(name)}")
        except md.PackageNotFoundError:
            found.append(f"{name} not installed")
    return ", ".join(found)


def threads() -> str:
    env = {k: os.environ[k] for k in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                      "MKL_NUM_THREADS") if k in os.environ}
    told = ", ".join(f"{k}={v}" for k, v in env.items()) or "none of NUMBA/OMP/OPENBLAS/MKL_NUM_THREADS set"
    return (f"{told}: numba's default is one thread per core ({os.cpu_count()}); `reproduce` runs "
            "one simulation at a time, so its integration runs on one thread")


def write_results(trees: list[Tree], meta: dict) -> str:
    main = trees[-1]
    lines = ["# Timings of the README's commands", "",
             f"Generated by `python benchmarks/readme_timings.py{meta['argv']}` on {meta['date']} "
             f"in {meta['elapsed']:.0f} s. Every command ran in a new process (`python -m oscadapt ...`, what "
             "the `oscadapt` script runs) with `PYTHONPATH` set to the measured tree's `src`.", "",
             f"- Machine: {meta['machine']}",
             f"- Versions: {meta['versions']}",
             f"- Threads: {meta['threads']}",
             f"- Load average (1, 5, 15 min): {meta['load_start']} at the start, {meta['load_end']} at the end; "
             "each command's load before and after is in its row.",
             *[f"- {t.label}: {meta['described'][t.label]}" for t in trees], ""]
    if meta.get("note"):
        lines += [meta["note"], ""]
    if len(trees) == 2:
        lines += [f"The two trees took turns ({len(main.rounds)} round(s); a ratio is this checkout's "
                  "time / the baseline's, medians over the rounds).", ""]
    head = "| command | tree | wall (median) | CPU (median) | per round: wall (load before -> after) |"
    lines += ["## The commands", "", head, "|---|---|---|---|---|"]
    steps = [("cold", "`oscadapt reproduce --engine fast --out TMP`, empty caches (first use)"),
             ("warm", "`oscadapt reproduce --engine fast --out TMP`, caches filled"),
             ("reference", "`oscadapt reproduce --out TMP` (reference engine)"),
             ("new", "a new process: a new loop structure's first `simulate` + imports, wall of the process"),
             ("suite", "the whole test suite: `python -m pytest -m \"slow or not slow\" -q -p no:cacheprovider`")]
    for key, title in steps:
        for t in trees:
            if key not in t.rounds[0]:
                continue
            per = "; ".join(f"{fmt_s(r[key]['wall'])} ({fmt_load(r[key]['load'][0][:1])} -> "
                            f"{fmt_load(r[key]['load'][1][:1])})" for r in t.rounds)
            lines.append(f"| {title} | {t.label} | {fmt_s(med(t, key, 'wall'))} | {fmt_s(med(t, key, 'cpu'))} | {per} |")
    if "suite" in main.rounds[0]:
        suite = main.rounds[-1]["suite"]
        lines += ["", f"{SUITE_LINE}{suite_minutes(med(main, 'suite', 'wall'))}** ({fmt_s(suite['wall'])} wall, "
                  f"{fmt_s(suite['cpu'])} CPU = {suite_minutes(med(main, 'suite', 'cpu'))}; this checkout only, with its own caches, at {suite['head']} on "
                  f"{meta['date']}, load {fmt_load(suite['load'][0][:1])} -> {fmt_load(suite['load'][1][:1])}): "
                  f"{suite['summary']} (exit {suite['rc']})."]
    elif meta.get("suite_previous"):
        lines += ["", SUITE_CARRIED + meta["suite_previous"]]
    else:
        lines += ["", "The test suite was not timed (`--suite` times it; it takes many minutes)."]
    if len(trees) == 2:
        base = trees[0]
        lines += ["", "| command | this checkout / baseline, wall | CPU |", "|---|---|---|"]
        for key, title in steps:
            if key in main.rounds[0] and key in base.rounds[0]:
                lines.append(f"| {title} | {med(main, key, 'wall') / med(base, key, 'wall'):.3g}x | "
                             f"{med(main, key, 'cpu') / med(base, key, 'cpu'):.3g}x |")
    lines += ["", "Verdicts: " + "; ".join(f"{t.label} {k}: {t.rounds[-1][k]['claims']} (exit {t.rounds[-1][k]['rc']})"
                                           for t in trees for k in ("cold", "warm", "reference")), ""]

    lines += ["## Per scenario (the times `oscadapt reproduce` prints; medians over the rounds)", ""]
    cols = [(t, k) for t in trees for k in ("reference", "warm", "cold")]
    lines += ["| scenario | runs | " + " | ".join(f"{t.label}: {k}" for t, k in cols) + " |",
              "|---|---|" + "---|" * len(cols)]
    for sid, (_, n_runs) in main.rounds[0]["reference"]["per"].items():
        cells = []
        for t, k in cols:
            vals = [r[k]["per"].get(sid, (float("nan"), 0))[0] for r in t.rounds]
            cells.append(fmt_s(statistics.median(vals)))
        lines.append(f"| {sid} | {n_runs} | " + " | ".join(cells) + " |")
    lines += ["", "(reference: the reference engine; warm / cold: `--engine fast` with caches filled / empty.)", ""]

    lines += ["## A new loop structure", ""]
    for t in trees:
        n = t.rounds[-1]["new"]
        if "error" in n:
            lines.append(f"- {t.label}: failed: {n['error']}")
            continue
        lines.append(f"- {t.label}: first `simulate` **{fmt_s(med(t, 'new', 'first_s'))}** (generating and "
                     f"compiling the loop's functions, then the run), second {fmt_s(med(t, 'new', 'second_s'))}; "
                     f"imports {fmt_s(med(t, 'new', 'imports_s'))}; status {n['status']}.")
    lines += ["", "## The numbers the README quotes (this checkout)", "",
              "| README key | value | what |", "|---|---|---|"]
    values = readme_values(main, meta)
    lines += [f"| `{k}` | {values[k]} | {README_KEYS[k]} |" for k in README_KEYS if k in values]
    lines.append("")
    return "\n".join(lines)


MARKER = re.compile(r"<!--rt:(\w+)-->(.*?)<!--/rt-->")


def update_readme(values: dict[str, str], path: Path = README) -> int:
    """Rewrite every ``<!--rt:KEY-->...<!--/rt-->`` span of the README with ``values`` (a key
    this run did not measure, such as ``suite`` without ``--suite``, keeps its text)."""
    text = path.read_text(encoding="utf-8")
    unknown = sorted({m.group(1) for m in MARKER.finditer(text)} - set(README_KEYS))
    if unknown:
        raise SystemExit(f"README.md: unknown timing key(s) {', '.join(unknown)}: expected {', '.join(README_KEYS)}")
    kept = sorted({m.group(1) for m in MARKER.finditer(text)} - set(values))
    if kept:
        print(f"README.md: not measured in this run, left as they are: {', '.join(kept)}")
    new, n = MARKER.subn(lambda m: f"<!--rt:{m.group(1)}-->{values.get(m.group(1), m.group(2))}<!--/rt-->",
                         text)
    if new != text:
        path.write_text(new, encoding="utf-8")
    return n


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--baseline", type=Path, help="another checkout to time the same commands on, turn about")
    p.add_argument("--rounds", type=int, default=1, help="rounds per tree (default 1)")
    p.add_argument("--suite", action="store_true",
                   help="also time the whole test suite in this checkout (many minutes)")
    p.add_argument("--update-readme", action="store_true", help="rewrite the README's marked timings")
    p.add_argument("--note", default="", help="a sentence for the file, e.g. on the machine's load")
    p.add_argument("--out", type=Path, default=RESULTS, help=f"the results file (default {RESULTS.name})")
    p.add_argument("--from-json", type=Path, metavar="RAW",
                   help=f"write the results file (and with --update-readme the README) from the raw "
                        f"measurements a run saved ({RAW.name} in the temporary folder), measuring nothing")
    args = p.parse_args(argv)
    if args.rounds < 1:
        p.error(f"--rounds {args.rounds}: expected at least 1")
    if args.from_json:
        raw = json.loads(args.from_json.read_text(encoding="utf-8"))
        trees = [Tree(label, Path(root), rounds) for label, root, rounds in raw["trees"]]
        raw["meta"].setdefault("suite_previous", previous_suite(args.out))
        finish(trees, raw["meta"], args)
        return
    trees = [Tree("this checkout", ROOT)]
    if args.baseline:
        base = args.baseline.resolve()
        if not (base / "src" / "oscadapt").is_dir():
            p.error(f"--baseline {args.baseline}: no src/oscadapt there")
        trees.insert(0, Tree("baseline", base))
    t_start = time.perf_counter()
    meta = {"date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "load_start": fmt_load(os.getloadavg()), "machine": machine(), "versions": versions(),
            "threads": threads(), "note": args.note, "suite_previous": previous_suite(args.out),
            "described": {t.label: t.describe() for t in trees},
            "argv": "".join(" " + shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))}
    for k in range(args.rounds):
        for tree in (trees if k % 2 == 0 else trees[::-1]):
            print(f"round {k + 1}: {tree.label} ... (load {fmt_load(os.getloadavg())})", flush=True)
            tree.rounds.append(measure_tree(tree, args.suite and tree is trees[-1]))
            print("  " + ", ".join(f"{key} {fmt_s(v['wall'])}" for key, v in tree.rounds[-1].items()), flush=True)
    meta["elapsed"] = time.perf_counter() - t_start
    meta["load_end"] = fmt_load(os.getloadavg())
    RAW.write_text(json.dumps({"meta": meta, "trees": [[t.label, str(t.root), t.rounds] for t in trees]}))
    finish(trees, meta, args)


def finish(trees: list[Tree], meta: dict, args: argparse.Namespace) -> None:
    """Write the results file and, with ``--update-readme``, the README's marked numbers."""
    text = write_results(trees, meta)
    args.out.write_text(text, encoding="utf-8")
    print(text)
    if args.update_readme:
        print(f"README.md: {update_readme(readme_values(trees[-1], meta))} timing span(s) rewritten")


if __name__ == "__main__":
    if sys.argv[1:3] == ["--child", "new-structure"]:
        child_new_structure()
    else:
        main()

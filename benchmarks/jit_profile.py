"""Where the compiled engine's time goes: one scenario's fast runs under Linux ``perf``, with the
integrator's and the loop's machine code named.

numba's machine code lives in anonymous memory, so ``perf report`` shows its samples as bare
addresses. This script runs a scenario ``--runs`` times on the fast engine (after a warm-up run
that loads or compiles its code), then writes ``/tmp/perf-PID.map``, perf's map of code it
cannot name: each function of the integrator and of the loop's module, at its address in this
process (numba's ``get_pointer_to_function``) with its size and name from the object code that
numba cached (the ELF symbol table of the ``.nbc`` file, read with pyelftools, a ``bench``
dependency). perf reads the map when it reports:

    perf record -e cpu-clock -F 20000 -o /tmp/perf.data \\
        python benchmarks/jit_profile.py input-relay --runs 150
    perf report -i /tmp/perf.data --sort sym

(``cpu-clock`` is a software event: it works where a virtual machine has no hardware counters.)
The runs use (and, where it is empty, fill) the numba cache of the environment
(``NUMBA_CACHE_DIR`` where set).
"""

from __future__ import annotations

import argparse
import io
import os
import sys
import warnings
from pathlib import Path

from elftools.elf.elffile import ELFFile

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

import numba  # noqa: E402
import oscadapt as oa  # noqa: E402
from oscadapt.sim.fast import codegen, integrator  # noqa: E402
from oscadapt.sim.fast.encode import encode_schedule  # noqa: E402


def readable(symbol: str) -> str:
    """``module.function`` from numba's mangled name (``_ZN8oscadapt3sim...``)."""
    if not symbol.startswith("_ZN"):
        return symbol
    parts, i = [], 3
    while i < len(symbol) and symbol[i].isdigit():
        j = i
        while symbol[j].isdigit():
            j += 1
        n = int(symbol[i:j])
        parts.append(symbol[j:j + n])
        i = j + n
    return ".".join(parts[-2:])


def functions(dispatcher) -> list[tuple[int, int, str]]:
    """(address, size, name) of every function in the machine code of ``dispatcher``'s compiled
    signatures, as loaded from numba's cache."""
    rows = []
    for cres in dispatcher.overloads.values():
        library = cres.library
        index = dispatcher._cache._cache_file._index_path
        for data_file in Path(index).parent.glob(Path(index).stem + "*.nbc"):
            blob = data_file.read_bytes()
            elf = ELFFile(io.BytesIO(blob[blob.find(b"\x7fELF"):]))
            for sym in elf.get_section_by_name(".symtab").iter_symbols():
                if sym["st_info"]["type"] != "STT_FUNC" or sym["st_size"] == 0:
                    continue
                try:
                    address = library.get_pointer_to_function(sym.name)
                except Exception:  # noqa: BLE001 -- a symbol this library does not define
                    continue
                if address:
                    rows.append((address, sym["st_size"], readable(sym.name)))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario", help="a scenario id or TOML file")
    parser.add_argument("--runs", type=int, default=100, help="timed runs after the warm-up")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    numba.set_num_threads(1)
    scenario = oa.load_scenario(args.scenario)
    oa.simulate(scenario, engine="fast")
    for _ in range(args.runs):
        oa.simulate(scenario, engine="fast")
    rows = functions(integrator.run_serial)  # the driver _run is linked into it
    loop = codegen.module(encode_schedule(scenario.schedule()).code)
    for name in codegen.DECORATORS:
        rows += functions(getattr(loop, name))
    with open(f"/tmp/perf-{os.getpid()}.map", "w", encoding="ascii") as f:
        for address, size, name in sorted(set(rows)):
            f.write(f"{address:x} {size:x} {name}\n")
    print(f"{args.runs} runs of {scenario.name}; {len(set(rows))} functions in /tmp/perf-{os.getpid()}.map")


if __name__ == "__main__":
    main()

"""A sweep's folder: its definition, one file per finished chunk, the dataset.

    DIR/sweep.json                 the sweep's definition (written before any run)
    DIR/chunks/runs-A-B.npz        the variables of runs A .. B-1, each written whole
    DIR/sweep.nc, DIR/sweep.png    the dataset and its figure, written when every run is done

Every file is written to a temporary name and renamed, so a process killed at any moment leaves
only whole files (and temporary ones, removed on the next start). Chunks are named by the runs
they hold, not by their number, so a rerun with another chunk size fills the gaps without
overlap; the runs and hence the dataset do not depend on how they were chunked.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import xarray as xr

from ..errors import OscadaptError
from ..output import atomic_file, prepare_output_dir, write_text_atomic
from .dataset import VARIABLES, empty_results

DEFINITION = "sweep.json"
DATASET = "sweep.nc"
FIGURE = "sweep.png"
CHUNKS = "chunks"
_CHUNK = re.compile(r"^runs-(\d{12})-(\d{12})\.npz$")


def _flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: value}


def differences(here: Mapping[str, Any], there: Mapping[str, Any]) -> list[str]:
    """What differs between two sweep definitions, as short phrases naming the argument."""
    out = []
    if here["scenario"] != there["scenario"]:
        out.append(f"the scenario ({here['scenario']} here, {there['scenario']} there)")
    a, b = _flatten(here["scenario_data"]), _flatten(there["scenario_data"])
    changed = sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))
    if changed:
        out.append("the scenario's " + ", ".join(
            f"{k} ({a.get(k, 'unset')!r} here, {b.get(k, 'unset')!r} there)" for k in changed[:3])
            + (" ..." if len(changed) > 3 else ""))
    if here["axes"] != there["axes"]:
        out.append(f"the axes ({' '.join(here['axes'])} here, {' '.join(there['axes'])} there)")
    for key, arg in (("samples", "--samples"), ("seed", "--seed")):
        if here[key] != there[key]:
            out.append(f"{arg} ({here[key]} here, {there[key]} there)")
    if here.get("oscadapt") != there.get("oscadapt"):
        out.append(f"the oscadapt version ({here.get('oscadapt')} here, {there.get('oscadapt')} there)")
    return out


class Store:
    """The folder of one sweep; refuses a folder that holds anything else.

    Parameters
    ----------
    out
        The folder (created if missing).
    definition
        The sweep's definition (:meth:`Plan.definition` plus the oscadapt version).
    size
        The number of runs.

    Raises
    ------
    OscadaptError
        For a folder oscadapt did not write, or one that holds a different sweep (naming what
        differs).
    """

    def __init__(self, out: str | os.PathLike, definition: Mapping[str, Any], size: int):
        self.root = Path(out)
        if (self.root / CHUNKS).exists() and not (self.root / DEFINITION).exists():
            raise OscadaptError(f"--out {str(self.root)!r} holds chunks of no known sweep; choose "
                                "an empty or new folder")
        prepare_output_dir(self.root)  # refuses a folder of files oscadapt did not write
        self.size = size
        self.chunks = self.root / CHUNKS
        path = self.root / DEFINITION
        if path.exists():
            try:
                there = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                raise OscadaptError(f"--out {str(self.root)!r}: {DEFINITION} cannot be read; "
                                    "choose another folder") from None
            diff = differences(definition, there)
            if diff:
                raise OscadaptError(f"--out {str(self.root)!r} holds a different sweep: "
                                    + "; ".join(diff) + "; choose another folder")
        else:
            write_text_atomic(path, json.dumps(definition, indent=1, sort_keys=True) + "\n")
        self.chunks.mkdir(exist_ok=True)
        for tmp in [*self.chunks.glob(".*.tmp"), *self.root.glob(".*.tmp")]:
            tmp.unlink()

    def done(self) -> list[tuple[int, int]]:
        """The run ranges [start, stop) already written, sorted; checked to be disjoint."""
        ranges = sorted((int(m[1]), int(m[2])) for p in self.chunks.iterdir()
                        if (m := _CHUNK.match(p.name)))
        for (a0, b0), (a1, b1) in zip(ranges, ranges[1:]):
            if a1 < b0:
                raise OscadaptError(f"{self.chunks}: runs {a0}-{b0} and {a1}-{b1} overlap; "
                                    "this folder was not written by one sweep")
        if any(a >= b or b > self.size for a, b in ranges):
            raise OscadaptError(f"{self.chunks} holds chunks outside the {self.size} runs of this "
                                "sweep; this folder was not written by one sweep")
        return ranges

    def write_chunk(self, start: int, stop: int, results: Mapping[str, np.ndarray]) -> None:
        """Write the variables of runs start .. stop - 1 whole (or not at all)."""
        path = self.chunks / f"runs-{start:012d}-{stop:012d}.npz"
        with atomic_file(path, "wb") as fh:
            np.savez(fh, **results)
            fh.flush()
            os.fsync(fh.fileno())

    def read_all(self) -> dict[str, np.ndarray]:
        """The variables of every run, from the chunk files (all runs must be done)."""
        results = empty_results(self.size)
        for start, stop in self.done():
            with np.load(self.chunks / f"runs-{start:012d}-{stop:012d}.npz") as chunk:
                for k in VARIABLES:
                    results[k][start:stop] = chunk[k]
        return results

    def write_dataset(self, ds: xr.Dataset) -> Path:
        """Write DIR/sweep.nc whole (NetCDF 4 by h5netcdf)."""
        path = self.root / DATASET
        tmp = self.root / f".{DATASET}.tmp"
        ds.to_netcdf(tmp, engine="h5netcdf")
        os.replace(tmp, path)
        return path


def missing(done: list[tuple[int, int]], size: int, chunk: int) -> list[tuple[int, int]]:
    """The ranges of runs not in ``done``, cut into pieces of at most ``chunk`` runs."""
    out, at = [], 0
    for start, stop in done + [(size, size)]:
        for a in range(at, start, chunk):
            out.append((a, min(a + chunk, start)))
        at = max(at, stop)
    return out

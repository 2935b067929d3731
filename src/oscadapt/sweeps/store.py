"""A sweep's folder: its definition, one file per finished chunk, the dataset.

    DIR/sweep.json                 the sweep's definition (written before any run)
    DIR/chunks/runs-A-B.npz        the variables of runs A .. B-1, each written whole
    DIR/sweep.nc, DIR/sweep.png    the dataset and its figure, written when every run is done

The folder keeps to the policy of :mod:`oscadapt.output` (the marker's record of what oscadapt
wrote, no symbolic link followed or replaced, temporaries matched by their writer's names). A
:class:`Store` first checks the folder without writing anything (so a sweep refused later, for
an unreachable scheduler, leaves nothing behind), then :meth:`Store.prepare` creates it.

Every chunk carries the identity of its sweep (:func:`identity`, a hash of the definition) and
its run range, and is checked when read: a chunk that is corrupt (truncated, random bytes, a
missing or mistyped variable, an object array) or written by another sweep is recomputed, with
a :class:`~oscadapt.errors.SweepWarning` naming it. Chunks are named by the runs they hold, and
may overlap: runs are deterministic, so two processes of the same sweep with different chunk
sizes can fill one folder together, and the dataset does not depend on how it was chunked.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import warnings
import zipfile
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import xarray as xr

from ..errors import OscadaptError, OutputError, SweepWarning
from ..output import (OutputDir, atomic_file, atomic_path, check_output_dir, is_regular_file,
                      prepare_output_dir, refuse_link, write_text_atomic)
from ..names import DEPRECATED
from .dataset import VARIABLES, empty_results

DEFINITION = "sweep.json"
DATASET = "sweep.nc"
FIGURE = "sweep.png"
CHUNKS = "chunks"
#: The names of a sweep's folder, each recorded in its marker.
NAMES = (DEFINITION, CHUNKS, DATASET, FIGURE)
_CHUNK = re.compile(r"runs-([0-9]{12})-([0-9]{12})\.npz")
#: The largest sweep.json read (a definition holds a scenario: a few KiB, or MiB for big arrays).
MAX_DEFINITION_BYTES = 64 * 2**20
#: Bytes a .npy member of a chunk may carry beyond its data (its header).
_NPY_HEADER = 4096


def identity(definition: Mapping[str, Any]) -> str:
    """The identity of a sweep: the SHA-256 of its definition as canonical JSON."""
    text = json.dumps(definition, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: value}


#: The keys of a definition and the JSON types they hold.
_DEFINITION_KEYS = {"scenario": str, "scenario_data": dict, "axes": list, "seed": int}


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
        out.append(f"the axes ({' '.join(map(str, here['axes']))} here, "
                   f"{' '.join(map(str, there['axes']))} there)")
    for key, arg in (("samples", "--samples"), ("seed", "--seed")):
        if here.get(key) != there.get(key):
            out.append(f"{arg} ({here.get(key)} here, {there.get(key)} there)")
    if here.get("oscadapt") != there.get("oscadapt"):
        out.append(f"the oscadapt version ({here.get('oscadapt')} here, {there.get('oscadapt')} there)")
    return out


def _read_definition(path: Path, where: str) -> dict:
    unreadable = OscadaptError(f"{where}: {DEFINITION} is not the definition of a sweep (it "
                               "cannot be read); choose another folder")
    if not is_regular_file(path):
        raise OscadaptError(f"{where}: {DEFINITION} is not a file; choose another folder")
    try:
        if path.stat().st_size > MAX_DEFINITION_BYTES:
            raise unreadable
        there = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        raise unreadable from None
    if not isinstance(there, dict) or any(not isinstance(there.get(k), t)
                                          for k, t in _DEFINITION_KEYS.items()):
        raise unreadable
    return there


def _npy_header(member) -> tuple:
    """``(shape, fortran_order, dtype)`` of a .npy member, read without its data."""
    version = np.lib.format.read_magic(member)
    if version == (1, 0):
        return np.lib.format.read_array_header_1_0(member)
    if version == (2, 0):
        return np.lib.format.read_array_header_2_0(member)
    raise ValueError(f"npy format {version} is not one np.savez writes")


def _renamed_member(name: str) -> str:
    """A chunk file's member ``OLD.npy`` of a renamed variable as ``NEW.npy``."""
    stem = name.removesuffix(".npy")
    return f"{DEPRECATED[stem]}.npy" if name.endswith(".npy") and stem in DEPRECATED else name


class Store:
    """The folder of one sweep; refuses a folder that holds anything else.

    Checks the folder on creation without writing anything; :meth:`prepare` creates it.

    Parameters
    ----------
    out
        The folder (created by :meth:`prepare` if missing).
    definition
        The sweep's definition (:meth:`Plan.definition` plus the oscadapt version).
    size
        The number of runs.

    Raises
    ------
    OscadaptError
        For a folder oscadapt did not write, one that holds a different sweep (naming what
        differs), or a name of the sweep's that is a symbolic link or was not written by
        oscadapt.
    """

    def __init__(self, out: str | os.PathLike, definition: Mapping[str, Any], size: int):
        self.root = Path(out)
        self.where = f"--out {str(self.root)!r}"
        self.definition = json.loads(json.dumps(definition))  # as sweep.json holds it
        self.identity = identity(self.definition)
        self.size = size
        self.chunks = self.root / CHUNKS
        self._dir: OutputDir | None = None
        self._bad: list[Path] = []
        if check_output_dir(self.root):
            self._check_names(OutputDir(self.root).written())
            if (self.root / CHUNKS).exists() and not (self.root / DEFINITION).exists():
                raise OscadaptError(f"{self.where} holds chunks of no known sweep; choose an empty "
                                    "or new folder")
            if (self.root / DEFINITION).exists():
                self._compare(_read_definition(self.root / DEFINITION, self.where))

    def _check_names(self, written: set[str]) -> None:
        for name in NAMES:
            path = self.root / name
            refuse_link(path)
            if os.path.lexists(path) and name not in written:
                raise OutputError(f"{path} exists and oscadapt did not write it; move it away or "
                                  "choose another --out")
            kind_ok = path.is_dir() if name == CHUNKS else is_regular_file(path)
            if os.path.lexists(path) and not kind_ok:
                what = "a folder" if name == CHUNKS else "a file"
                raise OutputError(f"{path} is not {what}, as oscadapt wrote it; move it away or "
                                  "choose another --out")

    def _compare(self, there: Mapping[str, Any]) -> None:
        diff = differences(self.definition, there)
        if diff:
            raise OscadaptError(f"{self.where} holds a different sweep: " + "; ".join(diff)
                                + "; choose another folder")

    def prepare(self) -> None:
        """Create the folder (or reuse it), record the sweep's names in its marker, write the
        definition and remove what a killed process left: temporaries, and the chunks
        :meth:`done` found corrupt or foreign."""
        self._dir = prepare_output_dir(self.root)
        for name in (DATASET, FIGURE):
            self._dir.file(name)
        path = self._dir.file(DEFINITION)
        with self._dir.locked():  # two processes starting at once: one writes, the other compares
            if path.exists():
                self._compare(_read_definition(path, self.where))
            else:
                write_text_atomic(path, json.dumps(self.definition, indent=1, sort_keys=True) + "\n")
        self.chunks = self._dir.folder(CHUNKS)
        self._dir.remove_stale_temporaries(self.chunks, owned=lambda n: bool(_CHUNK.fullmatch(n)))
        for bad in self._bad:
            if is_regular_file(bad):
                bad.unlink(missing_ok=True)

    def _entries(self) -> list[tuple[Path, int, int]]:
        if not self.chunks.is_dir():
            return []
        found = []
        for p in self.chunks.iterdir():
            m = _CHUNK.fullmatch(p.name)
            if m is None:
                continue  # not oscadapt's name: left alone
            refuse_link(p)
            if not is_regular_file(p):
                raise OutputError(f"{p} is not a file oscadapt wrote; move it away or choose "
                                  "another --out")
            found.append((p, int(m[1]), int(m[2])))
        return sorted(found, key=lambda e: (e[1], e[2]))

    def _load(self, path: Path, start: int, stop: int) -> dict[str, np.ndarray] | str:
        """The variables of a chunk file, or why it cannot be used."""
        if not start < stop <= self.size:
            return f"runs {start} to {stop - 1} are not runs of this sweep of {self.size}"
        n = stop - start
        expected = {**{k: (np.dtype(d), (n,)) for k, (d, _) in VARIABLES.items()},
                    "sweep": (np.dtype("<U64"), ()), "runs": (np.dtype(np.int64), (2,))}
        try:
            fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
            with os.fdopen(fd, "rb") as fh, zipfile.ZipFile(fh) as archive:
                # a chunk written before a variable was renamed (names.DEPRECATED) is read by
                # the new name
                stored = {_renamed_member(i.filename): i.filename for i in archive.infolist()}
                if len(stored) != len(archive.infolist()):
                    return "it holds a variable under its old and its new name"
                members = {name: archive.getinfo(stored[name]).file_size for name in stored}
                if set(members) != {f"{k}.npy" for k in expected}:
                    missing = sorted(set(expected) - {m.removesuffix(".npy") for m in members})
                    return ("it lacks " + ", ".join(missing) if missing
                            else "it holds variables a chunk does not have")
                arrays = {}
                for k, (dtype, shape) in expected.items():
                    # sizes and headers first: nothing is allocated for what a header claims
                    if members[f"{k}.npy"] > dtype.itemsize * int(np.prod(shape)) + _NPY_HEADER:
                        return f"its {k} is larger than {n} runs"
                    with archive.open(stored[f"{k}.npy"]) as member:
                        header = _npy_header(member)
                        if header != (shape, False, dtype):
                            return f"its {k} is not {dtype.name} of shape {shape}"
                        member.seek(0)
                        arrays[k] = np.lib.format.read_array(member, allow_pickle=False)
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, RuntimeError) as exc:
            return f"it cannot be read ({type(exc).__name__}: {exc})"
        if str(arrays["sweep"]) != self.identity:
            return "it was written by another sweep"
        if arrays["runs"].tolist() != [start, stop]:
            return "it holds other runs than its name says"
        return {k: arrays[k] for k in VARIABLES}

    def done(self) -> list[tuple[int, int]]:
        """The run ranges [start, stop) of the chunks already written, sorted (they may
        overlap); each chunk is read and checked, and one that is corrupt or foreign is left
        out, with a warning naming it (:meth:`prepare` removes it)."""
        ranges = []
        for path, start, stop in self._entries():
            loaded = self._load(path, start, stop)
            if isinstance(loaded, str):
                warnings.warn(f"{path}: {loaded}; its runs are recomputed", SweepWarning,
                              stacklevel=2)
                self._bad.append(path)
            else:
                ranges.append((start, stop))
        return ranges

    def write_chunk(self, start: int, stop: int, results: Mapping[str, np.ndarray]) -> None:
        """Write the variables of runs start .. stop - 1 whole (or not at all)."""
        path = self.chunks / f"runs-{start:012d}-{stop:012d}.npz"
        with atomic_file(path, "wb") as fh:
            np.savez(fh, sweep=np.array(self.identity, dtype="<U64"),
                     runs=np.array([start, stop], dtype=np.int64), **results)
            fh.flush()
            os.fsync(fh.fileno())

    def read_all(self) -> dict[str, np.ndarray]:
        """The variables of every run, from the chunk files (all runs must be done)."""
        results = empty_results(self.size)
        covered = []
        for path, start, stop in self._entries():
            loaded = self._load(path, start, stop)
            if isinstance(loaded, dict):
                for k in VARIABLES:
                    results[k][start:stop] = loaded[k]
                covered.append((start, stop))
        if missing(covered, self.size, self.size):
            raise OscadaptError(f"{self.chunks}: chunks were removed or changed while this sweep "
                                "ran; run the same command again to recompute them")
        return results

    def write_dataset(self, ds: xr.Dataset) -> Path:
        """Write DIR/sweep.nc whole (NetCDF 4 by h5netcdf)."""
        path = self.root / DATASET
        with atomic_path(path) as tmp:
            ds.to_netcdf(tmp, engine="h5netcdf")
        return path

    def figure(self) -> Path:
        """The path of DIR/sweep.png."""
        return self.root / FIGURE

    def scratch(self):
        """A temporary folder inside the sweep's folder (for Dask's workers), removed after."""
        return self._dir.scratch("dask-scratch")


def missing(done: list[tuple[int, int]], size: int, chunk: int) -> list[tuple[int, int]]:
    """The ranges of runs not in ``done`` (sorted, possibly overlapping), cut into pieces of at
    most ``chunk`` runs."""
    out, at = [], 0
    for start, stop in sorted(done) + [(size, size)]:
        for a in range(at, start, chunk):
            out.append((a, min(a + chunk, start)))
        at = max(at, stop)
    return out

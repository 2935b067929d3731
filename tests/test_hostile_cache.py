"""The compiled-code cache under hostile conditions (issue 16), and the API's errors with it.

- **A corrupt numba cache entry is compiled again, never trusted**: ``.nbi`` and ``.nbc`` files
  of a loop module truncated, filled with random bytes, emptied or holding a pickle of another
  type give a one-line :class:`~oscadapt.CacheWarning` naming the file, the same result as a
  fresh compile, and a rewritten entry (the next process loads it without a warning). The
  integrator's own cache (this package's ``__pycache__``) is read the same way
  (:mod:`oscadapt.sim.fast.numba_cache`).
- **A cache folder that cannot be used** (``OSCADAPT_CACHE_DIR`` naming a file, a path below a
  file, a folder that cannot be written, a cached module replaced by a folder) compiles in a
  temporary folder of the process, removed at exit, with one ``CacheWarning``; nothing of the
  user's is removed or replaced; the API raises nothing, and only ``OscadaptError`` where no
  folder at all can be used; the CLI prints one line and runs (exit 0).
- **Two processes** compiling the same loop into one fresh folder at once both succeed with
  the same result.

Each case runs in a fresh process (a loaded module is kept per process), with its own
``OSCADAPT_CACHE_DIR`` under ``tmp_path``.
"""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import pytest

import oscadapt as oa
from oscadapt.sim.fast import codegen

SRC = Path(oa.__file__).resolve().parents[1]
#: A child that runs hardening-spring on the fast engine and prints r(t_end) and its warnings.
CHILD = """
import json, sys, warnings
import oscadapt as oa
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    try:
        traj = oa.simulate(oa.load_scenario("hardening-spring").with_overrides({"t_end": 3.0, "events": None}),
                           engine="fast")
        out = {"r": float(traj["r"][-1]), "error": None}
    except Exception as exc:
        out = {"r": None, "error": [type(exc).__name__, isinstance(exc, oa.OscadaptError), str(exc)]}
out["warnings"] = [[w.category.__name__, str(w.message)] for w in caught
                   if issubclass(w.category, oa.CacheWarning)]
print(json.dumps(out))
"""


def _child(cache, env_extra=None) -> dict:
    env = {**os.environ, "PYTHONPATH": str(SRC), "OSCADAPT_CACHE_DIR": str(cache), **(env_extra or {})}
    proc = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def warm(tmp_path_factory):
    """A cache folder with hardening-spring's loop compiled, and the run's r(t_end)."""
    cache = tmp_path_factory.mktemp("warm")
    out = _child(cache)
    assert out["error"] is None and out["warnings"] == []
    return cache, out["r"]


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst, copy_function=shutil.copy2)
    return dst


def _entries(cache: Path, suffix: str) -> list[Path]:
    files = sorted((cache / "__pycache__").glob(f"loop_*{suffix}"))
    assert files, f"no {suffix} files in {cache}"
    return files


CORRUPTIONS = {
    "truncated": lambda data: data[:len(data) // 2],
    "random": lambda data: os.urandom(max(len(data), 64)),
    "empty": lambda data: b"",
    "other-pickle": lambda data: pickle.dumps(numba_version()) + pickle.dumps(["not", "an", "index"]),
}


def numba_version() -> str:
    import numba

    return numba.__version__


@pytest.mark.parametrize("suffix", [".nbi", ".nbc"])
@pytest.mark.parametrize("how", sorted(CORRUPTIONS))
def test_corrupt_loop_cache_entries_are_compiled_again(warm, tmp_path, suffix, how):
    cache = _copy(warm[0], tmp_path / "cache")
    for path in _entries(cache, suffix):
        path.write_bytes(CORRUPTIONS[how](path.read_bytes()))
    out = _child(cache)
    assert out["error"] is None and out["r"] == warm[1]
    assert out["warnings"], "a corrupt entry gives a CacheWarning"
    assert len({m for _, m in out["warnings"]}) == len(out["warnings"])  # once per file
    assert all("cannot be read" in m and "\n" not in m and str(cache) in m for _, m in out["warnings"])
    again = _child(cache)  # the entries were rewritten
    assert again["error"] is None and again["r"] == warm[1] and again["warnings"] == []


def _file(tmp_path):
    path = tmp_path / "a-file"
    path.write_text("mine\n")
    return path, path


def _below_file(tmp_path):
    path = tmp_path / "a-file"
    path.write_text("mine\n")
    return path / "below", path


def _module_is_a_folder(tmp_path, warm):
    cache = _copy(warm[0], tmp_path / "cache")
    module = next(cache.glob("loop_*.py"))
    module.unlink()
    module.mkdir()
    (module / "mine.txt").write_text("mine\n")
    return cache, module / "mine.txt"


@pytest.mark.parametrize("case", ["file", "below-file", "module-is-a-folder"])
def test_an_unusable_cache_folder_falls_back_to_a_temporary_one(warm, tmp_path, case):
    if case == "file":
        cache, kept = _file(tmp_path)
    elif case == "below-file":
        cache, kept = _below_file(tmp_path)
    else:
        cache, kept = _module_is_a_folder(tmp_path, warm)
    before = kept.read_text()
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    out = _child(cache, {"TMPDIR": str(tmp)})
    assert out["error"] is None and out["r"] == warm[1]
    [(category, message)] = out["warnings"]
    assert category == "CacheWarning" and "OSCADAPT_CACHE_DIR" in message and str(cache) in message
    assert "temporary folder" in message and "\n" not in message
    assert kept.read_text() == before  # nothing of the user's replaced
    assert list(tmp.iterdir()) == []  # the temporary folder is removed at exit


def test_no_usable_folder_at_all_is_an_oscadapt_error(monkeypatch, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("mine\n")
    monkeypatch.setenv("OSCADAPT_CACHE_DIR", str(blocker / "below"))
    monkeypatch.setattr(codegen, "_FALLBACK", [])

    def no_temporary_folder(*args, **kwargs):
        raise OSError(28, "No space left on device", "/tmp/oscadapt-cache-x")

    monkeypatch.setattr(codegen.tempfile, "mkdtemp", no_temporary_folder)
    with pytest.raises(oa.SimulationError) as info:
        codegen._load("1" * 24, "X = 1\n")
    message = str(info.value)
    assert "OSCADAPT_CACHE_DIR" in message and str(blocker / "below") in message
    assert "No space left on device" in message and "\n" not in message


def test_a_folder_that_cannot_be_written_falls_back(monkeypatch, tmp_path):
    """In this process, with writing refused (as for a read-only folder; the superuser can
    write one, so the refusal is made here)."""
    monkeypatch.setenv("OSCADAPT_CACHE_DIR", str(tmp_path / "ro"))
    real = Path.write_text

    def refuse(self, *args, **kwargs):
        if str(self).startswith(str(tmp_path / "ro")):
            raise PermissionError(13, "Permission denied", str(self))
        return real(self, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", refuse)
    with pytest.warns(oa.CacheWarning, match=r"Permission denied.*temporary folder"):
        module = codegen._load("0" * 24, "X = 1\n")
    assert module.X == 1 and not any((tmp_path / "ro").glob("loop_*"))


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0,
                    reason="the superuser writes to read-only folders")
def test_a_read_only_cache_folder_falls_back(tmp_path):
    cache = tmp_path / "ro"
    cache.mkdir()
    cache.chmod(0o500)
    try:
        out = _child(cache)
    finally:
        cache.chmod(0o700)
    assert out["error"] is None and len(out["warnings"]) == 1


def test_cli_prints_the_cache_warning_on_one_line(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("mine\n")
    env = {**os.environ, "PYTHONPATH": str(SRC), "OSCADAPT_CACHE_DIR": str(blocker)}
    proc = subprocess.run([sys.executable, "-m", "oscadapt", "run", "hardening-spring", "--set", "t_end=3",
                           "--set", "events=[]", "--engine", "fast", "--out", str(tmp_path / "out")],
                          env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("oscadapt: warning: the compiled-code cache folder")


def test_two_processes_compile_into_one_fresh_folder_at_once(tmp_path):
    cache = tmp_path / "shared"
    env = {**os.environ, "PYTHONPATH": str(SRC), "OSCADAPT_CACHE_DIR": str(cache)}
    procs = [subprocess.Popen([sys.executable, "-c", CHILD], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = []
    for proc in procs:
        stdout, stderr = proc.communicate(timeout=600)
        assert proc.returncode == 0, stderr
        outs.append(json.loads(stdout.strip().splitlines()[-1]))
    assert outs[0]["error"] is None and outs[0]["r"] == outs[1]["r"]
    assert not list(cache.glob(".loop_*.tmp"))  # no temporary file left
    assert _child(cache)["warnings"] == []  # what they left is a good cache


def test_integrator_cache_corruption_is_a_miss(tmp_path):
    """numba's reader of the integrator's cache files is the guarded one (a fresh copy of the
    integrator would take a minute to compile: the guard itself is checked here)."""
    from numba.core import caching

    from oscadapt.sim.fast import numba_cache

    numba_cache.install()
    assert caching.IndexDataCacheFile._oscadapt_guarded
    index = tmp_path / "f.nbi"
    cache_file = caching.IndexDataCacheFile(str(tmp_path), "f", ("stamp", 1))
    for data in (b"", b"\x80\x04garbage", os.urandom(100), pickle.dumps(numba_version()) + pickle.dumps(42)):
        index.write_bytes(data)
        numba_cache._WARNED.clear()
        with pytest.warns(oa.CacheWarning, match=r"f\.nbi cannot be read"):
            assert cache_file.load("key") is None
    cache_file.save("key", ("data",))  # a save over a corrupt index writes a good one (warned once)
    assert cache_file.load("key") == ("data",)

"""Compile the generated module of each closed-loop structure (:mod:`oscadapt.sim.loopcode`).

The text of a loop's functions is :attr:`LoopCode.source <oscadapt.sim.loopcode.LoopCode>`:
its arrays arrive as data pointers (the signatures ``SIG_*`` of :mod:`.kernel`) and are viewed
with the loop's sizes, written into the module as constants, so a call passes a few words and
the slices have constant bounds. This module compiles it with numba and gives the integrator
the compiled functions' addresses (:func:`addresses`).

The file is written under a cache folder (``$OSCADAPT_CACHE_DIR``, else
``$XDG_CACHE_HOME/oscadapt`` or ``~/.cache/oscadapt``) with a name that is a hash of
everything the compiled code depends on: the generated text, the integrator and layout sources,
the source of every function the loop's compiled code can reach (its parts' declared methods
and, transitively, the helpers, classes and constants they name, in any module:
:func:`_reached_sources`), and the numba, numpy and Python versions. numba caches the compiled
functions beside it. An edited declaration or helper therefore gives a new file and a fresh
compilation, never stale code, and an edit of a part that a loop does not use leaves that
loop's compiled code as it is.
"""

from __future__ import annotations

import atexit
import ctypes
import errno
import functools
import hashlib
import importlib.util
import inspect
import os
import platform
import re
import shutil
import sys
import tempfile
import types
import warnings
from pathlib import Path
from types import ModuleType

import numba
import numpy as np
from numba.experimental.function_type import _get_jit_address, _get_wrapper_address

from ...errors import CacheWarning, SimulationError
from .. import codes
from ..loopcode import DECORATORS, LoopCode, generate
from .kernel import SIGNATURES

#: The integrator's source, hashed into every generated module's name: it holds the digest of
#: every file compiled into it (the pointer views of :mod:`.kernel` that the generated
#: functions use among them), so an edit of any of them names new modules.
INTEGRATOR = Path(__file__).with_name("integrator.py")
#: The engine's own array layouts (imported by the generated modules).
CODES = Path(codes.__file__)
_LOADED: dict[str, ModuleType] = {}
_ADDRESSES: dict[str, np.ndarray] = {}


def compiled(loop) -> LoopCode:
    """The generated code of ``loop``'s structure, which the fast engine can compile.

    Raises
    ------
    SimulationError
        For a loop or part the fast engine cannot compile (naming it and pointing to
        ``engine='reference'``).
    TypeError
        For a declaration whose methods do not match its parameters (naming the part).
    """
    code = generate(loop)
    if code.refused:
        raise SimulationError(code.refused)
    return code


def key(code: LoopCode) -> str:
    """The hash naming the compiled module of ``code`` (see the module docstring)."""
    return _key(code.source)


def module(code: LoopCode) -> ModuleType:
    """The compiled module (loaded once per process; compiled on first use, then cached)."""
    name = key(code)
    if name not in _LOADED:
        _LOADED[name] = _load(name, code.source)
    return _LOADED[name]


def addresses(code: LoopCode) -> np.ndarray:
    """The addresses (numba's C wrapper, native function) of the nine compiled loop
    functions, in the order the integrator takes them (the module stays loaded, so they stay
    valid), then of Python's ``PyErr_CheckSignals`` and ``PyErr_Clear``."""
    name = key(code)
    if name not in _ADDRESSES:
        loaded = module(code)
        rows = [(_get_wrapper_address(getattr(loaded, fn), sig), _get_jit_address(getattr(loaded, fn), sig))
                for fn, sig in zip(DECORATORS, SIGNATURES)]
        rows += [(ctypes.cast(fn, ctypes.c_void_p).value, 0)
                 for fn in (ctypes.pythonapi.PyErr_CheckSignals, ctypes.pythonapi.PyErr_Clear)]
        _ADDRESSES[name] = np.array(rows, dtype=np.int64)
    return _ADDRESSES[name]


@functools.lru_cache(maxsize=256)
def _key(source: str) -> str:
    """The hash of ``source`` and of everything its compiled code depends on (read once per
    process: an edit takes effect in a new process)."""
    h = hashlib.sha256()
    for text in (source, INTEGRATOR.read_text(encoding="utf-8"), CODES.read_text(encoding="utf-8"),
                 numba.__version__, np.__version__, platform.python_version(),
                 *_reached_sources(source)):
        h.update(text.encode("utf-8"))
        h.update(b"\0")
    return h.hexdigest()[:24]


def cache_dir() -> Path:
    """Where generated modules and numba's caches of them live."""
    if os.environ.get("OSCADAPT_CACHE_DIR"):
        return Path(os.environ["OSCADAPT_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "oscadapt"


#: The folder of this process's modules when the cache folder cannot be used (made on first
#: need, removed at exit).
_FALLBACK: list[Path] = []


def _fallback_dir() -> Path:
    """A private temporary folder for this process's compiled modules, removed at exit."""
    if not _FALLBACK:
        folder = Path(tempfile.mkdtemp(prefix="oscadapt-cache-"))
        atexit.register(shutil.rmtree, folder, ignore_errors=True)
        _FALLBACK.append(folder)
    return _FALLBACK[0]


#: Packages whose code the key stands for by their versions (numba, numpy) or not at all
#: (the standard library): the walk of :func:`_reached_sources` does not enter them.
_LIBRARIES = frozenset({"numpy", "numba", "llvmlite", "math", "cmath", "builtins", "scipy"})


def _in_library(obj) -> bool:
    module = obj.__name__ if isinstance(obj, ModuleType) else getattr(obj, "__module__", None)
    return not module or module.split(".")[0] in _LIBRARIES


def _code_names(code: types.CodeType) -> list[str]:
    """The global and attribute names a code object (and the code nested in it) uses."""
    names = list(code.co_names)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names += _code_names(const)
    return sorted(set(names))


def _function_text(fn: types.FunctionType) -> str:
    try:
        text = inspect.getsource(fn)
    except (OSError, TypeError):  # no source file: the byte code and its constants
        text = repr((fn.__code__.co_code, fn.__code__.co_consts))
    return f"{fn.__module__}.{fn.__qualname__}\n{text}"


def _entry_points(source: str) -> list:
    """What the generated ``source`` compiles: each declared method it wraps (``_wrap(_P0.map)``)
    and each function it imports to call (a user's numba function)."""
    imported = {}
    for module, qualname, alias in re.findall(r"^from (\S+) import (\S+) as (\S+)$", source, re.M):
        if not module.startswith("oscadapt.sim.fast"):
            obj = importlib.import_module(module)
            for part in qualname.split("."):
                obj = getattr(obj, part)
            imported[alias] = obj
    wrapped = re.findall(r"= _wrap\((\w+)\.(\w+)\)$", source, re.M)
    out = [getattr(imported[alias], name) for alias, name in wrapped]
    out += [obj for alias, obj in imported.items() if not isinstance(obj, type)]
    return out


def _reached_sources(source: str) -> list[str]:
    """The source of every function the compiled code of the generated ``source`` can reach:
    the declared methods it wraps and the user functions it calls, then, transitively, every
    function, class and constant their code names (in their globals, their closures, or as an
    attribute of a module of their own), whatever module it lives in. Library code (numpy,
    numba, the standard library) is left to the versions in the key.

    So the key changes exactly when code this loop runs changes: an edited helper in another
    module is compiled afresh, and an edited element that the loop does not use leaves it as it
    is."""
    texts: list[str] = []
    seen: set[int] = set()
    stack = list(reversed(_entry_points(source)))

    def reach(name: str, obj) -> None:
        if isinstance(obj, (bool, int, float, complex, str, bytes, tuple)):
            texts.append(f"{name} = {obj!r}")
        elif isinstance(obj, np.ndarray):
            texts.append(f"{name} = {obj.dtype}{obj.shape}:{hashlib.sha256(obj.tobytes()).hexdigest()}")
        elif _in_library(obj) or id(obj) in seen:
            return
        elif isinstance(obj, type):
            seen.add(id(obj))
            try:
                texts.append(f"{obj.__module__}.{obj.__qualname__}\n{inspect.getsource(obj)}")
            except (OSError, TypeError):
                texts.append(f"{obj.__module__}.{obj.__qualname__}")
        elif isinstance(obj, types.FunctionType) or hasattr(obj, "py_func"):
            stack.append(obj)

    while stack:
        fn = stack.pop()
        fn = getattr(fn, "py_func", fn)
        if not isinstance(fn, types.FunctionType) or id(fn) in seen:
            continue
        seen.add(id(fn))
        texts.append(_function_text(fn))
        names = _code_names(fn.__code__)
        free = dict(zip(fn.__code__.co_freevars, (c.cell_contents for c in fn.__closure__ or ())))
        for name in names + sorted(free):
            obj = free[name] if name in free else fn.__globals__.get(name)
            if isinstance(obj, ModuleType):
                if not _in_library(obj):  # helpers.scale(...): the names it takes from the module
                    for attr in names:
                        if hasattr(obj, attr):
                            reach(f"{obj.__name__}.{attr}", getattr(obj, attr))
            elif obj is not None:
                reach(name, obj)
    return texts


def _module_path(folder: Path, key: str) -> Path:
    return folder / f"loop_{key}.py"


def in_cache(code: LoopCode) -> bool:
    """Whether the cache folder holds ``code``'s module already: written by an earlier
    process, which compiled it (numba's cache of it lies beside it, or under
    ``NUMBA_CACHE_DIR``)."""
    return _module_path(cache_dir(), key(code)).is_file()


def _write_module(folder: Path, key: str, text: str) -> Path:
    """``folder/loop_<key>.py`` holding ``text``: written (atomically, by way of a file of this
    process's own) unless it holds it already.

    Raises
    ------
    OSError, ValueError
        When the folder cannot be made or written, or the module's name is taken by other
        than a file (a folder, say: it is left as it is).
    """
    folder.mkdir(parents=True, exist_ok=True)
    path = _module_path(folder, key)
    if path.is_file() and not path.is_symlink():
        try:
            if path.read_text(encoding="utf-8") == text:
                return path
        except (OSError, UnicodeDecodeError):
            pass  # unreadable or not this text: written again below
    elif path.exists() or path.is_symlink():
        raise IsADirectoryError(errno.EISDIR, "the module's name is taken by other than a file",
                                str(path))
    tmp = folder / f".loop_{key}.{os.getpid()}.tmp"
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    finally:
        if tmp.is_file():
            tmp.unlink()
    return path


def _exec_module(key: str, path: Path) -> ModuleType:
    """Import the generated module at ``path`` (numba compiles its functions, or loads them
    from its cache beside it)."""
    name = f"oscadapt_loop_{key}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop(name, None)
        raise
    return module


def _load(key: str, text: str) -> ModuleType:
    """The compiled module of ``text``, from the cache folder (:func:`cache_dir`).

    A cache folder that cannot be used (``OSCADAPT_CACHE_DIR`` naming a file, a path below a
    file or a folder that cannot be written; the module's file replaced by a folder; a folder
    numba cannot cache in) gives a one-line :class:`~oscadapt.errors.CacheWarning`, and the
    module is compiled in a temporary folder of this process instead. numba's cache entries
    that cannot be read are compiled again (:mod:`.numba_cache`).

    Raises
    ------
    SimulationError
        Naming ``OSCADAPT_CACHE_DIR`` and the folder, when neither the cache folder nor a
        temporary folder can be used.
    """
    folder = cache_dir()
    where = (f"{str(folder)!r} (OSCADAPT_CACHE_DIR)" if os.environ.get("OSCADAPT_CACHE_DIR")
             else f"{str(folder)!r} (the default; OSCADAPT_CACHE_DIR chooses another)")
    try:
        return _exec_module(key, _write_module(folder, key, text))
    except (OSError, ValueError, RuntimeError) as exc:
        if isinstance(exc, RuntimeError) and "cannot cache" not in str(exc):
            raise  # only numba's "cannot cache function ...: no locator available for file ..."
        reason = _reason(exc)
    try:
        fallback = _fallback_dir()
        module = _exec_module(key, _write_module(fallback, key, text))
    except (OSError, ValueError, RuntimeError) as exc:
        raise SimulationError(f"the compiled-code cache folder {where} "
                              f"cannot be used ({reason}), nor a temporary folder ({_reason(exc)}); "
                              "set OSCADAPT_CACHE_DIR to a folder that can be written") from None
    warnings.warn(f"the compiled-code cache folder {where} cannot be used ({reason}); compiled in the temporary folder {str(fallback)!r} for this "
                  "process instead", CacheWarning, stacklevel=4)
    return module


def _reason(exc: BaseException) -> str:
    """An error as one short phrase (an OS error: its text and the file it names)."""
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror + (f": {exc.filename}" if exc.filename else "")
    return " ".join(str(exc).split())[:200]


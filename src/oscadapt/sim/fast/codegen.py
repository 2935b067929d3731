"""Compile one module per closed-loop structure from the model parts' declarations.

A loop's *structure* is which parts it is made of (their classes) and the sizes of their array
parameters; its parameter *values* are data. For each structure this module writes the source
of a Python module that

1. imports every part class of the loop and wraps its declared static methods with numba;
2. lays out the loop in one place: the offset of every part's parameters in the per-segment
   parameter vector ``p`` (from :meth:`oscadapt.parts.Part.param_layout`), the offsets of the
   plant, controller and element states in ``y``, of each slot's memory in ``mems``, the output
   columns and the work rows;
3. defines the loop functions the integrator calls (``loop_eval``, ``loop_values``,
   ``loop_inputs``, ``loop_record``, ``slot_switch``, ``slot_surface``, ``slot_latch``,
   ``slot_start``), which call the declared methods with their parameters sliced out of ``p``,
   so the inner loop does not dispatch on codes. Their arrays arrive as data pointers (the
   signatures ``SIG_*`` of :mod:`oscadapt.sim.fast.integrator`) and are viewed with the
   loop's sizes, written into the module as constants, so a call passes a few words and the
   slices have constant bounds.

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
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import numba
import numpy as np
from numba.experimental.function_type import _get_jit_address, _get_wrapper_address

from ...errors import CacheWarning, SimulationError
from ...parts import Part, declared_arity
from ..closedloop import ClosedLoop
from ...plants.statespace import CallablePlant
from ..statespace import StateSpaceLoop
from . import codes as C
from .kernel import SIGNATURES

#: The integrator's source, hashed into every generated module's name: it holds the digest of
#: every file compiled into it (the pointer views of :mod:`.kernel` that the generated
#: functions use among them), so an edit of any of them names new modules.
INTEGRATOR = Path(__file__).with_name("integrator.py")
#: The engine's own array layouts (imported by the generated modules).
CODES = Path(__file__).with_name("codes.py")
#: The work rows the generated functions use (:mod:`.codes`).
_WORK_ROWS = ("R_V", "R_VD", "R_W", "R_AUX", "R_X", "R_XD", "R_U", "R_RD", "R_Y", "R_Z", "R_DW", "R_DU")
#: Each loop function and the name of its signature in :mod:`.integrator`, in the order of
#: the integrator's ``fns`` tuple.
_DECORATORS = {"loop_eval": "SIG_EVAL", "loop_values": "SIG_VALUES", "loop_inputs": "SIG_INPUTS",
               "loop_record": "SIG_RECORD", "slot_switch": "SIG_SWITCH",
               "slot_surface": "SIG_SURFACE", "slot_latch": "SIG_LATCH", "slot_start": "SIG_START",
               "loop_sample": "SIG_SAMPLE"}
_SIGNATURE_NAMES = tuple(_DECORATORS.values())
#: The shape of each array the integrator passes to the loop functions as a data pointer (the
#: generated module's constants), by parameter name.
_POINTER_VIEWS = {"y": ("NY",), "dy": ("NY",), "modes": ("NMODES",), "mems": ("NMEMS",),
                  "p": ("NP",), "s": ("N_ROWS", "WIDTH"), "row": ("WIDTH",)}
_LOADED: dict[str, ModuleType] = {}
_PYTHON: dict[str, ModuleType] = {}
_GENERATED: dict[tuple, "LoopCode"] = {}
_ADDRESSES: dict[str, np.ndarray] = {}


@dataclass(frozen=True)
class LoopCode:
    """The generated module of one loop structure and how to read its arrays.

    Attributes
    ----------
    source
        The generated loop functions (without the integrator's text).
    python_source
        The same functions as plain Python (:meth:`python_module`).
    columns
        The names of the output columns ``out[..., k]``.
    n_params
        The length of the per-segment parameter vector.
    """

    source: str
    python_source: str
    columns: tuple[str, ...]
    n_params: int
    slot: np.ndarray

    @property
    def addresses(self) -> np.ndarray:
        """The addresses (numba's C wrapper, native function) of the eight compiled loop
        functions, in the order the integrator takes them (the module stays loaded, so they
        stay valid), then of Python's ``PyErr_CheckSignals`` and ``PyErr_Clear``."""
        key = self.key
        if key not in _ADDRESSES:
            module = self.module()
            rows = [(_get_wrapper_address(getattr(module, name), sig),
                     _get_jit_address(getattr(module, name), sig))
                    for name, sig in zip(_DECORATORS, SIGNATURES)]
            rows += [(ctypes.cast(fn, ctypes.c_void_p).value, 0)
                     for fn in (ctypes.pythonapi.PyErr_CheckSignals, ctypes.pythonapi.PyErr_Clear)]
            _ADDRESSES[key] = np.array(rows, dtype=np.int64)
        return _ADDRESSES[key]

    @property
    def key(self) -> str:
        """The hash naming the module (see the module docstring)."""
        return _key(self.source)

    def module(self) -> ModuleType:
        """The compiled module (loaded once per process; compiled on first use, then cached)."""
        key = self.key
        if key not in _LOADED:
            _LOADED[key] = _load(key, self.source)
        return _LOADED[key]

    def python_module(self) -> ModuleType:
        """The loop functions run as plain Python: the same text as :attr:`source`, with the
        declared methods called as Python and the arrays passed as arrays, not as pointers
        (made once per process, never compiled). Its functions take ``(t, y, modes, mems, p,
        ...)`` as numpy arrays, ``s`` of shape (N_ROWS, WIDTH)."""
        key = self.key
        if key not in _PYTHON:
            module = ModuleType(f"oscadapt_loop_{key}_python")
            exec(compile(self.python_source, f"<plain-Python loop {key}>", "exec"), module.__dict__)
            _PYTHON[key] = module
        return _PYTHON[key]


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
    path = folder / f"loop_{key}.py"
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


# --------------------------------------------------------------------------------------------
# writing the source
# --------------------------------------------------------------------------------------------
class _Writer:
    """Collects imports, wrapped methods, the parameter layout and function bodies."""

    def __init__(self):
        self.imports: dict[str, tuple[str, str]] = {}
        self.wrapped: list[str] = []
        self.offset = 0
        self.layout: list[str] = []
        self.lines: list[str] = []
        self.nrt = False
        self.order: list = []  # the parts, in the order their parameters were laid out
        self.head: list[str] = []  # more module-level lines (a sampled controller's functions)

    def values(self, part, size: int, where: str) -> str:
        """A slice of ``p`` of ``size`` values (a part without declared fields)."""
        self.order.append(part)
        self.layout.append(f"#   p[{self.offset}:{self.offset + size}]  {where}")
        self.offset += size
        return f"p[{self.offset - size}:{self.offset}]"

    def function(self, dispatcher, alias: str) -> str:
        """Import a user's numba-compiled function; return its name in the generated module."""
        fn = dispatcher.py_func
        if "<locals>" in fn.__qualname__ or fn.__module__ == "__main__":
            raise SimulationError(f"the fast engine imports the functions it compiles: define "
                                  f"{fn.__qualname__} at the top level of an importable module")
        self.imports[f"_{alias}"] = (fn.__module__, fn.__qualname__)
        return f"_{alias}"

    def part(self, part: Part, alias: str, where: str) -> list[str]:
        """Import ``part``'s class as ``alias``; return its parameters as expressions on ``p``."""
        cls = type(part)
        if "<locals>" in cls.__qualname__ or cls.__module__ == "__main__":
            raise SimulationError(f"the fast engine imports the parts it compiles: declare "
                                  f"{cls.__qualname__} at the top level of an importable module")
        self.imports[f"_{alias}"] = (cls.__module__, cls.__qualname__)
        self.order.append(part)
        args = []
        for name, size, shape in part.param_layout():
            if shape == "scalar":
                args.append(f"p[{self.offset}]")
            else:
                args.append(f"p[{self.offset}:{self.offset + size}]")
            self.layout.append(f"#   p[{self.offset}:{self.offset + size}]  {where}.{name}")
            self.offset += size
        return args

    def method(self, part: Part, alias: str, name: str, fixed: list[str], args: list[str]) -> str:
        """A call of ``part``'s declared static method ``name`` (wrapped once with numba)."""
        fn = f"{alias}_{name}"
        if fn not in self.wrapped:
            self.wrapped.append(fn)
        n = declared_arity(type(part), name, len(fixed))
        return f"{fn}({', '.join(fixed + (args if n > len(fixed) else []))})"

    def emit(self, text: str) -> None:
        self.lines.append(text)

    def step_map(self, form) -> tuple[str, int]:
        """A sampled controller's step map (:attr:`oscadapt.digital.Form.source`) as the
        module's ``D_step``, with the functions it calls imported and wrapped, and its parameter
        vector laid out after the parts'; returns the definition and that vector's offset."""
        from ...digital.forms import _HELPERS

        for name, fn in form.functions.items():
            if name in _HELPERS:
                self.imports[name] = (fn.__module__, fn.__qualname__)
                continue
            owner, _, method = fn.__qualname__.rpartition(".")
            self.imports[f"_D_{name}"] = (fn.__module__, owner)
            self.head.append(f"{name} = _wrap(_D_{name}.{method})")
        offset = self.offset
        self.layout.append(f"#   p[{offset}:{offset + form.n_params}]  the sampled controller's step map")
        self.offset += form.n_params
        return "@_wrap\n" + form.source.replace("def step(", "def D_step(", 1), offset

    def source(self, slot: np.ndarray, columns: tuple[str, ...], n_states: int,
               python: bool = False) -> str:
        """The module's text: compiled by numba (its loop functions taking their arrays as data
        pointers), or with ``python`` the same functions as plain Python."""
        head = ['"""Generated by oscadapt.sim.fast.codegen for one loop structure: do not edit."""',
                "import numpy as np", *([] if python else ["from numba import njit"]), "",
                "from oscadapt.sim.fast.codes import N_ROWS, " + ", ".join(_WORK_ROWS)]
        if not python:
            head.append("from oscadapt.sim.fast.kernel import view1, view2, " + ", ".join(_SIGNATURE_NAMES))
        for alias, (module, qualname) in self.imports.items():
            head.append(f"from {module} import {qualname} as {alias}")
        nrt = "" if self.nrt else ", _nrt=False"
        head += ["", ("_wrap = _hot = lambda f: f" if python
                      else "_wrap = njit(_nrt=False, inline=\"always\", error_model=\"numpy\")"), ""]
        for fn in self.wrapped:
            alias, _, name = fn.partition("_")  # aliases (P0, S0, C0, ...) have no underscore
            head.append(f"{fn} = _wrap(_{alias}.{name})")
        head += self.head
        sizes = {"NY": n_states, "NMODES": int(slot[0, C.META_NSLOT]) + 1,
                 "NMEMS": int(slot[0, C.META_NMEM]) + 1, "WIDTH": int(slot[0, C.META_WIDTH])}
        head += ["", "# parameter layout (per segment):", *self.layout, f"NP = {self.offset}",
                 f"# output columns: {', '.join(columns)}",
                 f"# loop layout (integrator's slot array): {slot.tolist()}",
                 "# the sizes of the arrays the integrator passes (as data pointers)",
                 *(f"{k} = {v}" for k, v in sizes.items()), ""]
        body = "\n".join(self.lines).replace("wk", "s")
        if python:
            return "\n".join(head) + "\n" + body + "\n"
        for name, sig in _DECORATORS.items():
            body = re.sub(rf"@_hot\ndef {name}\(([^)]*)\):\n(    \"\"\"(?:.|\n)*?\"\"\"\n)?",
                          functools.partial(_pointer_function, name, sig, nrt), body)
        # a loop function calling another passes its pointers on
        body = re.sub(rf"(?<![\w.])({'|'.join(_DECORATORS)})\(([^)]*)\)",
                      lambda m: f"{m.group(1)}({', '.join(_pointer_argument(a) for a in m.group(2).split(', '))})",
                      body)
        return "\n".join(head) + "\n" + body + "\n"


def _pointer_argument(name: str) -> str:
    """A loop function's argument as it passes it to another: its pointer, if it is one."""
    return f"{name}_" if name in _POINTER_VIEWS else name


def _pointer_function(name: str, sig: str, nrt: str, match: re.Match) -> str:
    """The compiled header of loop function ``name``: its arrays arrive as data pointers
    (``y_``, ...) and are viewed with the module's sizes (:data:`_POINTER_VIEWS`)."""
    params = match.group(1).replace(" ", "").split(",")
    views = "".join(f"    {a} = view{len(_POINTER_VIEWS[a])}({a}_, {', '.join(_POINTER_VIEWS[a])})\n"
                    for a in params if a in _POINTER_VIEWS)
    return (f"@njit({sig}, cache=True, error_model=\"numpy\"{nrt})\n"
            f"def {name}({', '.join(_pointer_argument(a) for a in params)}):\n"
            + (match.group(2) or "") + views)



def _slot_functions(w: _Writer, slots, aliases, el_args, mem_lo, mem_hi, z_lo, z_hi) -> None:
    """slot_switch, slot_surface, slot_latch, slot_start: per-slot dispatch on a small int."""
    switch = ["@_hot", "def slot_switch(i, j, mode, p):"]
    surface = ["@_hot", "def slot_surface(i, j, mode, mems, y, v, vd, p):"]
    latch = ["@_hot", "def slot_latch(i, j, mode, mems, y, v, vd, p):"]
    start = ["@_hot", "def slot_start(i, v, vd, mems, p):"]
    for i, slot in enumerate(slots):
        el, alias, args = slot.element, aliases[i], el_args[i]
        mem = f"mems[{mem_lo[i]}:{mem_hi[i]}]"
        z = f"y[{z_lo[i]}:{z_hi[i]}]"
        if el.guard_count():
            switch.append(f"    if i == {i}:\n        return "
                          + w.method(el, alias, "switch", ["mode", "j"], args))
            surface.append(f"    if i == {i}:\n        return "
                           + w.method(el, alias, "surface", ["mode", "j", mem, z, "v", "vd"], args))
        if el.has_memory and el.declares("latch"):
            latch.append(f"    if i == {i}:\n        "
                         + w.method(el, alias, "latch", ["mode", "j", mem, z, "v", "vd"], args))
        start.append(f"    if i == {i}:")
        start.append(f"        for k in range({mem_lo[i]}, {mem_hi[i]}):\n            mems[k] = 0.0")
        if el.declares("start"):
            start.append("        return " + w.method(el, alias, "start", ["v", "vd", mem], args))
        else:
            start.append("        return 0")
    switch.append("    return 0, mode, False")
    surface.append("    return 0.0")
    latch.append("    return")
    start.append("    return 0")
    for block in (switch, surface, latch, start):
        w.emit("\n".join(block) + "\n\n")


def _sample_function(w: _Writer, loop, iu: int, c0: int, nc: int, nu: int, prepare: str,
                     meas: str, nm: int = 0) -> int:
    """loop_sample: the time events of a sampled controller at an instant (``ev``: 1 a delayed
    u arrives, 2 a sample: the states it advanced to last time are taken, the measurement
    formed by ``prepare`` into ``meas``, u computed and the states advanced by the step map);
    nothing for other loops. Returns the width of the work rows the step map needs."""
    if getattr(loop, "sampling", None) is None:
        w.emit("@_hot\ndef loop_sample(t, ev, y, p, wk):\n    return\n\n\n")
        return 0
    form = loop.discrete.form
    step, offset = w.step_map(form)
    nxt = iu + nu
    out = nxt + nc if loop.sampling.delay > 0.0 else iu
    w.emit(f"""{step}

@_hot
def loop_sample(t, ev, y, p, wk):
    \"\"\"A sampled controller's time events at t (ev: 1 a delayed u arrives, 2 a sample).\"\"\"
    if ev & 1:
        for k in range({nu}):
            y[{iu} + k] = y[{nxt + nc} + k]
    if ev & 2:
        for k in range({nc}):
            y[{c0} + k] = y[{nxt} + k]
{prepare}        D_step(y[{nxt}:{nxt + nc}], {meas}, t, p[{offset}:{offset + form.n_params}], wk[R_DW, 0:{max(form.n_work, 1)}], wk[R_DU, 0:{nu}])
        for k in range({nu}):
            y[{out} + k] = wk[R_DU, k]


""")
    return max(form.n_work, nu + nm, 1)


def _generate_oscillator(loop: ClosedLoop, w: "_Writer") -> LoopCode:
    """The loop functions of an oscillator-family loop (plant with slots, scalar u, x = [x1, x2])."""
    plant, ctrl, cmd, robust = loop.plant, loop.controller, loop.command, loop.robust
    npl, nc = len(plant.state_names), len(ctrl.state_names)
    slots, all_slots = plant.slots, loop.slots
    nps, ns = len(slots), len(all_slots)
    plant_args = w.part(plant, "P0", "plant")
    subs = plant.subparts()
    sub_args = [w.part(sp, f"S{k}", f"plant.sub{k}") for k, sp in enumerate(subs)]
    el_args = [w.part(s.element, f"P{2 + i}", s.name) for i, s in enumerate(slots)]
    ctrl_args = w.part(ctrl, "P1", "controller")
    cmd_args = w.part(cmd, "C0", "command")
    robust_args = w.part(robust, "R0", "robust") if robust is not None else []
    noise, dist = loop.noise, loop.disturbance
    # one alias per gate class: the gates of a law share their compiled methods
    gate_alias = {type(s.element): f"G{k}" for k, s in enumerate(loop.gate_slots)}
    aliases = [f"P{2 + i}" for i in range(nps)] + [gate_alias[type(s.element)] for s in loop.gate_slots]
    el_args += [w.part(s.element, aliases[nps + k], s.name) for k, s in enumerate(loop.gate_slots)]
    c0, c1 = npl, npl + nc
    z_lo, z_hi, k = [], [], c1
    for s in all_slots:
        z_lo.append(k)
        k += len(s.element.state_names())
        z_hi.append(k)
    sampled = loop.sampling is not None
    iu = k  # a sampled controller's held u, then its next states, then a delayed u
    ny = k + len(loop.sample_state_names)
    mem_lo, mem_hi, m = [], [], 0
    for s in all_slots:
        mem_lo.append(m)
        m += s.element.memory_size()
        mem_hi.append(m)
    fixed_names = tuple(getattr(ctrl, "fixed_names", ()))
    columns = (tuple(loop.state_names) + ("r_des", "rdot_des", "x1", "x2", "u") + fixed_names
               + tuple(plant.extra_names) + (("d",) if loop.disturbance is not None else ()))
    noise_args = w.part(noise, "N0", "noise") if noise is not None else []
    dist_args = w.part(dist, "D0", "disturbance") if dist is not None else []
    yp, cs = f"y[0:{npl}]", f"y[{c0}:{c1}]"
    # the error and its rate as the controller measures them (with the noise, rows R_Y, R_Z)
    x, xd = ("wk[R_Y, 0:2]", "wk[R_Z, 0:2]") if noise is not None else ("wk[R_X, 0:2]", "wk[R_XD, 0:2]")
    sig = lambda part, alias, args, k, ch, nch: w.method(  # noqa: E731
        part, alias, "level", ["t", str(k), str(ch), str(nch)], args)
    measured = (f"    xm = wk[R_Y]\n    xm[0] = x[0] + {sig(noise, 'N0', noise_args, 0, 0, 2)}\n"
                f"    xm[1] = x[1] + {sig(noise, 'N0', noise_args, 0, 1, 2)}\n") if noise is not None else ""
    measured_rate = (f"    xdm = wk[R_Z]\n    xdm[0] = xd[0] + {sig(noise, 'N0', noise_args, 1, 0, 2)}\n"
                     f"    xdm[1] = xd[1] + {sig(noise, 'N0', noise_args, 1, 1, 2)}\n") if noise is not None else ""
    matched = dist is not None and loop.disturbance_enters == "input"
    plant_u = "u + " + sig(dist, "D0", dist_args, 0, 0, 1) if matched else "u"
    plant_udot = " + " + sig(dist, "D0", dist_args, 1, 0, 1) if matched else ""
    state_dist = (f"    dy[{plant.state_names.index(loop.disturbance_enters)}] += "
                  + sig(dist, "D0", dist_args, 0, 0, 1) + "\n") if dist is not None and not matched else ""
    v, vd = f"wk[R_V, 0:{len(slots)}]", f"wk[R_VD, 0:{len(slots)}]"
    nr = nps + len(loop.robust_slots)  # the robust law's gates are slots nps..nr-1
    gate_values = (f"    {w.method(robust, 'R0', 'values', [x, cs, f'wk[R_V, {nps}:{nr}]'], robust_args)}\n"
                   if loop.robust_slots else "")
    if loop.hold_when_saturated and not sampled:
        hold = loop.gate_slots[-1].element
        gate_values += (f"    wk[R_V, {ns - 1}] = "
                        + w.method(hold, aliases[-1], "signal", ["u"], el_args[-1]) + "\n")
    lvl = lambda order: w.method(cmd, "C0", "level", ["t", str(order)], cmd_args)  # noqa: E731
    control = f"y[{iu}]" if sampled else w.method(ctrl, "P1", "feedback", [x, cs], ctrl_args)
    w.emit(f"""@_wrap
def loop_error(t, y, p, wk):
    \"\"\"The command (wk[R_RD]) and the error x (wk[R_X]; as the controller measures it,
    with its noise, {x}).\"\"\"
    rd = wk[R_RD]
    rd[0] = {lvl(0)}
    rd[1] = {lvl(1)}
    rd[2] = {lvl(2)}
    x = wk[R_X]
    x[0] = y[0] - rd[0]
    x[1] = y[1] - rd[1]
{measured}

@_hot
def loop_values(t, y, modes, mems, p, wk):
    \"\"\"Command, error, control and the slots' inputs (wk[R_RD], wk[R_X], wk[R_U], wk[R_V]);
    returns the plant's input (wk[R_U, 1]: u plus a matched disturbance).\"\"\"
    loop_error(t, y, p, wk)
    u = {control}
    wk[R_U, 0] = u
    wk[R_U, 1] = {plant_u}
    {w.method(plant, "P0", "inputs", [yp, "wk[R_U, 1]", v], plant_args)}
{gate_values}    return wk[R_U, 1]


""")
    outs = [f"    wk[R_W, {i}] = " + w.method(s.element, aliases[i], "map",
                                             [f"modes[{i}]", f"mems[{mem_lo[i]}:{mem_hi[i]}]",
                                              f"y[{z_lo[i]}:{z_hi[i]}]", f"wk[R_V, {i}]"], el_args[i])
            for i, s in enumerate(all_slots)]
    auxs = [f"    wk[R_AUX, {k}] = " + w.method(sp, f"S{k}", "law", [yp], sub_args[k])
            for k, sp in enumerate(subs)]
    dc = f"dy[{c0}:{c1}]"
    if sampled:  # the controller's states and its own are constant between instants
        adapt = f"    dy[{c0}:{c1}][:] = 0.0\n    dy[{iu}:{ny}][:] = 0.0"
    else:
        adapt = _adaptation(w, loop, w.method(ctrl, "P1", "adapt", [x, cs, dc], ctrl_args), x, cs, dc,
                            f"wk[R_VD, {nps}:{nr}]", f"wk[R_W, {nps}:{nr}]", f"wk[R_W, {ns - 1}]",
                            robust_args) if nc else ""
    rates = [w.method(s.element, f"P{2 + i}", "rates",
                      [f"modes[{i}]", f"mems[{mem_lo[i]}:{mem_hi[i]}]", f"y[{z_lo[i]}:{z_hi[i]}]",
                       f"wk[R_V, {i}]", f"wk[R_VD, {i}]", f"dy[{z_lo[i]}:{z_hi[i]}]"], el_args[i])
             for i, s in enumerate(slots) if s.element.state_names()]
    input_rates = f"""    xd = wk[R_XD]
    xd[0] = dy[0] - wk[R_RD, 1]
    xd[1] = dy[1] - wk[R_RD, 2]
{measured_rate}    udot = {"0.0" if sampled else w.method(ctrl, "P1", "feedback_rate", [x, xd, cs, f"dy[{c0}:{c1}]"], ctrl_args)}{plant_udot}
    {w.method(plant, "P0", "input_rates", [yp, f"dy[0:{npl}]", "wk[R_U, 1]", "udot", vd], plant_args)}"""
    w.emit(f"""@_hot
def loop_eval(t, y, modes, mems, p, ad, dy, wk):
    \"\"\"dy/dt at (t, y) in the discrete state (modes, mems).\"\"\"
    u = loop_values(t, y, modes, mems, p, wk)
{chr(10).join(outs) or "    pass"}
{chr(10).join(auxs)}
    {w.method(plant, "P0", "field", [yp, "u", f"wk[R_W, 0:{len(slots)}]", f"wk[R_AUX, 0:{len(subs)}]", f"dy[0:{npl}]"], plant_args)}
{state_dist}{adapt}
""" + ((input_rates + "\n" + "\n".join("    " + r for r in rates) + "\n") if rates else "") + """

@_hot
def loop_inputs(t, y, modes, mems, p, ad, dy, wk):
    \"\"\"The slots' inputs (wk[R_V]) and their rates along the flow (wk[R_VD]); dy as loop_eval.\"\"\"
    loop_eval(t, y, modes, mems, p, ad, dy, wk)
""" + input_rates + "\n\n\n")
    n_fixed = len(fixed_names)
    fixed = (f"    {w.method(ctrl, 'P1', 'fixed', [f'row[{ny + 5}:{ny + 5 + n_fixed}]'], ctrl_args)}\n"
             if n_fixed else "")
    ex0 = ny + 5 + n_fixed
    dist_column = (f"    row[{len(columns) - 1}] = " + sig(dist, "D0", dist_args, 0, 0, 1) + "\n"
                   if dist is not None else "")
    w.emit(f"""@_hot
def loop_record(t, y, modes, mems, p, ad, dy, wk, row):
    \"\"\"One output row; returns (max |x|, |x1|, |x2|, |u|). Only the outputs are evaluated
    (the command, the error, u, the slots' outputs, the sub-parts), not the field.\"\"\"
    u = loop_values(t, y, modes, mems, p, wk)
{chr(10).join(outs)}
{chr(10).join(auxs)}
    for k in range({ny}):
        row[k] = y[k]
    row[{ny}] = wk[R_RD, 0]
    row[{ny + 1}] = wk[R_RD, 1]
    row[{ny + 2}] = wk[R_X, 0]
    row[{ny + 3}] = wk[R_X, 1]
    row[{ny + 4}] = wk[R_U, 0]
{fixed}    {w.method(plant, "P0", "extras", [yp, "wk[R_U, 1]", f"wk[R_W, 0:{len(slots)}]", f"wk[R_AUX, 0:{len(subs)}]", f"row[{ex0}:{ex0 + len(plant.extra_names)}]"], plant_args)}
{dist_column}
    a = abs(wk[R_X, 0])
    b = abs(wk[R_X, 1])
    return max(a, b), a, b, abs(wk[R_U, 0])


""")
    _slot_functions(w, all_slots, aliases, el_args, mem_lo, mem_hi, z_lo, z_hi)
    n_work = _sample_function(w, loop, iu, c0, nc, 1, "        loop_error(t, y, p, wk)\n", x)
    gain_lo = c0 if nc else ny + 5  # the adaptive gains' states, or a fixed law's K columns
    gain_hi = gain_lo + (ctrl.n if nc else n_fixed - 1)
    slot = _slot_array(ny, all_slots, mem_hi[-1] if all_slots else 0, len(columns),
                       [npl, len(subs), 3, n_work], gain_lo, gain_hi)
    return LoopCode(w.source(slot, columns, ny), w.source(slot, columns, ny, python=True), columns,
                    w.offset, slot)


def _generate_statespace(loop: StateSpaceLoop, w: "_Writer") -> LoopCode:
    """The loop functions of a state-space plant under Theorem 1's law (its slots: the robust
    law's gates, if any)."""
    plant, ctrl, cmd = loop.plant, loop.controller, loop.command
    npl, nc = len(plant.state_names), len(ctrl.state_names)
    nu, ny_, nz = ctrl.nu, ctrl.ny, ctrl.nz
    x, rd, yv, zv, uv = f"y[0:{npl}]", f"rd[0:{npl}]", f"wk[R_Y, 0:{ny_}]", f"wk[R_Z, 0:{nz}]", f"wk[R_U, 0:{nu}]"
    noise, dist = loop.noise, loop.disturbance
    matched = dist is not None and loop.disturbance_enters == "input"
    xm = f"wk[R_X, 0:{npl}]" if noise is not None else x  # the state as the controller measures it
    up = f"wk[R_AUX, 0:{nu}]" if matched else uv  # the plant's input: u plus a matched disturbance
    if isinstance(plant, CallablePlant):
        field_code, measure = _callable_plant(w, plant, x, up, npl, ny_, nz)
    elif type(plant).__dict__.get("field") and type(plant).__dict__.get("measure"):
        plant_args = w.part(plant, "P0", "plant")
        field_code = w.method(plant, "P0", "field", ["t", x, up, f"dy[0:{npl}]"], plant_args)
        measure = lambda state: w.method(plant, "P0", "measure", ["t", state, rd, yv, zv], plant_args)  # noqa: E731
    else:
        raise SimulationError(f"the fast engine cannot compile the plant {type(plant).__name__}: "
                              "it runs declared plants (see docs/extending.md) and CallablePlant "
                              "with numba.njit functions; use engine='reference'")
    ctrl_args = w.part(ctrl, "P1", "controller")
    cmd_args = w.part(cmd, "C0", "command")
    robust, gates = loop.robust, loop.slots
    ng = len(gates)
    robust_args = w.part(robust, "R0", "robust") if robust is not None else []
    gate_alias = {type(s.element): f"G{k}" for k, s in enumerate(gates)}
    aliases = [gate_alias[type(s.element)] for s in gates]
    el_args = [w.part(s.element, aliases[k], s.name) for k, s in enumerate(gates)]
    noise_args = w.part(noise, "N0", "noise") if noise is not None else []
    dist_args = w.part(dist, "D0", "disturbance") if dist is not None else []
    sig = lambda part, alias, args, ch, nch: w.method(  # noqa: E731
        part, alias, "level", ["t", "0", str(ch), str(nch)], args)
    noisy = "".join(f"    wk[R_X, {k}] = y[{k}] + {sig(noise, 'N0', noise_args, k, npl)}\n"
                    for k in range(npl)) if noise is not None else ""
    plant_input = (f"    for k in range({nu}):\n        wk[R_AUX, k] = wk[R_U, k] + "
                   f"{sig(dist, 'D0', dist_args, 0, 1)}\n") if matched else ""
    state_dist = (f"    dy[{plant.state_names.index(loop.disturbance_enters)}] += "
                  f"{sig(dist, 'D0', dist_args, 0, 1)}\n") if dist is not None and not matched else ""
    true_measure = f"    rd = wk[R_RD]\n    {measure(x)}\n" if noise is not None else ""
    nrd = max(2, npl)
    c0, c1 = npl, npl + nc
    cs = f"y[{c0}:{c1}]"
    sampled = loop.sampling is not None
    iu = npl + nc  # a sampled controller's held u, then its next states, then a delayed u
    ny = iu + len(loop.sample_state_names)  # gates have no internal states
    gate_values = (f"    {w.method(robust, 'R0', 'values', [zv, cs, f'wk[R_V, 0:{ng}]'], robust_args)}\n"
                   if gates else "")
    gate_outputs = "".join(
        f"    wk[R_W, {i}] = " + w.method(s.element, aliases[i], "map",
                                             [f"modes[{i}]", f"mems[{i}:{i + 1}]", f"y[{ny}:{ny}]",
                                              f"wk[R_V, {i}]"], el_args[i]) + "\n"
        for i, s in enumerate(gates))
    dc = f"dy[{c0}:{c1}]"
    if sampled:  # the controller's states and its own are constant between instants
        adapt = f"    dy[{c0}:{c1}][:] = 0.0\n    dy[{iu}:{ny}][:] = 0.0"
        control = f"for k in range({nu}):\n        wk[R_U, k] = y[{iu} + k]"
    else:
        adapt = _adaptation(w, loop, w.method(ctrl, "P1", "adapt", [yv, zv, cs, dc], ctrl_args), zv,
                            cs, dc, f"wk[R_VD, 0:{ng}]", f"wk[R_W, 0:{ng}]", "", robust_args)
        control = w.method(ctrl, "P1", "feedback", [yv, cs, uv], ctrl_args)
    dist_column = (f"    row[{ny + (2 if plant.state_names[0] == 'r' else 0) + ny_ + nu}] = "
                   f"{sig(dist, 'D0', dist_args, 0, 1)}\n") if dist is not None else ""
    following = plant.state_names[0] == "r"
    meas = tuple(f"x{i + 1}" for i in range(ny_)) if following else tuple(f"y{i + 1}" for i in range(ny_))
    columns = (tuple(loop.state_names) + (("r_des", "rdot_des") if following else ()) + meas
               + (("u",) if nu == 1 else tuple(f"u{i + 1}" for i in range(nu)))
               + (("d",) if dist is not None else ()))
    levels = "\n".join(f"    rd[{k}] = " + w.method(cmd, "C0", "level", ["t", str(k)], cmd_args)
                       for k in range(nrd))
    w.emit(f"""@_wrap
def loop_measure(t, y, p, wk):
    \"\"\"Command derivatives, y and z as the controller measures them (wk[R_RD], wk[R_Y],
    wk[R_Z]).\"\"\"
    rd = wk[R_RD]
{levels}
{noisy}    {measure(xm)}


@_hot
def loop_values(t, y, modes, mems, p, wk):
    \"\"\"Command derivatives, y, z and u (wk[R_RD], wk[R_Y], wk[R_Z], wk[R_U]).\"\"\"
    loop_measure(t, y, p, wk)
    {control}
{gate_values}    return wk[R_U, 0]


@_hot
def loop_eval(t, y, modes, mems, p, ad, dy, wk):
    \"\"\"dy/dt at (t, y).\"\"\"
    loop_values(t, y, modes, mems, p, wk)
{plant_input}    {field_code}
{state_dist}{gate_outputs}{adapt}


@_hot
def loop_inputs(t, y, modes, mems, p, ad, dy, wk):
    loop_eval(t, y, modes, mems, p, ad, dy, wk)


@_hot
def loop_record(t, y, modes, mems, p, ad, dy, wk, row):
    \"\"\"One output row; returns (max |z|, |z1|, |z2| (nan if none), max |u|). Only the
    outputs are evaluated (command, y, z, u), not the field; y and z are the true ones.\"\"\"
    loop_values(t, y, modes, mems, p, wk)
{true_measure}    for k in range({ny}):
        row[k] = y[k]
    col = {ny}
""" + ("""    row[col] = wk[R_RD, 0]
    row[col + 1] = wk[R_RD, 1]
    col += 2
""" if following else "") + f"""    for k in range({ny_}):
        row[col + k] = wk[R_Y, k]
    col += {ny_}
    umax = 0.0
    for k in range({nu}):
        row[col + k] = wk[R_U, k]
        umax = max(umax, abs(wk[R_U, k]))
    err = 0.0
    for k in range({nz}):
        err = max(err, abs(wk[R_Z, k]))
{dist_column}    return err, abs(wk[R_Z, 0]), {"abs(wk[R_Z, 1])" if nz > 1 else "np.nan"}, umax


""")
    _slot_functions(w, gates, aliases, el_args, list(range(ng)), list(range(1, ng + 1)),
                    [ny] * ng, [ny] * ng)
    shared = sampled and loop.discrete.form.shared
    nm = loop.discrete.form.nm if sampled else 0
    copy = "" if shared else (f"        for k in range({ny_}):\n            wk[R_DU, {nu} + k] = wk[R_Y, k]\n"
                              f"        for k in range({nz}):\n            wk[R_DU, {nu + ny_} + k] = wk[R_Z, k]\n")
    n_work = _sample_function(w, loop, iu, c0, nc, nu, "        loop_measure(t, y, p, wk)\n" + copy,
                              yv if shared else f"wk[R_DU, {nu}:{nu + nm}]", nm)
    slot = _slot_array(ny, gates, ng, len(columns), [npl, nu, ny_, nz, nrd, n_work], c0, c0 + nu * ny_)
    return LoopCode(w.source(slot, columns, ny), w.source(slot, columns, ny, python=True), columns,
                    w.offset, slot)


def _callable_plant(w: "_Writer", plant: CallablePlant, x: str, uv: str, npl: int, ny: int,
                    nz: int):
    """The field code of a plant given as numba-compiled functions (python-control's
    ``f(t, x, u, params)``, params as the array of the dict's values), and a function giving its
    measure code for a state expression."""
    if not plant.compiled:
        raise SimulationError("the fast engine runs a CallablePlant only when f (and output, "
                              "performance) are numba.njit functions; use engine='reference'")
    plant.derivative(0.0, np.zeros(npl), np.zeros(plant.nu))  # checks the size of f's result
    params = w.values(plant, plant.packed().size, "plant.params")
    w.nrt = True  # the user's functions return new arrays
    field = (f"dx = {w.function(plant.f, 'F0')}(t, {x}, {uv}, {params})\n"
             f"    for k in range({npl}):\n        dy[k] = dx[k]")
    names = {alias: w.function(fn, alias) for fn, alias in ((plant.output, "F1"), (plant.performance, "F2"))
             if fn is not None}

    def measure(state: str) -> str:
        code = []
        for alias, row, size in (("F1", "R_Y", ny), ("F2", "R_Z", nz)):
            if alias not in names:
                code.append(f"for k in range({size}):\n        wk[{row}, k] = {state}[k]")
            else:
                code.append(f"got = {names[alias]}(t, {state}, {params})\n"
                            f"    for k in range({size}):\n        wk[{row}, k] = got[k]")
        return "\n    ".join(code)
    return field, measure


def _adaptation(w: "_Writer", loop, adapt_call: str, e: str, cs: str, dc: str, vd_gates: str,
                w_gates: str, w_hold: str, robust_args: list[str]) -> str:
    """The adaptive update into ``dc``: the controller's law, then the robust law's gate rates
    and modification, then the hold gate's factor; zero while adaptation is off."""
    robust = loop.robust
    lines = ["    if ad:", f"        {adapt_call}"]
    if loop.robust_slots and robust.declares("rates"):
        lines.append(f"        {w.method(robust, 'R0', 'rates', [e, cs, dc, vd_gates], robust_args)}")
    if robust is not None:
        lines.append(f"        {w.method(robust, 'R0', 'modify', [e, cs, dc, w_gates], robust_args)}")
    if getattr(loop, "hold_when_saturated", False):
        lines += [f"        for k in range({dc}.shape[0]):", f"            {dc}[k] *= {w_hold}"]
    lines += ["    else:", f"        {dc}[:] = 0.0"]
    if loop.robust_slots:
        lines.append(f"        {vd_gates}[:] = 0.0")
    return "\n".join(lines)


def _slot_array(ny: int, slots, nmem: int, ncol: int, sizes: list[int], gain_lo: int,
                gain_hi: int) -> np.ndarray:
    """The integrator's ``slot`` array: the loop's sizes (row 0) and its slots' flags."""
    out = np.zeros((1 + len(slots), C.N_SLOTCOL), dtype=np.int64)
    meta = out[0]
    meta[C.META_NSLOT] = len(slots)
    meta[C.META_NMEM] = nmem
    meta[C.META_NCOL] = ncol
    meta[C.META_MAX_EV] = sum(max(s.element.guard_count(), 2) for s in slots) + 1
    meta[C.META_GAIN_LO] = gain_lo
    meta[C.META_GAIN_HI] = gain_hi
    meta[C.META_WIDTH] = max([ny, ncol, nmem + 1, len(slots) + 1, *sizes]) + 1
    lo = 0
    for i, s in enumerate(slots):
        el, row = s.element, out[1 + i]
        row[C.SL_SLIDES] = el.slides
        row[C.SL_RATE] = el.uses_rate
        row[C.SL_MEMORY] = el.has_memory
        row[C.SL_NGUARDS] = el.guard_count()
        row[C.SL_PROVISIONAL] = el.provisional_mode()
        row[C.SL_MEM_LO] = lo
        lo += el.memory_size()
        row[C.SL_MEM_HI] = lo
    return out


def parts_of(loop) -> list:
    """The loop's parts in the order of its parameter vector (the one place that order is
    written: the generators lay their parts out in it, checked by :func:`generate`)."""
    if isinstance(loop, ClosedLoop):
        return [loop.plant, *loop.plant.subparts(), *(s.element for s in loop.plant.slots),
                loop.controller, loop.command, *([loop.robust] if loop.robust is not None else []),
                *(s.element for s in loop.gate_slots),
                *(part for part in (loop.noise, loop.disturbance) if part is not None)]
    if isinstance(loop, StateSpaceLoop):
        return [loop.plant, loop.controller, loop.command,
                *([loop.robust] if loop.robust is not None else []), *(s.element for s in loop.slots),
                *(part for part in (loop.noise, loop.disturbance) if part is not None)]
    return []


def structure_of(loop) -> tuple:
    """What the generated code of ``loop`` depends on: its kind and its parts' structures."""
    parts = parts_of(loop)
    if isinstance(loop, ClosedLoop):
        extra = tuple((s.element.state_names(), s.element.memory_size(), s.element.guard_count(),
                       s.element.provisional_mode()) for s in loop.slots) + (loop.disturbance_enters,)
        if loop.sampling is not None:  # the held states and the step map's text
            extra += (loop.sample_state_names, loop.discrete.form.source)
    elif isinstance(loop, StateSpaceLoop):
        extra = (tuple(loop.plant.state_names), loop.controller.nu, loop.controller.ny,
                 loop.controller.nz, loop.disturbance_enters)
        if loop.sampling is not None:  # the held states and the step map's text
            extra += (loop.sample_state_names, loop.discrete.form.source)
    else:
        return (type(loop).__qualname__, id(loop))
    return (type(loop).__qualname__, tuple(p.structure() for p in parts), extra)


def generate(loop) -> LoopCode:
    """The generated code of ``loop``'s structure (made once per structure and process).

    Raises
    ------
    SimulationError
        For a loop or part the compiled engine cannot build (naming it and pointing to
        ``engine='reference'``).
    TypeError
        For a declaration whose methods do not match its parameters (naming the part).
    """
    key = structure_of(loop)
    if key not in _GENERATED:
        _GENERATED[key] = _generate(loop)
    return _GENERATED[key]


def _generate(loop) -> LoopCode:
    if isinstance(loop, (ClosedLoop, StateSpaceLoop)):
        writer = _Writer()
        make = _generate_oscillator if isinstance(loop, ClosedLoop) else _generate_statespace
        code = make(loop, writer)
        if [id(p) for p in writer.order] != [id(p) for p in parts_of(loop)]:
            raise RuntimeError("codegen laid the parts out in another order than parts_of")
        return code
    raise SimulationError(f"the fast engine cannot compile a {type(loop).__name__}; "
                          "use engine='reference'")


def packed_parameters(loop) -> np.ndarray:
    """The per-segment parameter vector of ``loop``, in the order :func:`generate` lays out
    (a sampled controller's step-map vector last)."""
    sampled = [loop.discrete.vector] if getattr(loop, "sampling", None) is not None else []
    return np.concatenate([part.packed() for part in parts_of(loop)] + sampled)

"""One description of a closed loop: the text of its loop functions, made from the parts'
declarations, which both engines run.

A loop's *structure* is which parts it is made of (their classes) and the sizes of their array
parameters; its parameter *values* are data. For each structure :func:`generate` writes the
text of a Python module that

1. takes every part class of the loop and wraps its declared static methods;
2. lays out the loop in one place: the offset of every part's parameters in the per-segment
   parameter vector ``p`` (from :meth:`oscadapt.parts.Part.param_layout`, in the order of
   :func:`parts_of`), the offsets of the plant, controller and element states in ``y``, of each
   slot's memory in ``mems``, the output columns and the work rows (:mod:`oscadapt.sim.codes`);
3. defines the loop functions (``loop_eval``, ``loop_values``, ``loop_inputs``,
   ``loop_record``, ``slot_switch``, ``slot_surface``, ``slot_latch``, ``slot_start``,
   ``loop_sample``): the command, the error and its noise, the control, the disturbance, the
   slots' inputs and outputs, the robust law's gates and the input rates, calling the declared
   methods with their parameters sliced out of ``p``.

The text comes in two flavours of the same body. :attr:`LoopCode.source` is compiled by the
fast engine (:mod:`oscadapt.sim.fast.codegen`: its functions take their arrays as data
pointers, viewed with the loop's sizes); :class:`PlainLoop` runs it as plain Python (what
the reference engine evaluates). So the loop's wiring is written once, here, for both
engines. This module does not import numba.
"""

from __future__ import annotations

import functools
import re
import sys
import threading
import types
from dataclasses import dataclass, field

import numpy as np

from ..errors import SimulationError
from ..parts import Part, declared_arity
from ..plants.statespace import CallablePlant
from . import codes as C
from .closedloop import ClosedLoop
from .sampling import event_bits
from .statespace import StateSpaceLoop

#: The work rows the generated functions use (:mod:`oscadapt.sim.codes`).
_WORK_ROWS = ("R_V", "R_VD", "R_W", "R_AUX", "R_X", "R_XD", "R_U", "R_RD", "R_Y", "R_Z", "R_DW", "R_DU")
#: Each loop function and the name of its signature in :mod:`oscadapt.sim.fast.kernel`, in the
#: order of the integrator's ``fns`` tuple.
DECORATORS = {"loop_eval": "SIG_EVAL", "loop_values": "SIG_VALUES", "loop_inputs": "SIG_INPUTS",
              "loop_record": "SIG_RECORD", "slot_switch": "SIG_SWITCH",
              "slot_surface": "SIG_SURFACE", "slot_latch": "SIG_LATCH", "slot_start": "SIG_START",
              "loop_sample": "SIG_SAMPLE"}
_SIGNATURE_NAMES = tuple(DECORATORS.values())
#: The shape of each array the integrator passes to the loop functions as a data pointer (the
#: generated module's constants), by parameter name.
_POINTER_VIEWS = {"y": ("NY",), "dy": ("NY",), "modes": ("NMODES",), "mems": ("NMEMS",),
                  "p": ("NP",), "s": ("N_ROWS", "WIDTH"), "row": ("WIDTH",)}
_GENERATED: dict[tuple, "LoopCode"] = {}


@dataclass(frozen=True, eq=False)
class LoopCode:
    """The generated module of one loop structure and how to read its arrays.

    Attributes
    ----------
    source
        The loop functions as the fast engine compiles them.
    python_source
        The same functions as plain Python (:attr:`python_code`), without imports: the
        classes and functions they call are :attr:`objects`.
    columns
        The names of the output columns ``out[..., k]``.
    n_params
        The length of the per-segment parameter vector.
    slot
        The integrator's slot array: the loop's sizes (row 0) and its slots' flags.
    measured
        Where the loop functions leave what the controller measures: (work row, size) pairs
        (the error with its noise; or y and z of a state-space plant).
    objects
        The generated text's names of the part classes and user functions it calls.
    refused
        Why the fast engine cannot compile this loop (None: it can).
    """

    source: str
    python_source: str
    columns: tuple[str, ...]
    n_params: int
    slot: np.ndarray
    measured: tuple[tuple[int, int], ...]
    objects: dict = field(repr=False)
    refused: str | None = None

    @functools.cached_property
    def python_code(self) -> tuple[types.CodeType, dict[str, tuple]]:
        """The loop functions as plain Python (:class:`PlainLoop` runs them): the same body
        as :attr:`source`, with the declared methods called as Python and the arrays passed as
        arrays, not as pointers, compiled to byte code once per structure and process; and
        the names it gives the constant slices of its arrays and the parameters' entries
        (:func:`_framed`)."""
        text, names = _framed(self.python_source)
        return compile(text, "<generated loop functions>", "exec"), names


#: The constant indexing in the plain-Python loop functions that :func:`_framed` names: a
#: slice of an array the engine passes (``y[0:2]``), a parameter (``p[12]``), a work row, a
#: slice of it or an entry of it (``s[R_X]``, ``s[R_X, 0:2]``, ``s[R_U, 0]`` as ``_s_R_U[0]``).
_CONSTANT_INDEX = re.compile(r"(?<![\w.])(?:(p|y|dy|mems|row)\[(\d+):(\d+)\]|p\[(\d+)\]"
                             r"|s\[(R_\w+)(?:, (\d+)(?::(\d+))?)?\])")
#: The loop functions that take the arrays of a :class:`_Frame` (loop_sample, a sampled
#: controller's step map and the slots' functions are left as they are).
_FRAMED = ("loop_error", "loop_measure", "loop_values", "loop_eval", "loop_inputs", "loop_record")


def _framed(text: str) -> tuple[str, dict[str, tuple]]:
    """``text`` with the constant indexing of its :data:`_FRAMED` functions replaced by names
    (``y[0:2]`` by ``_y_0_2``), and for each name the array and the index it stands for.

    In plain Python numpy's indexing costs more than most declared methods' arithmetic; bound
    once per frame (the views of its arrays, the parameters' values), the names cost a global
    lookup."""
    names: dict[str, tuple] = {}

    def name(match: re.Match) -> str:
        array, lo, hi, k, row, row_lo, row_hi = match.groups()
        if array is not None:
            key, index = f"_{array}_{lo}_{hi}", (array, slice(int(lo), int(hi)))
        elif k is not None:
            key, index = f"_p_{k}", ("p", int(k))
        elif row_hi is not None:
            key, index = f"_s_{row}_{row_lo}_{row_hi}", ("s", (getattr(C, row), slice(int(row_lo), int(row_hi))))
        else:  # a work row, or an entry of it: of the row's view
            key, index = f"_s_{row}", ("s", getattr(C, row))
        names[key] = index
        return key if row_lo is None or row_hi is not None else f"{key}[{row_lo}]"

    framed = re.compile(rf"@_(?:hot|wrap)\ndef (?:{'|'.join(_FRAMED)})\(")
    parts = re.split(r"(?m)^(?=@_(?:hot|wrap)\ndef )", text)
    return "".join(_CONSTANT_INDEX.sub(name, part) if framed.match(part) else part
                   for part in parts), names


class _Frame:
    """One thread's arrays for a :class:`PlainLoop` and the loop functions bound to them:
    the engine's arrays are copied in and out, and every constant slice of them is a view
    made once."""

    def __init__(self, plain: "PlainLoop"):
        code = plain.code
        byte_code, names = code.python_code
        ny, width = plain.ny, plain.width
        self.y, self.dy, self.row = np.zeros(ny), np.zeros(ny), np.zeros(width)
        self.s = np.zeros((C.N_ROWS, width))
        self.modes = np.zeros(int(code.slot[0, C.META_NSLOT]) + 1, dtype=np.int64)
        self.mems = np.zeros(int(code.slot[0, C.META_NMEM]) + 1)
        self.key: tuple[list, list] = ([], [])
        arrays = {"p": plain.p, "y": self.y, "dy": self.dy, "mems": self.mems, "row": self.row, "s": self.s}
        namespace = dict(code.objects, _F_params=plain.plant_params)
        namespace.update((key, arrays[array][index]) for key, (array, index) in names.items())
        exec(byte_code, namespace)
        self.functions = types.SimpleNamespace(**namespace)


class PlainLoop:
    """A closed loop's generated functions (:func:`generate`) run as plain Python with its
    parameters: what the reference engine evaluates at every right-hand side, guard and
    sample.

    The discrete state arrives as the reference engine keeps it (per slot a mode and a memory
    value) and is laid out flat as the loop functions take it, once per change of it. Each
    thread has arrays of its own (a :class:`_Frame`), so a loop may be evaluated from several
    threads; what a call returns is a copy.
    """

    def __init__(self, loop):
        self.code = code = generate(loop)
        self.p = packed_parameters(loop)
        self.plant_params = getattr(loop.plant, "params", None)  # a CallablePlant's, as its f takes them
        self.ny = len(loop.state_names)
        self.width = int(code.slot[0, C.META_WIDTH])
        self._ns = len(loop.slots)
        self._nu = int(getattr(loop.controller, "nu", 1))
        self._adapting = bool(loop.adapting)
        self._names = code.columns[self.ny:]
        self._elements = tuple(s.element for s in loop.slots)
        self._memory_at = tuple((i, int(code.slot[1 + i, C.SL_MEM_LO]), int(code.slot[1 + i, C.SL_MEM_HI]))
                                for i in range(self._ns) if code.slot[1 + i, C.SL_MEM_HI] > code.slot[1 + i, C.SL_MEM_LO])
        self._local = threading.local()

    def _frame(self, y, modes=None, mems=None) -> _Frame:
        """This thread's frame with ``y`` and, unless None, the discrete state (per slot a mode
        and a memory value) copied in, the work rows cleared."""
        try:
            frame = self._local.frame
        except AttributeError:
            frame = self._local.frame = _Frame(self)
        frame.y[:] = y
        frame.s.fill(0.0)
        if modes is not None and (frame.key[0] != modes or frame.key[1] != mems):
            frame.key = (list(modes), list(mems))
            frame.modes.fill(0)
            frame.modes[:len(modes)] = modes
            frame.mems.fill(0.0)
            for i, lo, hi in self._memory_at:
                frame.mems[lo:hi] = self._elements[i].memory_array(mems[i])
        return frame

    def field(self, t, y, modes, mems) -> np.ndarray:
        """dy/dt at (t, y) in the discrete state (modes, mems)."""
        f = self._frame(y, modes, mems)
        f.dy.fill(0.0)
        f.functions.loop_eval(t, f.y, f.modes, f.mems, self.p, self._adapting, f.dy, f.s)
        return f.dy.copy()

    def evaluate(self, t, y, modes, mems, rates: bool):
        """(dy, u, v, w, vd) at (t, y) in the discrete state (modes, mems): the derivative,
        the control (an array of the loop's inputs), the slots' inputs and outputs, and the
        slots' input rates (those of the gates and of elements with states only, unless
        ``rates``)."""
        f = self._frame(y, modes, mems)
        f.dy.fill(0.0)
        call = f.functions.loop_inputs if rates else f.functions.loop_eval
        call(t, f.y, f.modes, f.mems, self.p, self._adapting, f.dy, f.s)
        ns, s = self._ns, f.s
        return (f.dy.copy(), s[C.R_U, :self._nu].copy(), s[C.R_V, :ns].copy(), s[C.R_W, :ns].copy(),
                s[C.R_VD, :ns].copy())

    def slot_inputs(self, t, y, modes, mems) -> tuple[list[float], list[float]]:
        """The slots' inputs and their rates along the flow at (t, y) in the discrete state."""
        f = self._frame(y, modes, mems)
        f.dy.fill(0.0)
        f.functions.loop_inputs(t, f.y, f.modes, f.mems, self.p, self._adapting, f.dy, f.s)
        return f.s[C.R_V, :self._ns].tolist(), f.s[C.R_VD, :self._ns].tolist()

    def values(self, t, y) -> list[float]:
        """The slots' inputs at (t, y) (they do not depend on the discrete state)."""
        f = self._frame(y)
        f.functions.loop_values(t, f.y, f.modes, f.mems, self.p, f.s)
        return f.s[C.R_V, :self._ns].tolist()

    def measured(self, t, y) -> list[np.ndarray]:
        """What the controller measures at (t, y): the error with its noise (the oscillator
        family), or y and z (a state-space plant)."""
        f = self._frame(y)
        measure = getattr(f.functions, "loop_measure", None) or f.functions.loop_error
        measure(t, f.y, self.p, f.s)
        return [f.s[row, :size].copy() for row, size in self.code.measured]

    def at_event(self, t, y, events: tuple[str, ...]) -> np.ndarray:
        """The state just after a sampled controller's time ``events`` at t (a copy of ``y``)."""
        f = self._frame(y)
        f.functions.loop_sample(t, event_bits(events), f.y, self.p, f.s)
        return f.y.copy()

    def outputs(self, t, y, modes, mems) -> dict[str, float]:
        """The named signals of one output sample (besides the states)."""
        f = self._frame(y, modes, mems)
        f.row.fill(0.0)
        f.functions.loop_record(t, f.y, f.modes, f.mems, self.p, self._adapting, f.dy, f.s, f.row)
        return dict(zip(self._names, f.row[self.ny:self.ny + len(self._names)].tolist()))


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
        self.objects: dict[str, object] = {}  # the names of the classes and functions called
        self.refused: str | None = None  # why the fast engine cannot compile the loop
        self.measured: tuple[tuple[int, int], ...] = ()

    def refuse(self, why: str) -> None:
        """Note that the fast engine cannot compile this loop (the first reason is kept)."""
        self.refused = self.refused or why

    def name(self, alias: str, obj, qualname: str, what: str) -> str:
        """Call ``obj`` as ``alias`` in the generated text: the fast engine imports it by its
        module and ``qualname`` (which must be importable), plain Python is given it."""
        self.objects[alias] = obj
        module = getattr(obj, "__module__", None) or "__main__"
        if "<locals>" in qualname or module == "__main__":
            self.refuse(f"the fast engine imports the {what} it compiles: define {qualname} at "
                        "the top level of an importable module")
        else:
            self.imports[alias] = (module, qualname)
        return alias

    def values(self, part, size: int, where: str) -> str:
        """A slice of ``p`` of ``size`` values (a part without declared fields)."""
        self.order.append(part)
        self.layout.append(f"#   p[{self.offset}:{self.offset + size}]  {where}")
        self.offset += size
        return f"p[{self.offset - size}:{self.offset}]"

    def function(self, fn, alias: str) -> str:
        """A user's function (numba-compiled, or plain Python for the reference engine only);
        return its name in the generated module."""
        python = getattr(fn, "py_func", fn)
        if not hasattr(fn, "py_func"):
            self.refuse(f"the fast engine compiles numba.njit functions only: {python.__qualname__} is plain Python")
        self.name(f"_{alias}", python, python.__qualname__, "functions")
        return f"_{alias}"

    def part(self, part: Part, alias: str, where: str) -> list[str]:
        """Import ``part``'s class as ``alias``; return its parameters as expressions on ``p``."""
        cls = type(part)
        self.name(f"_{alias}", cls, cls.__qualname__, "parts")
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
        from ..digital.forms import _HELPERS

        for name, fn in form.functions.items():
            if name in _HELPERS:
                self.name(name, fn, fn.__qualname__, "functions")
                continue
            owner, _, method = fn.__qualname__.rpartition(".")
            cls = functools.reduce(getattr, owner.split("."), sys.modules[fn.__module__])
            self.name(f"_D_{name}", cls, owner, "parts")
            self.head.append(f"{name} = _wrap(_D_{name}.{method})")
        offset = self.offset
        self.layout.append(f"#   p[{offset}:{offset + form.n_params}]  the sampled controller's step map")
        self.offset += form.n_params
        return "@_wrap\n" + form.source.replace("def step(", "def D_step(", 1), offset

    def source(self, slot: np.ndarray, columns: tuple[str, ...], n_states: int,
               python: bool = False) -> str:
        """The module's text: compiled by numba (its loop functions taking their arrays as data
        pointers), or with ``python`` the same functions as plain Python."""
        head = ['"""Generated by oscadapt.sim.loopcode for one loop structure: do not edit."""',
                "import numpy as np", *([] if python else ["from numba import njit"]), "",
                "from oscadapt.sim.codes import N_ROWS, " + ", ".join(_WORK_ROWS)]
        if not python:  # plain Python is given the parts (LoopCode.objects)
            head.append("from oscadapt.sim.fast.kernel import view1, view2, view_at, " + ", ".join(_SIGNATURE_NAMES))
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
        for name, sig in DECORATORS.items():
            body = re.sub(rf"@_hot\ndef {name}\(([^)]*)\):\n(    \"\"\"(?:.|\n)*?\"\"\"\n)?",
                          functools.partial(_pointer_function, name, sig, nrt), body)
        body = "".join(_POINTER_SLICE.sub(_slice_of_pointer, part) if part.startswith("@njit(") else part
                       for part in re.split(r"(?m)^(?=@)", body))
        # a loop function calling another passes its pointers on
        body = re.sub(rf"(?<![\w.])({'|'.join(DECORATORS)})\(([^)]*)\)",
                      lambda m: f"{m.group(1)}({', '.join(_pointer_argument(a) for a in m.group(2).split(', '))})",
                      body)
        return "\n".join(head) + "\n" + body + "\n"


#: A constant slice of an array a compiled loop function was passed (``y[0:2]``, ``s[R_X, 0:2]``,
#: ``s[R_X]``): :func:`_slice_of_pointer` takes it from the pointer.
_POINTER_SLICE = re.compile(r"(?<![\w.])(?:(y|p|dy|mems|row)\[(\d+):(\d+)\]|s\[(R_\w+)(?:, (\d+):(\d+))?\])")


def _slice_of_pointer(match: re.Match) -> str:
    """The slice of :data:`_POINTER_SLICE` as a view at the pointer (:func:`.kernel.view_at`):
    numba lowers slicing an array's view into many more instructions, which made most of a
    new loop structure's compile time."""
    array, lo, hi, row, row_lo, row_hi = match.groups()
    if array is not None:
        return f"view_at({array}_, {lo}, {int(hi) - int(lo)})"
    if row_lo is not None:
        return f"view_at(s_, {row} * WIDTH + {row_lo}, {int(row_hi) - int(row_lo)})"
    return f"view_at(s_, {row} * WIDTH, WIDTH)"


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
    w.measured = ((C.R_Y if noise is not None else C.R_X, 2),)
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
    return _code(w, slot, columns, ny)


def _generate_statespace(loop: StateSpaceLoop, w: "_Writer") -> LoopCode:
    """The loop functions of a state-space plant under Theorem 1's law (its slots: the robust
    law's gates, if any)."""
    plant, ctrl, cmd = loop.plant, loop.controller, loop.command
    npl, nc = len(plant.state_names), len(ctrl.state_names)
    nu, ny_, nz = ctrl.nu, ctrl.ny, ctrl.nz
    w.measured = ((C.R_Y, ny_), (C.R_Z, nz))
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
        raise SimulationError(f"the plant {type(plant).__name__} declares no field and measure: "
                              "a state-space plant is a declared part (see docs/extending.md) or a "
                              "CallablePlant")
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
    return _code(w, slot, columns, ny)


def _callable_plant(w: "_Writer", plant: CallablePlant, x: str, uv: str, npl: int, ny: int,
                    nz: int):
    """The field code of a plant given as numba-compiled functions (python-control's
    ``f(t, x, u, params)``, params as the array of the dict's values), and a function giving its
    measure code for a state expression."""
    plant.derivative(0.0, np.zeros(npl), np.zeros(plant.nu))  # checks the size of f's result
    if plant.compiled:
        params = w.values(plant, plant.packed().size, "plant.params")
    else:  # the reference engine's plain Python functions take the dict
        w.refuse("the fast engine runs a CallablePlant only when f (and output, performance) "
                 "are numba.njit functions; use engine='reference'")
        w.order.append(plant)
        params = "_F_params"  # each loop's own dict (:class:`_Frame`), not the structure's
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
    """The generated code of ``loop``'s structure (made once per structure and process; what
    only the fast engine cannot run is said in :attr:`LoopCode.refused`).

    Raises
    ------
    SimulationError
        For what no engine runs: another kind of loop, a state-space plant that declares no
        field and measure.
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
            raise RuntimeError("loopcode laid the parts out in another order than parts_of")
        return code
    raise SimulationError(f"oscadapt runs closed loops (ClosedLoop, StateSpaceLoop), not a "
                          f"{type(loop).__name__}")


def _code(w: _Writer, slot: np.ndarray, columns: tuple[str, ...], ny: int) -> LoopCode:
    """The generated code, in both flavours, of what ``w`` collected."""
    return LoopCode(w.source(slot, columns, ny), w.source(slot, columns, ny, python=True), columns,
                    w.offset, slot, w.measured, dict(w.objects), w.refused)


def packed_parameters(loop) -> np.ndarray:
    """The per-segment parameter vector of ``loop``, in the order :func:`generate` lays out
    (a sampled controller's step-map vector last)."""
    sampled = [loop.discrete.vector] if getattr(loop, "sampling", None) is not None else []
    return np.concatenate([part.packed() for part in parts_of(loop)] + sampled)

"""The discrete form of each controller kind: its parameter vector and its step map.

A *form* is a controller (a :class:`~oscadapt.parts.Part` of :mod:`oscadapt.control`), its
robust law, if any, and the adaptation hold of an input saturation, if any. For each form this
module writes, from the parts' declarations, one function

    ``step(c, meas, t, p, work, u)``

that at a sample instant ``t`` (= t_k) reads the measurement ``meas``, writes u_k into ``u``
(computed from the states ``c`` at t_k) and advances ``c`` in place to t_k + Ts with the
measurement held. ``p`` is the form's parameter vector (:attr:`Form.layout`: the sampling
settings, then every part's parameters as :meth:`~oscadapt.parts.Part.param_layout` lays them
out, by name) and ``work`` a scratch vector of :attr:`Form.n_work` floats. The text of
``step`` (:attr:`Form.source`) calls the parts' declared ``feedback`` and ``adapt`` (and the
robust law's ``values``, ``rates``, ``modify``, ``leak_rate``, the gates' ``start`` and
``map``) with their parameters sliced out of ``p``, and the helpers of
:mod:`oscadapt.digital.laws`; it is run as Python (:attr:`Form.python`), compiled by numba
(:attr:`Form.compiled`) and translated to C (:mod:`oscadapt.digital.c_export`).

The measurement is what the law adapts on, as the continuous loop forms it: for the
full-state laws (the n = 2 law, its Nussbaum form, the linear baseline) the error
x = [r - r_des, r' - r_des', ...]; for Theorem 1's controllers [y, z] (a single vector when
the plant's y and z are the same, as for Corollaries 1 and 2: ``shared``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ..control.adaptive import AdaptiveStateFeedback, LinearStateFeedback
from ..control.nussbaum import NussbaumOutputFeedback, NussbaumStateFeedback
from ..control.robust import (AdaptationDeadzone, AdaptationGate, EModification, HoldGate,
                              Projection, ProjectionGate, SigmaModification)
from ..control.theorem1 import OutputFeedbackAdaptive
from ..errors import ParameterError
from ..parts import Part, declared_arity
from . import laws

#: The controller kinds with a discrete form, by class (exact classes: a subclass may change
#: the law, and its exact advance with it), and the family of their call conventions.
FAMILIES = {AdaptiveStateFeedback: "state", NussbaumStateFeedback: "state",
            LinearStateFeedback: "state", OutputFeedbackAdaptive: "output",
            NussbaumOutputFeedback: "output"}
#: The kinds whose Nussbaum argument k has a rate linear in time over an interval.
NUSSBAUM = (NussbaumStateFeedback, NussbaumOutputFeedback)
#: The robust laws with a discrete form, and how their update is advanced.
ROBUST_FORMS = {SigmaModification: "leak", EModification: "leak", Projection: "projection",
                AdaptationDeadzone: "deadzone"}
#: The gates of the robust laws with a discrete form.
GATES = (ProjectionGate, AdaptationGate)
#: The entries of the parameter vector before the parts' parameters: (name, what it is).
SETTINGS = (("Ts", "the sampling period"), ("method", "0 exact, 1 euler, 2 tustin"),
            ("delay", "the computation delay: u_k is applied from t_k + delay"),
            ("adapt_from", "the time adaptation starts"),
            ("bits", "the ADC's bits (0: no quantization)"),
            ("code_lo", "the ADC's lowest code, -2^(bits-1)"),
            ("code_hi", "the ADC's highest code, 2^(bits-1) - 1"),
            ("hold_limit", "the input saturation's limit while adaptation is held beyond it "
                           "(0: no hold)"))
#: The per-channel settings of the ADC: (name, what it is).
CHANNEL_SETTINGS = (("range", "the ADC's range: channel i spans [-range_i, range_i]"),
                    ("lsb", "the ADC's step 2 range_i / 2^bits"))


def kinds_text() -> str:
    """The controller kinds with a discrete form, as an error message lists them."""
    return ", ".join(cls.__name__ for cls in FAMILIES)


@dataclass(frozen=True)
class Entry:
    """One named piece of the parameter vector: ``p[offset:offset + size]``."""

    name: str
    offset: int
    size: int
    shape: str
    doc: str


@dataclass(frozen=True, eq=False)
class Form:
    """A controller's discrete form (see the module docstring).

    Parameters
    ----------
    controller
        A controller of :data:`FAMILIES`.
    robust
        Its robust law (:data:`ROBUST_FORMS`) or None.
    hold_limit
        The limit of an input saturation beyond which adaptation is held (None: no hold).
    shared
        For Theorem 1's controllers: y and z are one measured vector (Corollaries 1 and 2).
    """

    controller: Part
    robust: Part | None = None
    hold_limit: float | None = None
    shared: bool = False

    def __post_init__(self):
        cls = type(self.controller)
        if cls not in FAMILIES:
            raise ParameterError("controller", cls.__name__,
                                 f"a controller kind with a discrete form: {kinds_text()}")
        if self.robust is not None:
            if type(self.robust) not in ROBUST_FORMS:
                raise ParameterError("controller.robust", type(self.robust).__name__,
                                     "a robust law with a discrete form: "
                                     + ", ".join(c.__name__ for c in ROBUST_FORMS))
            if cls in NUSSBAUM or cls is LinearStateFeedback:
                raise ParameterError("controller.robust", type(self.robust).__name__,
                                     f"no robust law: {cls.__name__} has none")
        if self.shared and self.family == "output" and self.controller.ny != self.controller.nz:
            raise ParameterError("shared", True, "y and z of one size")

    # -- sizes -------------------------------------------------------------------------------
    @property
    def family(self) -> str:
        return FAMILIES[type(self.controller)]

    @property
    def state_names(self) -> tuple[str, ...]:
        """The controller's states, in the order of ``c`` (the controller's own)."""
        return tuple(self.controller.state_names)

    @property
    def nc(self) -> int:
        return len(self.state_names)

    @property
    def nu(self) -> int:
        return 1 if self.family == "state" else self.controller.nu

    @property
    def measured_names(self) -> tuple[str, ...]:
        """The entries of the measurement vector."""
        ctrl = self.controller
        if self.family == "state":
            return tuple(f"x{i + 1}" for i in range(ctrl.n))
        if self.shared:  # y = z: measured once
            return tuple(f"y{i + 1}" for i in range(ctrl.ny))
        return tuple(f"y{i + 1}" for i in range(ctrl.ny)) + tuple(f"z{i + 1}" for i in range(ctrl.nz))

    @property
    def nm(self) -> int:
        return len(self.measured_names)

    @functools.cached_property
    def gates(self) -> tuple[tuple[str, Part], ...]:
        """(name, element) of the robust law's gates (none without a gated law)."""
        if self.robust is None:
            return ()
        out = tuple(self.robust.gates(self.state_names))
        for name, el in out:
            if type(el) not in GATES:
                raise ParameterError("controller.robust", type(self.robust).__name__,
                                     "a robust law whose gates have a discrete form")
        return out

    # -- the parameter vector ------------------------------------------------------------------
    @functools.cached_property
    def layout(self) -> tuple[Entry, ...]:
        """Every entry of the parameter vector, in order: :data:`SETTINGS`, the ADC's
        :data:`CHANNEL_SETTINGS` (one value per measured channel), then ``controller.NAME``,
        ``robust.NAME`` and ``gate.GATE.NAME`` from the parts' declarations."""
        out, k = [], 0

        def add(name, size, shape, doc):
            nonlocal k
            out.append(Entry(name, k, size, shape, doc))
            k += size

        for name, doc in SETTINGS:
            add(name, 1, "scalar", doc)
        for name, doc in CHANNEL_SETTINGS:
            add(name, self.nm, "vector", doc)
        parts = [("controller", self.controller)]
        if self.robust is not None:
            parts.append(("robust", self.robust))
        parts += [(f"gate.{name}", el) for name, el in self.gates]
        for where, part in parts:
            docs = {f.name: f.metadata.get("doc", "") for f in _fields(part)}
            for name, size, shape in part.param_layout():
                add(f"{where}.{name}", size, shape, docs.get(name, ""))
        return tuple(out)

    @functools.cached_property
    def offsets(self) -> dict[str, Entry]:
        return {e.name: e for e in self.layout}

    @property
    def n_params(self) -> int:
        last = self.layout[-1]
        return last.offset + last.size

    def part_values(self) -> np.ndarray:
        """The parameter vector with the parts' parameters filled in (the settings 0)."""
        p = np.zeros(self.n_params)
        parts = [("controller", self.controller)]
        if self.robust is not None:
            parts.append(("robust", self.robust))
        parts += [(f"gate.{name}", el) for name, el in self.gates]
        for where, part in parts:
            packed = part.packed()
            lo = self.offsets[f"{where}.{part.param_layout()[0][0]}"].offset if len(packed) else 0
            p[lo:lo + packed.size] = packed
        if self.hold_limit is not None:
            p[self.offsets["hold_limit"].offset] = self.hold_limit
        return p

    # -- the work vector -----------------------------------------------------------------------
    @functools.cached_property
    def work_layout(self) -> dict[str, tuple[int, int]]:
        """Where each scratch array of ``step`` lies in ``work``."""
        ng = len(self.gates)
        sizes = (("x", self.nm), ("dc", self.nc), ("c_end", self.nc), ("dc_end", self.nc),
                 ("v", ng), ("vd", ng), ("w", ng), ("mem", ng))
        out, k = {}, 0
        for name, size in sizes:
            out[name] = (k, k + size)
            k += size
        return out

    @property
    def n_work(self) -> int:
        return max(hi for _, hi in self.work_layout.values())

    def measure(self, loop, t: float, y) -> np.ndarray:
        """The measurement this form's ``step`` takes at (t, y) of a closed loop: what the
        loop's continuous law measures there (the error with its noise for the oscillator
        family, [y, z] or y for Theorem 1's); the engines call it at each sample instant."""
        from ..sim.closedloop import ClosedLoop

        measured = loop.measured(t, y)
        return measured[0].copy() if isinstance(loop, ClosedLoop) or self.shared else np.concatenate(measured)

    # -- the step map --------------------------------------------------------------------------
    @functools.cached_property
    def _generated(self) -> tuple[str, dict]:
        return _write_step(self)

    @property
    def source(self) -> str:
        """The text of ``step`` for this form (Python; see the module docstring)."""
        return self._generated[0]

    @property
    def functions(self) -> dict:
        """The functions ``step`` calls, by the names it calls them (the parts' declared
        methods, unwrapped, and the helpers of :mod:`oscadapt.digital.laws`)."""
        return self._generated[1]

    @functools.cached_property
    def python(self):
        """``step`` as plain Python (no compilation)."""
        namespace = dict(self.functions)
        exec(compile(self.source, f"<oscadapt.digital step of {type(self.controller).__name__}>",
                     "exec"), namespace)  # noqa: S102 - the text is made here from the layout
        return namespace["step"]

    @property
    def compiled(self):
        """``step`` compiled by numba (compiled once per structure and process)."""
        return _compiled(self.source, tuple(sorted(
            (name, _identity(fn)) for name, fn in self.functions.items())), self)


def _fields(part: Part):
    import dataclasses

    return [f for f in dataclasses.fields(part) if "shape" in f.metadata]


def _identity(fn) -> str:
    return f"{fn.__module__}.{fn.__qualname__}"


_COMPILED: dict[tuple, object] = {}


def _compiled(source: str, names: tuple, form: Form):
    key = (source, names)
    fn = _COMPILED.get(key)
    if fn is None:
        import numba  # here: only a compiled step needs it (the reference engine runs Python)

        from ..jitable import register_helpers

        register_helpers()
        wrap = numba.njit(inline="always", error_model="numpy")
        namespace = {}
        for name, raw in form.functions.items():
            namespace[name] = raw if name in _HELPERS else wrap(raw)
        exec(compile(source, "<oscadapt.digital step>", "exec"), namespace)  # noqa: S102
        fn = _COMPILED[key] = numba.njit(error_model="numpy")(namespace["step"])
    return fn


#: The helpers of :mod:`oscadapt.digital.laws` the steps call (numba compiles them in: :func:`oscadapt.parts.helper`).
_HELPERS = ("quantize", "adapting_time", "advance_constant", "advance_leak", "average", "predict",
            "advance_projection", "gate_from_hold")


class _Writer:
    """The text of one form's ``step``: lines, and the functions it calls by name."""

    def __init__(self, form: Form):
        self.form = form
        self.lines: list[str] = []
        self.functions = {name: getattr(laws, name) for name in _HELPERS}

    def emit(self, line: str, depth: int = 1) -> None:
        self.lines.append("    " * depth + line)

    def params(self, where: str, part: Part) -> list[str]:
        """The arguments that pass ``part``'s parameters: ``p`` sliced by the layout."""
        out = []
        for name, size, shape in part.param_layout():
            e = self.form.offsets[f"{where}.{name}"]
            out.append(f"p[{e.offset}]" if shape == "scalar" else f"p[{e.offset}:{e.offset + e.size}]")
        return out

    def call(self, alias: str, part: Part, method: str, fixed: list[str], where: str) -> str:
        """A call of ``part``'s declared static method ``method`` as ``alias``."""
        self.functions[alias] = getattr(type(part), method)
        n = declared_arity(type(part), method, len(fixed))
        args = fixed + (self.params(where, part) if n > len(fixed) else [])
        return f"{alias}({', '.join(args)})"

    def work(self, name: str) -> str:
        lo, hi = self.form.work_layout[name]
        return f"work[{lo}:{hi}]"

    def setting(self, name: str) -> str:
        e = self.form.offsets[name]
        return f"p[{e.offset}]" if e.shape == "scalar" else f"p[{e.offset}:{e.offset + e.size}]"


def _write_step(form: Form) -> tuple[str, dict]:
    w = _Writer(form)
    ctrl, family = form.controller, form.family
    w.lines.append("def step(c, meas, t, p, work, u):")
    w.emit(f"x = {w.work('x')}")
    w.emit(f"quantize(meas, x, {w.setting('bits')}, {w.setting('lsb')}, {w.setting('code_lo')}, "
           f"{w.setting('code_hi')})")
    if family == "state":
        meas_args = ["x"]
        e = "x"
        w.emit("u[0] = " + w.call("C_feedback", ctrl, "feedback", ["x", "c"], "controller"))
    else:
        ny, nz = ctrl.ny, ctrl.nz
        w.emit(f"y = x[0:{ny}]")
        w.emit(f"z = x[0:{nz}]" if form.shared else f"z = x[{ny}:{ny + nz}]")
        meas_args = ["y", "z"]
        e = "z"
        w.emit(w.call("C_feedback", ctrl, "feedback", ["y", "c", "u"], "controller"))
    if form.nc == 0:
        return "\n".join(w.lines) + "\n", w.functions
    w.emit(f"h = adapting_time(t, {w.setting('Ts')}, {w.setting('adapt_from')})")
    if form.hold_limit is not None:
        w.functions["H_signal"] = HoldGate.signal
        w.emit(f"h = h * gate_from_hold(H_signal(u[0], {w.setting('hold_limit')}))")
    w.emit("if h > 0.0:")
    w.emit(f"dc = {w.work('dc')}", 2)
    adapt_args = meas_args
    w.emit(w.call("C_adapt", ctrl, "adapt", adapt_args + ["c", "dc"], "controller"), 2)
    method = w.setting("method")
    kind = ROBUST_FORMS.get(type(form.robust))
    if kind == "leak":
        w.emit(w.call("R_modify", form.robust, "modify", [e, "c", "dc", "work[0:0]"], "robust"), 2)
        rate = w.call("R_leak_rate", form.robust, "leak_rate", [e], "robust")
        w.emit(f"advance_leak(c, dc, h, {rate}, {method})", 2)
    elif kind in ("projection", "deadzone"):
        for name in ("v", "vd", "w", "mem"):
            w.emit(f"{name} = {w.work(name)}", 2)
        w.emit(w.call("R_values", form.robust, "values", [e, "c", "v"], "robust"), 2)
        if form.robust.declares("rates"):
            w.emit(w.call("R_rates", form.robust, "rates", [e, "c", "dc", "vd"], "robust"), 2)
        else:
            for i in range(len(form.gates)):
                w.emit(f"vd[{i}] = 0.0", 2)
        for i, (name, el) in enumerate(form.gates):
            where = f"gate.{name}"
            mem = f"mem[{i}:{i + 1}]"
            start = w.call(f"G{i}_start", el, "start", [f"v[{i}]", f"vd[{i}]", mem], where)
            w.emit(f"w[{i}] = " + w.call(f"G{i}_map", el, "map", [start, mem, "work[0:0]", f"v[{i}]"],
                                         where), 2)
        w.emit(w.call("R_modify", form.robust, "modify", [e, "c", "dc", "w"], "robust"), 2)
        if kind == "projection":
            first = form.offsets[f"gate.{form.gates[0][0]}.bound"].offset
            w.emit(f"advance_projection(c, dc, h, p[{first}:{first + len(form.gates)}], {method})", 2)
        else:
            w.emit("advance_constant(c, dc, h)", 2)
    elif type(ctrl) in NUSSBAUM:
        w.emit(f"if {method} != 1.0:", 2)
        w.emit(f"c_end = {w.work('c_end')}", 3)
        w.emit(f"dc_end = {w.work('dc_end')}", 3)
        w.emit("predict(c, dc, h, c_end)", 3)
        w.emit(w.call("C_adapt", ctrl, "adapt", adapt_args + ["c_end", "dc_end"], "controller"), 3)
        w.emit("average(dc, dc_end)", 3)
        w.emit("advance_constant(c, dc, h)", 2)
    else:
        w.emit("advance_constant(c, dc, h)", 2)
    return "\n".join(w.lines) + "\n", w.functions

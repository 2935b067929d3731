"""C99 code of a discrete controller, translated from the same step map Python and numba run.

:func:`export_c` writes, into an output folder (:mod:`oscadapt.output`'s policy):

* ``NAME.h``: the state struct ``NAME_state``, the sizes, and ``NAME_init``, ``NAME_reset``,
  ``NAME_step``;
* ``NAME.c``: the scenario's parameter vector as a ``static const`` table, one entry a line
  with its name in a comment, and the step map: the form's ``step`` and every function it calls
  (the controller's declared ``feedback`` and ``adapt``, the robust law's methods, the helpers
  of :mod:`oscadapt.digital.laws`), translated from their Python text by :class:`Translator`;
* ``main.c``: a harness that reads one measurement vector a line from stdin and writes u.

The generated code uses no ``malloc``, no mutable global, and nothing beyond ``<math.h>``
(the harness uses ``<stdio.h>``). ``cc -std=c99 -Wall -Wextra -Werror -pedantic DIR/*.c -lm``
builds it.

The translator knows the subset the declarations are written in: functions of arrays (a C
pointer and its length, ``x.shape[0]`` being the length) and scalars, ``for ... in range``,
``if``/``elif``/``else``, assignments, augmented assignments, conditional expressions, calls
of such functions and of ``math``'s functions, ``abs``, ``min``, ``max``. Each function is
specialised on the kinds of its arguments (array, real, int) and an array it never writes is
passed ``const``. Anything else is refused with the construct and the function named.
"""

from __future__ import annotations

import ast
import inspect
import math
import re
import textwrap
from pathlib import Path

from ..errors import OscadaptError, ParameterError
from .controller import DiscreteController

REALS = ("double", "float")
_MATH = {"cos": "cos", "sin": "sin", "exp": "exp", "expm1": "expm1", "sqrt": "sqrt",
         "floor": "floor", "fabs": "fabs", "log": "log", "tanh": "tanh", "atan": "atan"}
_C_KEYWORDS = {"auto", "break", "case", "char", "const", "continue", "default", "do", "double",
               "else", "enum", "extern", "float", "for", "goto", "if", "inline", "int", "long",
               "register", "restrict", "return", "short", "signed", "sizeof", "static", "struct",
               "switch", "typedef", "union", "unsigned", "void", "volatile", "while"}
_BINOPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Mod: "%", ast.FloorDiv: "/"}
_CMPOPS = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}


class TranslationError(OscadaptError, ValueError):
    """A function uses Python the C translator does not know (the message names it)."""


def _cname(name: str) -> str:
    return name + "_" if name in _C_KEYWORDS else name


def _real_literal(value: float) -> str:
    if math.isinf(value):
        return "HUGE_VAL" if value > 0 else "(-HUGE_VAL)"
    text = repr(float(value))
    return text if any(ch in text for ch in ".en") else text + ".0"


class _Function:
    """One translated function: its C name, return kind, which array parameters it writes,
    and its text."""

    def __init__(self, cname, ret, writes, text):
        self.cname, self.ret, self.writes, self.text = cname, ret, writes, text


class Translator:
    """Python functions of the declarations' subset to C functions (see the module docstring).

    Parameters
    ----------
    prefix
        Prefixed to every C function name.
    """

    def __init__(self, prefix: str):
        self.prefix = prefix
        self.done: dict[tuple, _Function] = {}
        self.order: list[_Function] = []
        self.names: set[str] = set()

    def translate(self, fn, kinds: tuple[str, ...], *, name: str | None = None,
                  tree: ast.FunctionDef | None = None, resolve: dict | None = None) -> _Function:
        """The C function of ``fn`` for arguments of ``kinds`` (translated once per pair)."""
        key = (fn, kinds)
        if key in self.done:
            return self.done[key]
        if tree is None:
            src = textwrap.dedent(inspect.getsource(fn))
            tree = next(n for n in ast.parse(src).body if isinstance(n, ast.FunctionDef))
            resolve = fn.__globals__
        qual = name or getattr(fn, "__qualname__", tree.name)
        cname = f"{self.prefix}_" + re.sub(r"\W", "_", qual)
        base, k = cname, 2
        while cname in self.names:
            cname, k = f"{base}_{k}", k + 1
        self.names.add(cname)
        out = _Body(self, tree, kinds, resolve, qual).function(cname)
        self.done[key] = out
        self.order.append(out)
        return out


class _Body:
    """The translation of one function body."""

    def __init__(self, tr: Translator, tree: ast.FunctionDef, kinds, resolve, qual):
        self.tr, self.tree, self.resolve, self.qual = tr, tree, resolve, qual
        params = [a.arg for a in tree.args.args]
        if tree.args.vararg or tree.args.kwarg or tree.args.kwonlyargs or len(params) != len(kinds):
            self.fail(tree, f"takes {len(params)} arguments as plain positional parameters; "
                      f"called with {len(kinds)}")
        self.params = params
        self.env = dict(zip(params, kinds))
        self.written: set[str] = set()  # arrays written (parameters, and locals' bases)
        self.base: dict[str, str] = {p: p for p, k in self.env.items() if k == "array"}
        self.locals: dict[str, str] = {}
        self.returns: set[str] = set()

    def fail(self, node, what: str):
        raise TranslationError(f"cannot translate {self.qual} to C (line {getattr(node, 'lineno', '?')}): {what}")

    # -- kinds of expressions --------------------------------------------------------------------
    def kind(self, node) -> str:
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or isinstance(node.value, int):
                return "int"
            if isinstance(node.value, float):
                return "real"
            self.fail(node, f"the constant {node.value!r}")
        if isinstance(node, ast.Name):
            if node.id not in self.env:
                self.fail(node, f"the name {node.id!r} before it is assigned")
            return self.env[node.id]
        if isinstance(node, ast.Subscript):
            if self._is_shape(node):
                return "int"
            if self.kind(node.value) != "array":
                self.fail(node, "a subscript of a scalar")
            return "array" if isinstance(node.slice, ast.Slice) else "real"
        if isinstance(node, ast.BinOp):
            a, b = self.kind(node.left), self.kind(node.right)
            if type(node.op) in (ast.Add, ast.Sub, ast.Mult, ast.Mod, ast.FloorDiv) and a == b == "int":
                return "int"
            return "real"
        if isinstance(node, ast.UnaryOp):
            return "int" if isinstance(node.op, ast.Not) else self.kind(node.operand)
        if isinstance(node, (ast.Compare, ast.BoolOp)):
            return "int"
        if isinstance(node, ast.IfExp):
            return "int" if self.kind(node.body) == self.kind(node.orelse) == "int" else "real"
        if isinstance(node, ast.Call):
            return self.call_kind(node)
        self.fail(node, f"the expression {ast.unparse(node)!r}")

    def _is_shape(self, node) -> bool:
        return (isinstance(node, ast.Subscript) and isinstance(node.value, ast.Attribute)
                and node.value.attr == "shape")

    def callee(self, node):
        """The Python function a call names (from the caller's globals), or None."""
        f = node.func
        if isinstance(f, ast.Name) and f.id in self.resolve and callable(self.resolve[f.id]):
            return self.resolve[f.id]
        return None

    def call_kind(self, node) -> str:
        f = node.func
        if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id == "math":
            return "real"
        if isinstance(f, ast.Name) and f.id in ("min", "max"):
            return "int" if all(self.kind(a) == "int" for a in node.args) else "real"
        if isinstance(f, ast.Name) and f.id == "abs":
            return self.kind(node.args[0])
        return self.user_call(node).ret or "void"

    def user_call(self, node) -> _Function:
        fn = self.callee(node)
        if fn is None:
            self.fail(node, f"a call of {ast.unparse(node.func)!r}")
        kinds = tuple(self.kind(a) for a in node.args)
        if node.keywords:
            self.fail(node, "keyword arguments")
        out = self.tr.translate(fn, kinds, name=getattr(fn, "__qualname__", None))
        for arg, written in zip(node.args, out.writes):
            if written:
                self.mark_written(arg)
        return out

    def mark_written(self, node) -> None:
        name = node.value if isinstance(node, ast.Subscript) else node
        if isinstance(name, ast.Name) and name.id in self.base:
            self.written.add(self.base[name.id])

    # -- inference -------------------------------------------------------------------------------
    def infer(self, stmts) -> None:
        for st in stmts:
            if isinstance(st, ast.Assign):
                if len(st.targets) != 1:
                    self.fail(st, "a chained assignment")
                target = st.targets[0]
                kind = self.kind(st.value)
                if isinstance(target, ast.Name):
                    old = self.env.get(target.id)
                    if target.id in self.params:
                        self.fail(st, f"an assignment to the parameter {target.id!r}")
                    if kind == "array":
                        if not isinstance(st.value, ast.Subscript):
                            self.fail(st, "an array local that is not a slice")
                        self.base[target.id] = self.base.get(st.value.value.id)
                    elif old == "real" or kind == "real":
                        kind = "real"
                    if old == "array" and kind != "array" or (old and old != "array" and kind == "array"):
                        self.fail(st, f"{target.id!r} as an array and a scalar")
                    self.env[target.id] = self.locals[target.id] = kind
                elif isinstance(target, ast.Subscript):
                    self.mark_written(target)
                else:
                    self.fail(st, "an assignment to other than a name or an entry")
            elif isinstance(st, ast.AugAssign):
                if isinstance(st.target, ast.Subscript):
                    self.mark_written(st.target)
                    self.kind(st.value)
                elif isinstance(st.target, ast.Name):
                    kind = self.kind(st.value)
                    if kind == "real" or isinstance(st.op, ast.Div):
                        self.env[st.target.id] = self.locals[st.target.id] = "real"
                else:
                    self.fail(st, "an augmented assignment to other than a name or an entry")
            elif isinstance(st, ast.For):
                if not isinstance(st.target, ast.Name) or not self._is_range(st.iter):
                    self.fail(st, "a for loop other than over range(...)")
                self.env[st.target.id] = self.locals[st.target.id] = "int"
                for a in st.iter.args:
                    self.kind(a)
                self.infer(st.body)
            elif isinstance(st, ast.If):
                self.kind(st.test)
                self.infer(st.body)
                self.infer(st.orelse)
            elif isinstance(st, ast.Return):
                if st.value is not None and not (isinstance(st.value, ast.Constant) and st.value.value is None):
                    self.returns.add(self.kind(st.value))
            elif isinstance(st, ast.Expr):
                if isinstance(st.value, ast.Call):
                    self.kind(st.value)
                elif not isinstance(st.value, ast.Constant):
                    self.fail(st, "an expression statement other than a call")
            elif not isinstance(st, ast.Pass):
                self.fail(st, f"the statement {type(st).__name__}")

    def _is_range(self, node) -> bool:
        return (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                and node.func.id == "range" and 1 <= len(node.args) <= 2)

    # -- emission --------------------------------------------------------------------------------
    def function(self, cname: str) -> _Function:
        self.infer(self.tree.body)
        self.infer(self.tree.body)  # kinds settle after one more pass (a local made real later)
        ret = None if not self.returns else ("real" if "real" in self.returns else "int")
        writes = tuple(p in self.written for p in self.params)
        ctype = {"real": "real", "int": "int", None: "void"}
        args = []
        for p, w in zip(self.params, writes):
            kind = self.env[p]
            if kind == "array":
                args.append(f"{'' if w else 'const '}real *{_cname(p)}, int {_cname(p)}_n")
            else:
                args.append(f"{ctype[kind]} {_cname(p)}")
        lines = [f"static {ctype[ret]} {cname}({', '.join(args) or 'void'})", "{"]
        for name, kind in self.locals.items():
            if kind == "array":
                const = "" if self.base.get(name) in self.written else "const "
                lines.append(f"    {const}real *{_cname(name)} = 0;")
                lines.append(f"    int {_cname(name)}_n = 0;")
            else:
                lines.append(f"    {ctype[kind]} {_cname(name)} = 0;")
        uses = [_cname(p) for p in self.params] + [f"{_cname(p)}_n" for p in self.params
                                                   if self.env[p] == "array"]
        uses += [_cname(n) for n in self.locals] + [f"{_cname(n)}_n" for n, k in self.locals.items()
                                                    if k == "array"]
        body: list[str] = []
        self.emit(self.tree.body, body, 1)
        text = "\n".join(body)
        # a name never read (only assigned, or not used at all) is cast to void: -Wextra -Werror
        lines += [f"    (void){u};" for u in uses if not re.search(rf"\b{u}\b(?!\s*=[^=])", text)]
        lines += body
        lines.append("}")
        return _Function(cname, ret, writes, "\n".join(lines))

    def emit(self, stmts, lines: list[str], depth: int) -> None:
        pad = "    " * depth
        for st in stmts:
            if isinstance(st, ast.Assign):
                target = st.targets[0]
                if isinstance(target, ast.Name) and self.env[target.id] == "array":
                    ptr, n = self.array_arg(st.value)
                    lines.append(f"{pad}{_cname(target.id)} = {ptr};")
                    lines.append(f"{pad}{_cname(target.id)}_n = {n};")
                else:
                    lines.append(f"{pad}{self.expr(target)} = {self.expr(st.value)};")
            elif isinstance(st, ast.AugAssign):
                op = _BINOPS.get(type(st.op))
                if op is None or isinstance(st.op, (ast.Mod, ast.FloorDiv)):
                    self.fail(st, f"the augmented operator {type(st.op).__name__}")
                lines.append(f"{pad}{self.expr(st.target)} {op}= {self.expr(st.value)};")
            elif isinstance(st, ast.For):
                i = _cname(st.target.id)
                args = st.iter.args
                lo, hi = ("0", self.expr(args[0])) if len(args) == 1 else (self.expr(args[0]), self.expr(args[1]))
                lines.append(f"{pad}for ({i} = {lo}; {i} < {hi}; {i}++) {{")
                self.emit(st.body, lines, depth + 1)
                lines.append(f"{pad}}}")
            elif isinstance(st, ast.If):
                lines.append(f"{pad}if ({self.expr(st.test)}) {{")
                self.emit(st.body, lines, depth + 1)
                if st.orelse:
                    lines.append(f"{pad}}} else {{")
                    self.emit(st.orelse, lines, depth + 1)
                lines.append(f"{pad}}}")
            elif isinstance(st, ast.Return):
                if st.value is None or (isinstance(st.value, ast.Constant) and st.value.value is None):
                    lines.append(f"{pad}return;")
                else:
                    lines.append(f"{pad}return {self.expr(st.value)};")
            elif isinstance(st, ast.Expr) and isinstance(st.value, ast.Call):
                lines.append(f"{pad}{self.expr(st.value)};")

    def array_arg(self, node) -> tuple[str, str]:
        """(pointer, length) of an array argument: a name or a slice of one."""
        if isinstance(node, ast.Name):
            return _cname(node.id), f"{_cname(node.id)}_n"
        if isinstance(node, ast.Subscript) and isinstance(node.slice, ast.Slice) and isinstance(node.value, ast.Name):
            sl = node.slice
            if sl.step is not None:
                self.fail(node, "a slice with a step")
            base = _cname(node.value.id)
            lo = self.expr(sl.lower) if sl.lower is not None else "0"
            hi = self.expr(sl.upper) if sl.upper is not None else f"{base}_n"
            return f"({base} + {lo})", f"({hi} - {lo})"
        self.fail(node, f"the array argument {ast.unparse(node)!r}")

    def expr(self, node) -> str:
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool):
                return "1" if node.value else "0"
            if isinstance(node.value, int):
                return str(node.value)
            return _real_literal(node.value)
        if isinstance(node, ast.Name):
            return _cname(node.id)
        if isinstance(node, ast.Subscript):
            if self._is_shape(node):
                if not (isinstance(node.slice, ast.Constant) and node.slice.value == 0):
                    self.fail(node, "a shape entry other than shape[0]")
                return f"{_cname(node.value.value.id)}_n"
            return f"{self.expr(node.value)}[{self.expr(node.slice)}]"
        if isinstance(node, ast.BinOp):
            a, b = self.expr(node.left), self.expr(node.right)
            if isinstance(node.op, ast.Pow):
                return f"pow({a}, {b})"
            op = _BINOPS.get(type(node.op))
            if op is None:
                self.fail(node, f"the operator {type(node.op).__name__}")
            if isinstance(node.op, ast.Div) and self.kind(node.left) == self.kind(node.right) == "int":
                return f"((real)({a}) / (real)({b}))"
            if isinstance(node.op, (ast.Mod, ast.FloorDiv)) and self.kind(node) != "int":
                self.fail(node, "% or // of real numbers")
            return f"({a} {op} {b})"
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.USub):
                return f"(-{self.expr(node.operand)})"
            if isinstance(node.op, ast.UAdd):
                return self.expr(node.operand)
            if isinstance(node.op, ast.Not):
                return f"(!{self.expr(node.operand)})"
            self.fail(node, f"the operator {type(node.op).__name__}")
        if isinstance(node, ast.Compare):
            if len(node.ops) != 1 or type(node.ops[0]) not in _CMPOPS:
                self.fail(node, "a chained or non-numeric comparison")
            return f"({self.expr(node.left)} {_CMPOPS[type(node.ops[0])]} {self.expr(node.comparators[0])})"
        if isinstance(node, ast.BoolOp):
            op = " && " if isinstance(node.op, ast.And) else " || "
            return "(" + op.join(self.expr(v) for v in node.values) + ")"
        if isinstance(node, ast.IfExp):
            return f"(({self.expr(node.test)}) ? ({self.expr(node.body)}) : ({self.expr(node.orelse)}))"
        if isinstance(node, ast.Call):
            return self.call(node)
        self.fail(node, f"the expression {ast.unparse(node)!r}")

    def call(self, node) -> str:
        f = node.func
        args = node.args
        if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id == "math":
            if f.attr not in _MATH:
                self.fail(node, f"math.{f.attr}")
            return f"{_MATH[f.attr]}({', '.join(self.expr(a) for a in args)})"
        if isinstance(f, ast.Name) and f.id in ("min", "max"):
            if len(args) != 2:
                self.fail(node, f"{f.id} of other than two numbers")
            if self.kind(node) == "int":
                a, b = self.expr(args[0]), self.expr(args[1])
                return f"(({a}) {'<' if f.id == 'min' else '>'} ({b}) ? ({a}) : ({b}))"
            return f"f{f.id}({self.expr(args[0])}, {self.expr(args[1])})"
        if isinstance(f, ast.Name) and f.id == "abs":
            return f"{'fabs' if self.kind(args[0]) == 'real' else 'abs'}({self.expr(args[0])})"
        out = self.user_call(node)
        parts = []
        for a in args:
            if self.kind(a) == "array":
                parts.extend(self.array_arg(a))
            else:
                parts.append(self.expr(a))
        return f"{out.cname}({', '.join(parts)})"


# -- the files ----------------------------------------------------------------------------------
def c_identifier(text: str) -> str:
    """A C identifier made of ``text`` (a scenario id): letters, digits and underscores."""
    name = re.sub(r"\W", "_", text).strip("_") or "controller"
    return name if not name[0].isdigit() else f"c_{name}"


def generate(ctrl: DiscreteController, name: str, real: str = "double", title: str = "") -> dict[str, str]:
    """The texts of NAME.h, NAME.c and main.c for ``ctrl`` (see the module docstring)."""
    if real not in REALS:
        raise ParameterError("real", real, "one of " + ", ".join(REALS))
    form = ctrl.form
    prefix = f"{name}"
    up = name.upper()
    tr = Translator(f"{prefix}_map")
    tree = next(n for n in ast.parse(form.source).body if isinstance(n, ast.FunctionDef))
    step = tr.translate("step", ("array", "array", "real", "array", "array", "array"),
                        name="step", tree=tree, resolve=form.functions)
    nc, nm, nu, nw, npar = max(form.nc, 1), form.nm, form.nu, max(form.n_work, 1), form.n_params
    about = f" * {title}\n" if title else ""
    header = f"""/* {name}.h: the sampled-data controller written by oscadapt export-c.
{about} *
 * {type(form.controller).__name__}{'' if form.robust is None else ' with ' + type(form.robust).__name__},
 * Ts = {ctrl.Ts!r}, method "{ctrl.method}", computation delay {ctrl.delay!r} (apply u from t_k + delay).
 * States: {', '.join(form.state_names) or 'none'}. Measured: {', '.join(form.measured_names)}.
 * Each call of {name}_step takes the measurement of t_k = k Ts, writes u_k and advances the
 * states to t_k+1 with the measurement held (docs/sampled.md of oscadapt).
 */
#ifndef {up}_H
#define {up}_H

typedef {real} {name}_real;

#define {up}_NC {form.nc} /* controller states: {', '.join(form.state_names) or 'none'} */
#define {up}_NM {nm} /* measured channels: {', '.join(form.measured_names)} */
#define {up}_NU {nu} /* inputs */

typedef struct {{
    {name}_real c[{nc}]; /* {', '.join(form.state_names) or 'unused'} */
    unsigned long k;   /* the index of the next sample: t_k = k Ts */
}} {name}_state;

/* The initial states of the scenario, k = 0. */
void {name}_init({name}_state *s);
/* Back to the initial states, k = 0. */
void {name}_reset({name}_state *s);
/* u_k from the measurement at t_k; the states advance to t_k+1. */
void {name}_step({name}_state *s, const {name}_real meas[{up}_NM], {name}_real u[{up}_NU]);

#endif
"""
    rows = []
    for e in form.layout:
        for j in range(e.size):
            label = e.name if e.size == 1 else f"{e.name}[{j}]"
            doc = f": {e.doc}" if e.doc and j == 0 else ""
            rows.append(f"    {_real_literal(float(ctrl.vector[e.offset + j]))}, /* p[{e.offset + j}] "
                        f"{label}{doc} */")
    initial = ", ".join(_real_literal(float(v)) for v in ctrl.initial) or "0.0"
    functions = "\n\n".join(f.text for f in tr.order)
    source = f"""/* {name}.c: written by oscadapt export-c; the step map translated from oscadapt's
 * Python declarations (oscadapt.digital). Nothing beyond <math.h>: no malloc, no mutable global.
 */
#include <math.h>

#include "{name}.h"

typedef {name}_real real;

/* The parameter vector: the sampling settings, then every part's parameters by name. */
static const real {up}_P[{npar}] = {{
{chr(10).join(rows)}
}};

/* The initial states: {', '.join(form.state_names) or 'none'}. */
static const real {up}_C0[{nc}] = {{{initial}}};

{functions}

void {name}_init({name}_state *s)
{{
    int i;
    for (i = 0; i < {nc}; i++) {{
        s->c[i] = {up}_C0[i];
    }}
    s->k = 0;
}}

void {name}_reset({name}_state *s)
{{
    {name}_init(s);
}}

void {name}_step({name}_state *s, const {name}_real meas[{up}_NM], {name}_real u[{up}_NU])
{{
    real work[{nw}] = {{0}};
    real t = (real)((double)s->k * (double){up}_P[0]);
    {step.cname}(s->c, {form.nc}, meas, {up}_NM, t, {up}_P, {npar}, work, {nw}, u, {up}_NU);
    s->k++;
}}
"""
    main = f"""/* main.c: reads {nm} numbers a line ({', '.join(form.measured_names)}, the measurement of
 * t_k = k Ts) from stdin and writes u_k, one line each, to stdout. Written by oscadapt export-c.
 */
#include <stdio.h>

#include "{name}.h"

int main(void)
{{
    {name}_state s;
    double v[{up}_NM];
    {name}_real meas[{up}_NM], u[{up}_NU];
    int i;
    {name}_init(&s);
    for (;;) {{
        for (i = 0; i < {up}_NM; i++) {{
            if (scanf("%lf", &v[i]) != 1) {{
                return i == 0 ? 0 : 1;
            }}
            meas[i] = ({name}_real)v[i];
        }}
        {name}_step(&s, meas, u);
        for (i = 0; i < {up}_NU; i++) {{
            printf(i == 0 ? "%.17g" : " %.17g", (double)u[i]);
        }}
        printf("\\n");
    }}
}}
"""
    return {f"{name}.h": header, f"{name}.c": source, "main.c": main}


def export_c(scenario, out, real: str = "double", Ts: float | None = None, method: str | None = None,
             delay: float | None = None, quantization=None) -> list[Path]:
    """Write the C code of ``scenario``'s discrete controller into the folder ``out``.

    ``Ts``, ``method``, ``delay`` and ``quantization`` default to the scenario's sampled
    controller (``controller.sample_period``, ``sample_method``, ``delay``, ``quantization``), so
    the code is the step map its simulation runs; without one, to its ``output_dt`` (0.01 unless
    it says otherwise), ``"exact"``, no delay and no ADC. The folder
    follows :mod:`oscadapt.output`'s policy: created if missing, refused when it holds files
    oscadapt did not write, its own files rewritten. Returns the paths written.
    """
    from ..output import prepare_output_dir, write_text_atomic
    from ..scenarios import Scenario, load_scenario

    if real not in REALS:
        raise ParameterError("real", real, "one of " + ", ".join(REALS))
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    ctable = scenario.data.get("controller", {})
    if Ts is None:
        Ts = ctable.get("sample_period", scenario.data.get("output_dt", 0.01))
    method = ctable.get("sample_method", "exact") if method is None else method
    delay = ctable.get("delay", 0.0) if delay is None else delay
    quantization = ctable.get("quantization") if quantization is None else quantization
    from .controller import discretize

    ctrl = discretize(scenario, Ts, method=method, delay=delay, quantization=quantization, compiled=False)
    texts = generate(ctrl, c_identifier(scenario.id), real=real, title=scenario.title)
    folder = prepare_output_dir(out)
    return [write_text_atomic(folder.file(fname), text) for fname, text in texts.items()]


__all__ = ["REALS", "TranslationError", "Translator", "c_identifier", "export_c", "generate"]

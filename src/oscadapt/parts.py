"""One declaration per model part: parameters by name with their checks, and their packing.

Every model part (catalogue element, damping, plant, controller, command) is a frozen
dataclass whose fields are its parameters, declared with :func:`param`, and whose maths is a
set of static methods written in the subset of Python that numba compiles. Those static methods
take the part's parameters *by name*, as arguments, in field order: a scalar as a float, a vector
or matrix as a flat float array (a matrix row by row).

Both engines derive from this one declaration:

* the reference engine calls the static methods as plain Python with :meth:`Part.args`;
* the compiled engine packs every part's parameters into one flat float vector per segment
  (:meth:`Part.packed`, offsets from :meth:`Part.param_layout`) and generates a module that calls
  the same static methods, compiled by numba, with the arguments sliced out of that vector
  (:mod:`oscadapt.sim.loopcode`).

So a formula, a parameter list and the place of a parameter in the compiled vector each live in
one place; nothing is numbered by hand.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import ParameterError, check_real
from .jitable import helper, register_helpers  # noqa: F401 - the declarations' API

#: The checks :func:`param` knows, with the keyword of :func:`~oscadapt.errors.check_real`
#: that makes each (``negative`` is checked here).
CHECKS = {"real": None, "positive": "positive", "nonnegative": "nonnegative",
          "nonzero": "nonzero", "negative": None}


def param(default: Any = dataclasses.MISSING, check: str = "real", shape: str = "scalar",
          doc: str = "") -> Any:
    """A dataclass field that is a parameter of a model part.

    Parameters
    ----------
    default
        The default value (none: the parameter is required).
    check
        ``"real"``, ``"positive"``, ``"nonnegative"``, ``"nonzero"`` or ``"negative"``, checked
        on construction for scalars (and on every entry of a vector); ``"custom"`` leaves the
        check to the part's ``__post_init__``.
    shape
        ``"scalar"``, ``"vector"`` or ``"matrix"`` (packed row by row).
    doc
        What the parameter means (shown in errors and docs).
    """
    if check not in CHECKS and check != "custom":
        raise ValueError(f"unknown check {check!r}")
    if shape not in ("scalar", "vector", "matrix"):
        raise ValueError(f"unknown shape {shape!r}")
    if not _plain_default(default):
        raise TypeError(f"a parameter's default must be a number, a tuple of numbers (rows of "
                        f"numbers for a matrix) or None, not {type(default).__name__} {default!r:.60}: "
                        "parts are immutable and their defaults are shared by every instance")
    meta = {"check": check, "shape": shape, "doc": doc}
    if isinstance(default, (list, tuple)):
        value = tuple(default)
        return field(default_factory=lambda: value, metadata=meta)
    return field(default=default, metadata=meta)


def _plain_default(value: Any) -> bool:
    """A default a parameter may have: none, None, a number, or a (nested) tuple or list of
    numbers."""
    if value is dataclasses.MISSING or value is None:
        return True
    if isinstance(value, (list, tuple)):
        return all(_plain_default(v) and v is not None for v in value)
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _checked_scalar(name: str, value: Any, check: str) -> float:
    if check == "custom":
        return value
    kwargs = {CHECKS[check]: True} if CHECKS.get(check) else {}
    out = check_real(name, value, **kwargs)
    if check == "negative" and not out < 0:
        raise ParameterError(name, value, "a number < 0")
    return out


def params_of(cls) -> tuple[dataclasses.Field, ...]:
    """The parameter fields of a part class, in declaration order."""
    return tuple(f for f in dataclasses.fields(cls) if f.init and "shape" in f.metadata)


@dataclass(frozen=True)
class Part:
    """Base of every model part: checks its parameters and packs them for the engines.

    Subclasses are frozen dataclasses with fields made by :func:`param`; a subclass that needs
    more than the per-field checks (a matrix that must be positive definite, say) extends
    ``__post_init__`` and calls ``super().__post_init__()`` first.
    """

    def __post_init__(self):
        check_declaration(type(self))
        for f in params_of(type(self)):
            value = getattr(self, f.name)
            check, shape = f.metadata["check"], f.metadata["shape"]
            if shape == "scalar":
                object.__setattr__(self, f.name, _checked_scalar(f.name, value, check))
            elif check != "custom":
                arr = _as_array(f.name, value, shape)
                for entry in arr.ravel():
                    _checked_scalar(f.name, float(entry), check)
                object.__setattr__(self, f.name, tuple(arr.ravel()) if shape == "vector"
                                   else tuple(tuple(row) for row in arr))

    def __getstate__(self) -> dict:
        """The fields and cached packings, without the bound methods (closures do not pickle;
        they are rebuilt on first use)."""
        return {k: v for k, v in self.__dict__.items() if k not in _UNPICKLED}

    # -- packing ----------------------------------------------------------------------------
    def args(self) -> tuple:
        """The parameters as the declared static methods take them (floats and flat arrays;
        made once per part: parts are immutable)."""
        return self._args

    @functools.cached_property
    def _args(self) -> tuple:
        out = []
        for f in params_of(type(self)):
            value = getattr(self, f.name)
            if f.metadata["shape"] == "scalar":
                out.append(float(value))
            else:
                arr = np.ascontiguousarray(np.asarray(value, dtype=float).ravel())
                arr.flags.writeable = False
                out.append(arr)
        return tuple(out)

    def param_layout(self) -> tuple[tuple[str, int, str], ...]:
        """(name, size, shape) of each parameter, in the order of :meth:`packed`."""
        return self._layout

    @functools.cached_property
    def _layout(self) -> tuple[tuple[str, int, str], ...]:
        return tuple((f.name, 1 if f.metadata["shape"] == "scalar"
                      else int(np.asarray(getattr(self, f.name), dtype=float).size),
                      f.metadata["shape"]) for f in params_of(type(self)))

    def packed(self) -> np.ndarray:
        """Every parameter in one flat float vector (the compiled engine's layout; read-only,
        made once per part)."""
        return self._packed

    @functools.cached_property
    def _packed(self) -> np.ndarray:
        parts = [np.atleast_1d(np.asarray(a, dtype=float)).ravel() for a in self.args()]
        out = np.concatenate(parts) if parts else np.zeros(0)
        out.flags.writeable = False
        return out

    def call(self, name: str, *fixed):
        """Call the declared static method ``name`` as plain Python (the reference engine).

        A declared method takes its fixed arguments and then either every parameter of the part
        by name, in field order, or none (see :func:`declared_arity`).
        """
        key = (type(self), name, len(fixed))
        entry = _CALLS.get(key)
        if entry is None:
            entry = _CALLS[key] = (getattr(key[0], name), declared_arity(*key) > len(fixed))
        fn, with_params = entry
        return fn(*fixed, *self._args) if with_params else fn(*fixed)

    def bind(self, name: str, n_fixed: int):
        """The declared static method ``name`` with this part's parameters bound: a callable of
        its ``n_fixed`` fixed arguments only (built once per part and method; the reference
        engine's evaluators call these instead of :meth:`call` in their inner loops)."""
        cache = self.__dict__.setdefault("_bound_methods", {})
        key = (name, n_fixed)
        fn = cache.get(key)
        if fn is None:
            raw = getattr(type(self), name)
            if declared_arity(type(self), name, n_fixed) > n_fixed:
                fn = _with_trailing(raw, n_fixed, self._args)
            else:
                fn = raw
            cache[key] = fn
        return fn

    def structure(self) -> tuple:
        """What the compiled code of this part depends on besides parameter values: its class
        and the sizes of its array parameters."""
        return self._structure

    @functools.cached_property
    def _structure(self) -> tuple:
        return (type(self), tuple(size for _, size, shape in self.param_layout() if shape != "scalar"))


#: Per-part caches of closures, rebuilt after unpickling (:meth:`Part.bind`, element guards).
_UNPICKLED = ("_bound_methods", "_guards")
#: (class, method, number of fixed arguments) -> (function, takes the parameters).
_CALLS: dict[tuple, tuple] = {}


@functools.lru_cache(maxsize=None)
def declared_arity(cls, name: str, n_fixed: int) -> int:
    """How many arguments ``cls``'s declared static method ``name`` takes: ``n_fixed`` or
    ``n_fixed`` plus the number of the part's parameters.

    Raises
    ------
    TypeError
        Naming the part and the method, when it takes any other number (a declaration whose
        parameter list does not match its fields would read the wrong values).

    Cached per class: the reference engine asks on every call of a declared method.
    """
    check_declaration(cls)
    fn = getattr(cls, name)
    try:
        n = len(inspect.signature(fn).parameters)
    except (TypeError, ValueError):
        raise TypeError(f"{cls.__qualname__}.{name} is not a plain function") from None
    n_params = len(params_of(cls))
    if n not in (n_fixed, n_fixed + n_params):
        raise TypeError(f"{cls.__qualname__}.{name} takes {n} arguments: expected {n_fixed} "
                        f"(without parameters) or {n_fixed + n_params} (then "
                        + ", ".join(f.name for f in params_of(cls)) + ")")
    return n


@functools.lru_cache(maxsize=None)
def check_declaration(cls) -> None:
    """Refuse a part class whose declared static methods take its parameters other than as
    their last arguments, by name, in field order (checked once per class, when its first part
    is made: a method reading its parameters in another order would compute with the wrong
    values, and the engines could not tell).

    Raises
    ------
    TypeError
        Naming the part, the method, the parameters it takes and the order expected.
    """
    fields = [f.name for f in params_of(cls)]
    if not fields:
        return
    for klass in cls.__mro__:
        if klass is Part or not issubclass(klass, Part):
            continue
        for name, member in vars(klass).items():
            if not isinstance(member, staticmethod) or getattr(cls, name) is not member.__func__:
                continue
            try:
                names = [p.name for p in inspect.signature(member.__func__).parameters.values()
                         if p.kind is p.POSITIONAL_OR_KEYWORD]
            except (TypeError, ValueError):
                continue
            if not set(names) & set(fields):
                continue
            if names[len(names) - len(fields):] != fields:
                raise TypeError(f"{cls.__qualname__}.{name}({', '.join(names)}) takes the parameters of "
                                f"{cls.__qualname__} out of order: a declared method takes all of them "
                                f"as its last arguments, in field order ({', '.join(fields)}), or none")


def _with_trailing(fn, n_fixed: int, args: tuple):
    """``fn`` with its last arguments fixed to ``args``: a function of the first ``n_fixed``.

    Written out for its arity (the arguments as defaults of a generated function) rather than
    as ``lambda *a: fn(*a, *args)``, which packs and unpacks a tuple on every call: these run
    in the reference engine's inner loop.
    """
    fixed = ", ".join(f"a{k}" for k in range(n_fixed))
    bound = ", ".join(f"p{k}" for k in range(len(args)))
    defaults = ", ".join(f"p{k}=_args[{k}]" for k in range(len(args)))
    source = (f"def make(_fn, _args):\n"
              f"    def bound({fixed}{', ' if fixed else ''}{defaults}):\n"
              f"        return _fn({fixed}{', ' if fixed else ''}{bound})\n"
              f"    return bound\n")
    namespace: dict = {}
    exec(source, namespace)  # noqa: S102 - the text is made here from counts only
    out = namespace["make"](fn, args)
    out.__name__ = out.__qualname__ = f"{getattr(fn, '__name__', 'method')}_bound"
    return out


def _as_array(name: str, value: Any, shape: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(name, value, f"a {shape} of real numbers") from None
    if shape == "vector":
        arr = arr.reshape(-1)
        if arr.size == 0:
            raise ParameterError(name, value, "a non-empty vector of real numbers")
    elif arr.ndim != 2 or arr.size == 0:
        raise ParameterError(name, value, "a non-empty matrix (a list of rows)")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(name, value, f"a {shape} of finite numbers")
    return arr


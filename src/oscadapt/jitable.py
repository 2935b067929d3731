"""The helpers that declared methods call (a law written once and used by several parts):
marked with :func:`helper`, given to numba when it is first needed (:func:`register_helpers`).

The parts' API is :func:`oscadapt.parts.helper`. This module imports nothing of oscadapt, so the
modules compiled into the fast engine's integrator (:mod:`oscadapt.sim.guard_model`) can mark
their helpers without reaching the rest of the package.
"""

from __future__ import annotations

import inspect
import reprlib
import types

#: The helpers marked with :func:`helper`, not yet registered with numba (until the first
#: compilation needs them: :func:`register_helpers`).
_PENDING_HELPERS: list = []
#: Whether numba has been given the helpers (then each new one is given at once).
_HELPERS_REGISTERED = False


def helper(fn):
    """Mark ``fn`` as a helper that declared methods call (a law written once and used by
    several parts, as :mod:`oscadapt.control.nussbaum` does).

    The reference engine calls it as Python; the fast engine compiles it into the methods that
    call it, as numba's ``register_jitable`` does. The registration waits until numba is first
    needed (:func:`register_helpers`), so that a run, a check or a figure on the reference
    engine does not import numba (0.3 to 0.4 s of every command's start). Code that compiles
    declared methods with numba itself calls :func:`register_helpers` first.

    Raises
    ------
    TypeError
        When ``fn`` is not a function written with ``def`` (or ``lambda``) that numba can
        compile: a class, a builtin, a method, an already compiled function, or one taking
        ``**kwargs``.
    """
    if not isinstance(fn, types.FunctionType):
        shown = " ".join(reprlib.repr(fn).split())  # bounded, one line (an array's repr is neither)
        raise TypeError(f"helper: fn = {shown} ({type(fn).__name__}) is not a plain Python function; "
                        "mark the function itself (def ...), not a class, builtin, method or compiled function")
    if any(p.kind is p.VAR_KEYWORD for p in inspect.signature(fn).parameters.values()):
        raise TypeError(f"helper: fn = {fn.__qualname__} takes **kwargs, which numba cannot compile; "
                        "give it positional parameters only")
    if _HELPERS_REGISTERED:
        from numba.extending import register_jitable

        return register_jitable(fn)
    _PENDING_HELPERS.append(fn)
    return fn


def register_helpers() -> None:
    """Give numba every :func:`helper` (called before anything of oscadapt is compiled)."""
    global _HELPERS_REGISTERED
    if _HELPERS_REGISTERED:
        return
    from numba.extending import register_jitable

    for fn in _PENDING_HELPERS:
        register_jitable(fn)
    _PENDING_HELPERS.clear()
    _HELPERS_REGISTERED = True


def bind_copies(owner: str, source: dict, names, primitives: dict, primitive_names, jit=None,
                decisions: dict | None = None, decision_names=(), jits: dict | None = None
                ) -> types.SimpleNamespace:
    """Copies of the functions ``names`` of a module (its globals ``source``) with an engine's
    ``primitives`` (a function for each of ``primitive_names``, no more, no fewer) and, for a
    compiled engine, its compiled ``decisions`` (each of ``decision_names``) in place of the
    module's own, each copy made by ``jit`` when given (a numba decorator; ``jits``: another
    decorator for some names). The copies share the module's code objects: the logic is
    written once, and each engine runs it over its own model of a loop. ``owner`` names the
    functions in errors.

    Raises
    ------
    TypeError
        For a primitive or a decision missing, or not one of those named.
    """
    for what, wanted, given in (("primitives", primitive_names, primitives),
                                ("decisions", decision_names if decisions is not None else (), decisions or {})):
        missing, extra = sorted(set(wanted) - set(given)), sorted(set(given) - set(wanted))
        if missing or extra:
            raise TypeError(f"{owner} {what}: missing {missing}, not among them {extra}")
    namespace = dict(source)
    namespace.update(primitives)
    namespace.update(decisions or {})
    bound = {}
    for name in names:
        fn = source[name]
        copy = types.FunctionType(fn.__code__, namespace, name, fn.__defaults__, fn.__closure__)
        copy.__doc__, copy.__module__, copy.__qualname__ = fn.__doc__, fn.__module__, fn.__qualname__
        make = (jits or {}).get(name, jit)
        bound[name] = make(copy) if make is not None else copy
    namespace.update(bound)  # the copies call each other
    return types.SimpleNamespace(**bound)

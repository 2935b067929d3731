"""Exceptions and warnings of oscadapt.

Every error a user can cause derives from :class:`OscadaptError`, so the CLI can print it as
one line and exit with status 2, while programming errors still show a traceback.
"""

from __future__ import annotations

import math
from typing import Any


class OscadaptError(Exception):
    """Base class of the errors a user can cause (bad input, unknown scenario, ...)."""


class ParameterError(OscadaptError, ValueError):
    """A parameter has a value that is not allowed.

    The message names the parameter, the value given and what is allowed, e.g.
    ``delta = -0.1 is not allowed: expected a number > 0``.
    """

    def __init__(self, name: str, value: Any, allowed: str):
        self.name = name
        self.value = value
        self.allowed = allowed
        super().__init__(f"{name} = {value!r} is not allowed: expected {allowed}")

    def prefixed(self, prefix: str) -> "ParameterError":
        """The same error with the parameter's name qualified by ``prefix`` (a dotted key)."""
        return ParameterError(f"{prefix}.{self.name}" if prefix else self.name, self.value, self.allowed)


class ScenarioError(OscadaptError, ValueError):
    """A scenario file or scenario id cannot be used (unknown id, malformed TOML, unknown key)."""


class SimulationError(OscadaptError, RuntimeError):
    """A simulation cannot go on for a reason other than divergence (e.g. Zeno switching)."""


class DivergenceWarning(UserWarning):
    """A simulation diverged; the trajectory up to the divergence is kept."""


def check_real(name: str, value: Any, *, positive: bool = False, nonnegative: bool = False,
               nonzero: bool = False) -> float:
    """Return ``value`` as a finite float, or raise :class:`ParameterError` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        try:
            import numpy as np

            if isinstance(value, np.generic) and np.isrealobj(value):
                value = value.item()
            else:
                raise TypeError
        except TypeError:
            raise ParameterError(name, value, "a real number") from None
    given, value = value, float(value)
    if not math.isfinite(value):
        raise ParameterError(name, given, "a finite number")
    if positive and not value > 0:
        raise ParameterError(name, given, "a number > 0")
    if nonnegative and not value >= 0:
        raise ParameterError(name, given, "a number >= 0")
    if nonzero and value == 0:
        raise ParameterError(name, given, "a non-zero number")
    return value

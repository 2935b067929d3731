"""Exceptions and warnings of oscadapt.

Every error a user can cause derives from :class:`OscadaptError`, so the CLI can print it as
one line and exit with status 2, while programming errors still show a traceback. Values in
messages are shown by :func:`shown`: on one line and cut short, whatever their size.
"""

from __future__ import annotations

import math
import reprlib
import sys
from typing import Any

import numpy as np

_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxdict, _REPR.maxlist, _REPR.maxtuple = 3, 6, 4, 4
_REPR.maxstring, _REPR.maxlong, _REPR.maxother = 60, 40, 80
#: The largest magnitude a float holds; larger integers are refused, never overflow.
FLOAT_MAX = sys.float_info.max


def shown(value: Any) -> str:
    """``value`` as an error message shows it: a repr on one line and at most about 100
    characters (long lists, strings and integers are cut with ``...``), arrays as lists."""
    if isinstance(value, np.ndarray):
        if value.size > 36:
            return f"<a {' x '.join(map(str, value.shape))} array>"
        value = value.tolist()
    return _REPR.repr(value)


class OscadaptError(Exception):
    """Base class of the errors a user can cause (bad input, unknown scenario, ...)."""

    def within(self, where: str) -> "OscadaptError":
        """The same error (same class and attributes) with its message prefixed by ``where``."""
        exc = type(self).__new__(type(self))
        exc.__dict__.update(self.__dict__)
        exc.args = (f"{where}: {self}",)
        return exc


class ParameterError(OscadaptError, ValueError):
    """A parameter has a value that is not allowed.

    The message names the parameter, the value given (see :func:`shown`) and what is allowed,
    e.g. ``delta = -0.1 is not allowed: expected a number > 0``.
    """

    def __init__(self, name: str, value: Any, allowed: str):
        self.name = name
        self.value = value
        self.allowed = allowed
        super().__init__(f"{name} = {shown(value)} is not allowed: expected {allowed}")

    def prefixed(self, prefix: str) -> "ParameterError":
        """The same error with the parameter's name qualified by ``prefix`` (a dotted key)."""
        return ParameterError(f"{prefix}.{self.name}" if prefix else self.name, self.value, self.allowed)


class DesignError(OscadaptError, ValueError):
    """A plant violates an assumption of Theorem 1 (the message says which, with numbers)."""


class ScenarioError(OscadaptError, ValueError):
    """A scenario file or scenario id cannot be used (unknown id, malformed TOML, unknown key)."""


class BudgetError(OscadaptError, ValueError):
    """A run would pass a size limit (samples, steps, memory); the message names the number
    and the key that raises the limit. Raised before anything runs."""


class OutputError(OscadaptError, OSError):
    """An output file or folder cannot be written (the message names the file)."""


class SimulationError(OscadaptError, RuntimeError):
    """A simulation cannot be run as asked (an error of the engine's input, not a run that
    stopped: those return their trajectory with the status "diverged" or "failed")."""


class AnalysisError(OscadaptError, ValueError):
    """The describing-function analysis does not apply (two non-linearities in the loop, a
    forced loop, no periodic response of an element at the amplitude asked, ...); the message
    says why."""


class DivergenceWarning(UserWarning):
    """A simulation diverged or stopped early; the trajectory up to there is kept."""


class SweepWarning(UserWarning):
    """A sweep recovered from a fault and goes on: a chunk file that is corrupt or from another
    sweep (its runs are recomputed), or a figure that could not be drawn (the dataset is kept)."""


class CacheWarning(UserWarning):
    """The compiled-code cache could not be used as it is (a corrupt entry, a folder that
    cannot be written): the code is compiled again, elsewhere if need be, and the run goes on."""


def check_real(name: str, value: Any, *, positive: bool = False, nonnegative: bool = False,
               nonzero: bool = False) -> float:
    """Return ``value`` (a Python or numpy real number) as a finite float, or raise
    :class:`ParameterError` naming ``name``."""
    if isinstance(value, np.generic) and isinstance(value, (np.integer, np.floating)):
        value = value.item()
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(name, value, "a real number")
    if isinstance(value, int) and abs(value) > FLOAT_MAX:
        raise ParameterError(name, value, f"a number of magnitude at most {FLOAT_MAX:.4g}")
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


#: The largest integer option (the compiled engine holds them as 64-bit integers).
INT_MAX = 2**63 - 1


def check_integer(name: str, value: Any, minimum: int = 0, maximum: int | None = INT_MAX) -> int:
    """Return ``value`` as an int in [``minimum``, ``maximum``] (no upper bound for ``None``): a
    Python or numpy integer, or a float with an exactly integral value (``1000.0``, as an array
    of overrides gives it); else :class:`ParameterError`."""
    allowed = (f"an integer in [{minimum}, {maximum}]" if maximum is not None
               else f"an integer >= {minimum}")
    if isinstance(value, np.generic) and isinstance(value, (np.integer, np.floating)):
        value = value.item()
    given = value
    if isinstance(value, float) and math.isfinite(value) and value.is_integer():
        value = int(value)
    if (isinstance(value, bool) or not isinstance(value, int) or value < minimum
            or (maximum is not None and value > maximum)):
        raise ParameterError(name, given, allowed)
    return value

"""Describing functions of the catalogue's elements and the limit cycles they predict.

:func:`describing_function` gives N(A, omega) of any element (closed forms where they exist,
else the first harmonic of the element's event-located periodic response);
:func:`limit_cycles` closes a scenario's fixed loop through its one non-linearity and finds
where G(j omega) meets -1/N(A), with Loeb's stability criterion. See docs/analysis.md.
"""

from .describing import (CLOSED_FORMS, PeriodicResponse, describing_function,
                         numerical_describing_function, periodic_response, switching_threshold)

__all__ = ["CLOSED_FORMS", "PeriodicResponse", "describing_function",
           "numerical_describing_function", "periodic_response", "switching_threshold"]

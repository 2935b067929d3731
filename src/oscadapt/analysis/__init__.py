"""Describing functions of the catalogue's elements and the limit cycles they predict.

:func:`describing_function` gives N(A, omega) of any element (closed forms where they exist,
else the first harmonic of the element's event-located periodic response);
:func:`limit_cycles` closes a scenario's fixed loop through its one non-linearity and finds
where G(j omega) meets -1/N(A), with Loeb's stability criterion. See docs/analysis.md.
"""

from .check import Check, Oscillation, check_prediction, fixed_scenario, measure_oscillation
from .describing import (CLOSED_FORMS, PeriodicResponse, describing_function,
                         numerical_describing_function, periodic_response, switching_threshold)
from .limitcycles import (FixedLoop, LimitCycle, Prediction, damping_describing_function,
                          fixed_loop, harmonic_balance, limit_cycles, plot_prediction)
from .study import add_predictions, cycle_study, plot_cycle_study, predicted_cycle

__all__ = ["CLOSED_FORMS", "Check", "add_predictions", "cycle_study", "plot_cycle_study",
           "predicted_cycle", "FixedLoop", "LimitCycle", "Oscillation", "PeriodicResponse",
           "Prediction", "check_prediction", "damping_describing_function", "describing_function",
           "fixed_loop", "fixed_scenario", "harmonic_balance", "limit_cycles",
           "measure_oscillation", "numerical_describing_function", "periodic_response",
           "plot_prediction", "switching_threshold"]

"""Controllers (the adaptive law, its Nussbaum-gain form for an unknown sign of b, and the
linear baseline) and commands."""

from .adaptive import AdaptiveStateFeedback, LinearStateFeedback
from .command import COMMANDS, Constant, Sine
from .design import DesignError, DesignReport, check_theorem1
from .nussbaum import NussbaumOutputFeedback, NussbaumStateFeedback, nussbaum_corollary2
from .theorem1 import (
    OutputFeedbackAdaptive, companion, corollary1, corollary2, lyapunov_P, row_from_poles, theorem1,
)

__all__ = ["AdaptiveStateFeedback", "COMMANDS", "Constant", "DesignError", "DesignReport",
           "LinearStateFeedback", "NussbaumOutputFeedback", "NussbaumStateFeedback",
           "OutputFeedbackAdaptive", "Sine", "check_theorem1", "companion",
           "corollary1", "corollary2", "lyapunov_P", "nussbaum_corollary2", "row_from_poles",
           "theorem1"]

"""Controllers (the adaptive law and the linear baseline) and commands."""

from .adaptive import AdaptiveStateFeedback, LinearStateFeedback
from .command import COMMANDS, Constant, Sine
from .design import DesignError, DesignReport, check_theorem1
from .theorem1 import (
    OutputFeedbackAdaptive, companion, corollary1, corollary2, lyapunov_P, row_from_poles, theorem1,
)

__all__ = ["AdaptiveStateFeedback", "COMMANDS", "Constant", "DesignError", "DesignReport",
           "LinearStateFeedback", "OutputFeedbackAdaptive", "Sine", "check_theorem1", "companion",
           "corollary1", "corollary2", "lyapunov_P", "row_from_poles", "theorem1"]

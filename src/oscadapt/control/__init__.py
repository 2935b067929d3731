"""Controllers (the adaptive law and the linear baseline) and commands."""

from .adaptive import AdaptiveStateFeedback, LinearStateFeedback
from .command import COMMANDS, Constant, Sine

__all__ = ["AdaptiveStateFeedback", "COMMANDS", "Constant", "LinearStateFeedback", "Sine"]

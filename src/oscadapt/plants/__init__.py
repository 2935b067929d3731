"""Plants: the oscillator family and the stick-slip friction model."""

from .base import Plant, Slot
from .oscillator import DAMPING, LinearDamping, Oscillator, VanDerPolDamping
from .stickslip import StickSlip

__all__ = ["DAMPING", "LinearDamping", "Oscillator", "Plant", "Slot", "StickSlip", "VanDerPolDamping"]

"""Plants: the oscillator family and the stick-slip friction model."""

from .base import Plant, Slot
from .oscillator import DAMPING, LinearDamping, Oscillator, VanDerPolDamping
from .statespace import CallablePlant, CanonicalPlant, LinearPlant
from .stickslip import StickSlip

__all__ = ["CallablePlant", "CanonicalPlant", "DAMPING", "LinearPlant", "LinearDamping", "Oscillator", "Plant", "Slot", "StickSlip", "VanDerPolDamping"]

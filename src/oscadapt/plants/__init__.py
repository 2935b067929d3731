"""Plants: the oscillator family and the stick-slip friction model."""

from .base import Slot, SlotPlant
from .oscillator import DAMPING, LinearDamping, Oscillator, VanDerPolDamping
from .statespace import CallablePlant, CanonicalPlant, LinearPlant
from .stickslip import StickSlip

__all__ = ["CallablePlant", "CanonicalPlant", "DAMPING", "LinearPlant", "LinearDamping", "Oscillator", "Slot", "SlotPlant", "StickSlip", "VanDerPolDamping"]

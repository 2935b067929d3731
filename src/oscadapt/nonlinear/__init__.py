"""The non-linearity catalogue and the hybrid-element protocol the engines read."""

from .base import CATALOGUE, SLIDE, Guard, HybridElement
from .catalogue import (
    BoucWen, Cubic, Deadzone, HysteresisRelay, IdealRelay, Identity, Linear, LinearPlusRelay,
    OddQuadratic, Play, PrandtlIshlinskii, RateSign, Saturation, Sign, Tanh, make_element,
)

__all__ = [
    "CATALOGUE", "SLIDE", "BoucWen", "Guard", "HybridElement", "Cubic", "Deadzone",
    "HysteresisRelay", "IdealRelay", "Identity", "Linear", "LinearPlusRelay", "OddQuadratic",
    "Play", "PrandtlIshlinskii", "RateSign", "Saturation", "Sign", "Tanh", "make_element",
]

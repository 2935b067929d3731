"""The non-linearity catalogue and the hybrid-element protocol the engines read."""

from .base import CATALOGUE, SLIDE, Guard, HybridElement
from .catalogue import (
    Cubic, Deadzone, HysteresisRelay, IdealRelay, Identity, Linear, LinearPlusRelay, OddQuadratic,
    Play, RateSign, Saturation, Sign, make_element,
)

__all__ = [
    "CATALOGUE", "SLIDE", "Guard", "HybridElement", "Cubic", "Deadzone", "HysteresisRelay",
    "IdealRelay", "Identity", "Linear", "LinearPlusRelay", "OddQuadratic", "Play", "RateSign",
    "Saturation", "Sign", "make_element",
]

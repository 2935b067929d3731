"""The closed loop of a state-space plant with the general adaptive controller (Theorem 1).

Same engine-facing interface as :class:`~oscadapt.sim.closedloop.ClosedLoop`:
``y = [plant states..., K (row by row), phi]``; its only hybrid slots are the gates of a robust
law (:mod:`oscadapt.control.robust`), which adapts on the performance variable z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..control.command import Constant
from ..control.theorem1 import OutputFeedbackAdaptive, as_vector
from ..errors import ParameterError
from .closedloop import HybridLoop


@dataclass(frozen=True, eq=False)
class StateSpaceLoop(HybridLoop):
    """A state-space plant (LinearPlant, CanonicalPlant, CallablePlant) under Theorem 1's law,
    with an optional robust modification of its update (``robust``)."""

    plant: object
    controller: OutputFeedbackAdaptive
    command: object = Constant(0.0)
    adapting: bool = True
    robust: object = None
    lyapunov: object = None  # Theorem 1's V when the scenario has a [model] (control.lyapunov)
    noise: object = None  # a SineSum, one channel per plant state: the controller measures x + n
    disturbance: object = None  # a one-channel SineSum, into the input or a state's derivative
    disturbance_enters: str = "input"
    sampling: object = None  # a Sampling: the controller sampled (its robust law in its step map)

    def __post_init__(self):
        object.__setattr__(self, "robust_slots", self._robust_gates() if self.sampling is None else ())
        object.__setattr__(self, "gate_slots", self.robust_slots)
        object.__setattr__(self, "slots", self.robust_slots)
        n = len(self.plant.state_names)
        if self.noise is not None and self.noise.channels != n:
            raise ParameterError("noise", f"{self.noise.channels} channel(s)", f"{n}, one per plant state")
        enters = self.disturbance_enters
        if enters == "input" and self.disturbance is not None and self.plant.nu != 1:
            raise ParameterError("disturbance.enters", enters, "the name of a plant state (a plant with "
                                 f"{self.plant.nu} inputs has no single matched input)")
        if enters != "input" and enters not in self.plant.state_names:
            raise ParameterError("disturbance.enters", enters,
                                 "\"input\" or a state of the plant: " + ", ".join(self.plant.state_names))
        ctrl = self.controller
        if not isinstance(ctrl, OutputFeedbackAdaptive):
            raise ParameterError("controller", type(ctrl).__name__, "a Theorem 1 controller (theorem1, corollary1, corollary2)")
        n = len(self.plant.state_names)
        y, z = self.plant.measured(0.0, np.zeros(n), self.command)
        if ctrl.nu != self.plant.nu:
            raise ParameterError("controller", f"{ctrl.nu} input(s)", f"{self.plant.nu} input(s), as the plant has")
        if y.size != ctrl.ny:
            raise ParameterError("controller.Lambda", f"{ctrl.ny} x {ctrl.ny}", f"{y.size} x {y.size} (y has {y.size} entries)")
        if z.size != ctrl.nz:
            raise ParameterError("controller.M", f"{ctrl.nu} x {ctrl.nz}", f"{ctrl.nu} x {z.size} (z has {z.size} entries)")

    @property
    def state_names(self) -> tuple[str, ...]:
        return (tuple(self.plant.state_names) + tuple(self.controller.state_names)
                + self.sample_state_names)

    @property
    def n_plant(self) -> int:
        return len(self.plant.state_names)

    required_initial = ()

    @property
    def extra_state_names(self) -> tuple[str, ...]:
        """The controller's states besides K and phi (the Nussbaum argument k), by name."""
        ctrl = self.controller
        return tuple(ctrl.state_names[ctrl.nu * (ctrl.ny + 1):])

    @property
    def initial_keys(self) -> tuple[str, ...]:
        """The keys an ``[initial]`` table may have: ``x`` or the plant's state names, K, phi
        and the controller's other states."""
        return ("x", *self.plant.state_names, "K", "phi", *self.extra_state_names)

    def initial_vector(self, initial: dict) -> np.ndarray:
        """y(0) from ``initial``: ``x`` (the plant state, or r, rdot, ... by name), ``K``, ``phi``
        and the controller's other states by name."""
        n = self.n_plant
        if "x" in initial:
            x0 = as_vector("initial.x", initial["x"], n)
        else:
            x0 = np.array([float(initial.get(name, 0.0)) for name in self.plant.state_names])
        extra = {name: initial[name] for name in self.extra_state_names if name in initial}
        y0 = np.concatenate([x0, self.controller.initial_state(initial.get("K"), initial.get("phi"), **extra)])
        return np.concatenate([y0, self.sample_initial(y0)])

    @property
    def _element_offset(self) -> int:
        return len(self.state_names)

    # -- evaluation (the rest is HybridLoop's) ---------------------------------------------
    def evaluate(self, t, y, modes=(), mems=()):
        """(dy, the gates' inputs, their input rates) at (t, y) in the discrete state."""
        dy, _, v, _, vd = self._wiring.evaluate(t, np.asarray(y, dtype=float), modes, mems, False)
        return dy, v, vd

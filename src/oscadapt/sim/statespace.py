"""The closed loop of a state-space plant with the general adaptive controller (Theorem 1).

Same engine-facing interface as :class:`~oscadapt.sim.closedloop.ClosedLoop`, with no hybrid
slots: ``y = [plant states..., K (row by row), phi]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..control.command import Constant
from ..control.theorem1 import OutputFeedbackAdaptive, as_vector
from ..errors import ParameterError


@dataclass(frozen=True, eq=False)
class StateSpaceLoop:
    """A state-space plant (LinearPlant, CanonicalPlant, CallablePlant) under Theorem 1's law."""

    plant: object
    controller: OutputFeedbackAdaptive
    command: object = Constant(0.0)
    adapting: bool = True

    slots = ()

    def __post_init__(self):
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
        return tuple(self.plant.state_names) + tuple(self.controller.state_names)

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
        return np.concatenate([x0, self.controller.initial_state(initial.get("K"), initial.get("phi"), **extra)])

    def derivative(self, t, y, modes=(), mems=()) -> np.ndarray:
        n = self.n_plant
        x, c = y[:n], y[n:]
        yy, zz = self.plant.measured(t, x, self.command)
        u = self.controller.control(yy, c)
        dx = self.plant.derivative(t, x, u)
        dc = self.controller.derivative(yy, zz, c) if self.adapting else np.zeros(c.size)
        return np.concatenate([dx, dc])

    def slot_inputs(self, t, y, modes, mems):
        return [], []

    def with_sliding(self, t, y, modes, mems):
        return list(mems)

    def outputs(self, t, y, modes=(), mems=()) -> dict[str, float]:
        n = self.n_plant
        x, c = y[:n], y[n:]
        yy, zz = self.plant.measured(t, x, self.command)
        u = self.controller.control(yy, c)
        row = {}
        if self.plant.state_names[0] == "r":  # command following: the error and the command
            rd = self.command.derivatives(t, 1)
            row.update({"r_des": rd[0], "rdot_des": rd[1]})
            row.update({f"x{i + 1}": v for i, v in enumerate(yy)})
        else:
            row.update({f"y{i + 1}": v for i, v in enumerate(yy)})
        row.update({"u": u[0]} if u.size == 1 else {f"u{i + 1}": v for i, v in enumerate(u)})
        return row

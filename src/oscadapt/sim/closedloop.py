"""The closed loop: plant + controller + command, evaluated in a given discrete state.

The closed loop's continuous state is ``y = [plant states..., controller states..., element
states...]`` (the internal states of the slots' elements, e.g. Bouc-Wen's z, in slot order); its
discrete state is, per slot, the element's mode and memory (for a sliding slot, the memory
holds the Filippov equivalent unit value). The slots are the plant's, then the gates of the
controller's robust law (:mod:`oscadapt.control.robust`), whose outputs switch adaptation. Engines own the time loop; this class
only says what the vector field, the element inputs and the outputs are at ``(t, y)``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..control.robust import GatedSaturation, HoldGate
from ..errors import ParameterError
from ..nonlinear import SLIDE, Saturation
from ..plants.base import Slot

#: Relative step of the central differences used for sliding (equivalent values).
_FD_STEP = 1e-7


class HybridLoop:
    """What both closed loops share about their slots (the plant's elements and the robust
    law's gates): guard values, rates along the flow and sliding, from the loop's
    ``slots``, ``_slot_values(t, y)``, ``slot_inputs(t, y, modes, mems)``, ``derivative`` and
    the offset ``_element_offset`` of the elements' internal states in y."""

    def _robust_gates(self) -> tuple:
        """The slots of the robust law's gates (none without a law)."""
        if self.robust is None:
            return ()
        return tuple(Slot(name, el, "controller")
                     for name, el in self.robust.gates(tuple(self.controller.state_names)))

    def _robust_values(self, e, c) -> list[float]:
        """The inputs of the robust law's gates at error ``e`` and gains ``c``."""
        v = np.zeros(len(self.robust_slots))
        if v.size:
            self.robust.call("values", np.asarray(e, dtype=float), np.asarray(c, dtype=float), v)
        return v.tolist()

    def _robust_update(self, e, c, dc: np.ndarray, w_gates, vd: np.ndarray) -> None:
        """The robust law applied to the update ``dc`` (in place), given its gates' outputs;
        writes the gates' input rates (the update before the law) into ``vd``."""
        if self.robust is None:
            return
        e, c = np.asarray(e, dtype=float), np.asarray(c, dtype=float)
        nr = len(self.robust_slots)
        if nr and self.robust.declares("rates"):
            self.robust.call("rates", e, c, dc, vd[:nr])
        self.robust.call("modify", e, c, dc, np.asarray(w_gates[:nr], dtype=float))

    def element_states(self, y) -> list[np.ndarray]:
        """Each slot's internal states (empty arrays for elements without)."""
        k = self._element_offset
        out = []
        for s in self.slots:
            n = len(s.element.state_names())
            out.append(np.asarray(y[k:k + n], dtype=float))
            k += n
        return out

    def switching_value(self, i, t, y, modes, mems) -> float:
        """The quantity whose sign slot ``i`` switches on (its input, or its input's rate)."""
        el = self.slots[i].element
        if el.uses_rate:
            v, vdot = self.slot_inputs(t, y, modes, mems)
            return el.switching_value(v[i], vdot[i])
        return self._slot_values(t, y)[i]

    def guard_value(self, i, guard, t, y, modes, mems) -> float:
        """The value of slot ``i``'s ``guard`` at (t, y)."""
        z = self.element_states(y)[i]
        if guard.on_rate:
            v, vdot = self.slot_inputs(t, y, modes, mems)
            return guard.surface(v[i], vdot[i], mems[i], z)
        return guard.surface(self._slot_values(t, y)[i], 0.0, mems[i], z)

    def rate_along_flow(self, fn, t, y, modes, mems) -> float:
        """d/dt of ``fn(t, y)`` along the flow of the discrete state, by central differences."""
        f = self.derivative(t, y, modes, mems)
        scale = max(1.0, abs(t), float(np.max(np.abs(y))))
        eps = _FD_STEP * scale / max(float(np.max(np.abs(f))), 1.0)
        y = np.asarray(y, dtype=float)
        return (fn(t + eps, y + eps * f) - fn(t - eps, y - eps * f)) / (2.0 * eps)

    def switching_rate(self, i, t, y, modes, mems) -> float:
        """d/dt of slot ``i``'s switching value along the flow."""
        return self.rate_along_flow(lambda tt, yy: self.switching_value(i, tt, yy, modes, mems),
                                    t, y, modes, mems)

    def equivalent_unit(self, i, t, y, modes, mems) -> float:
        """Filippov's equivalent value alpha of sliding slot ``i``: the convex combination of
        the fields of modes -1 and +1 that is tangent to the switching surface."""
        lo = list(modes)
        hi = list(modes)
        lo[i], hi[i] = -1, 1
        a = self.switching_rate(i, t, y, lo, mems)
        b = self.switching_rate(i, t, y, hi, mems)
        if a == b:
            return 0.0
        return -1.0 + 2.0 * a / (a - b)

    def with_sliding(self, t, y, modes, mems) -> list[float]:
        """``mems`` with every sliding slot's entry set to its current equivalent value."""
        out = list(mems)
        for i, mode in enumerate(modes):
            if mode == SLIDE and self.slots[i].element.slides:
                out[i] = self.equivalent_unit(i, t, y, modes, out)
        return out


@dataclass(frozen=True)
class ClosedLoop(HybridLoop):
    """A plant, a controller and a command, with adaptation on or held.

    The tracking error is x = [r - r_des, r' - r_des'] (section 3, eq. (26)). ``robust`` is a
    :class:`~oscadapt.control.robust.RobustLaw` that modifies the adaptive update;
    ``hold_when_saturated`` freezes the update while the plant's input saturation is at a limit
    (the saturation's kink is then located by the hold's gate, :class:`GatedSaturation`).
    ``noise`` (a two-channel :class:`~oscadapt.control.signals.SineSum`) is added to the error
    the controller measures; ``disturbance`` (one channel) to the plant's input
    (``disturbance_enters = "input"``) or to the derivative of the plant state it names.
    """

    plant: object
    controller: object
    command: object
    adapting: bool = True
    robust: object = None
    hold_when_saturated: bool = False
    noise: object = None
    disturbance: object = None
    disturbance_enters: str = "input"

    def __post_init__(self):
        if self.controller.n != 2:
            raise ParameterError("controller", f"order {self.controller.n}",
                                 "a controller for the 2 error states [x1, x2] of this plant")
        gates = self._robust_gates()
        object.__setattr__(self, "robust_slots", gates)
        if self.hold_when_saturated:
            sat = next((s.element for s in self.plant.slots
                        if s.name == "input" and isinstance(s.element, Saturation)), None)
            if sat is None:
                raise ParameterError("controller.hold_when_saturated", True,
                                     "a plant whose input map is a saturation "
                                     "(plant.input = { kind = \"saturation\", limit = ... })")
            gates += (Slot("hold", HoldGate(sat.limit), "u"),)
            object.__setattr__(self, "plant", dataclasses.replace(
                self.plant, input_map=GatedSaturation(sat.limit)))
        object.__setattr__(self, "gate_slots", gates)
        if self.noise is not None and self.noise.channels != 2:
            raise ParameterError("noise", f"{self.noise.channels} channel(s)", "2, one per error state")
        enters = self.disturbance_enters
        if enters != "input" and enters not in self.plant.state_names:
            raise ParameterError("disturbance.enters", enters,
                                 "\"input\" or a state of the plant: " + ", ".join(self.plant.state_names))
        object.__setattr__(self, "slots", tuple(self.plant.slots) + gates)

    @property
    def state_names(self) -> tuple[str, ...]:
        return (tuple(self.plant.state_names) + tuple(self.controller.state_names)
                + self.element_state_names)

    @property
    def element_state_names(self) -> tuple[str, ...]:
        """The slots' internal states, named ``<slot>_<state>``."""
        return tuple(f"{s.name}_{name}" for s in self.slots for name in s.element.state_names())

    @property
    def n_plant(self) -> int:
        return len(self.plant.state_names)

    @property
    def _element_offset(self) -> int:
        return self.n_plant + len(self.controller.state_names)

    #: Initial values a scenario must give.
    required_initial = ("r", "rdot")

    @property
    def initial_keys(self) -> tuple[str, ...]:
        """The keys an ``[initial]`` table may have: the state names."""
        return self.state_names

    def initial_vector(self, initial: dict) -> np.ndarray:
        """y(0) from initial values by state name (absent ones are 0)."""
        return np.array([float(initial.get(name, 0.0)) for name in self.state_names])

    # -- evaluation --------------------------------------------------------------------------
    def _split(self, t, y):
        """(plant states, controller states, command derivatives, the error x the controller
        measures: the true error plus the noise)."""
        npl = self.n_plant
        nc = len(self.controller.state_names)
        yp = y[:npl]
        c = y[npl:npl + nc]
        rd = self.command.derivatives(t)
        x = (yp[0] - rd[0], yp[1] - rd[1])
        if self.noise is not None:
            n = self.noise.value(t)
            x = (x[0] + n[0], x[1] + n[1])
        return yp, c, rd, x

    def _measured_rate(self, t, dyp, rd):
        """x' as the controller measures it (the true error's rate plus the noise's)."""
        xdot = (dyp[0] - rd[1], dyp[1] - rd[2])
        if self.noise is not None:
            n = self.noise.value(t, 1)
            xdot = (xdot[0] + n[0], xdot[1] + n[1])
        return xdot

    def _plant_input(self, t, u, k: int = 0) -> float:
        """The k-th derivative of the input the plant receives (u, or u' for k = 1, plus a
        matched disturbance)."""
        if self.disturbance is not None and self.disturbance_enters == "input":
            return u + float(self.disturbance.value(t, k)[0])
        return u

    def _gate_values(self, x, c, u) -> list[float]:
        """The inputs of the gates: the robust law's, then the hold's."""
        out = self._robust_values(x, c)
        if self.hold_when_saturated:
            out.append(float(self.gate_slots[-1].element.call("signal", float(u))))
        return out

    def _slot_values(self, t, y):
        """The elements' inputs at (t, y) (they do not depend on the modes)."""
        yp, c, rd, x = self._split(t, y)
        u = self.controller.control(x, c)
        return self.plant.slot_values(yp, self._plant_input(t, u)) + self._gate_values(x, c, u)

    def adaptation(self, x, c, modes, w_gates) -> tuple[np.ndarray, np.ndarray]:
        """(c', the gates' input rates): the controller's update, modified by the robust law
        and held while the input saturates (``hold_when_saturated``, the last gate)."""
        vd = np.zeros(len(self.gate_slots))
        if not (self.adapting and len(c)):
            return np.zeros(len(c)), vd
        dc = np.array(self.controller.derivative(x, c), dtype=float)
        self._robust_update(x, c, dc, w_gates, vd)
        if self.hold_when_saturated:
            dc *= w_gates[-1]
        return dc, vd

    def evaluate(self, t, y, modes, mems):
        """(dy, u, v, w, vd of the gates) at (t, y): derivative, control, element inputs and
        outputs, and the gates' input rates."""
        yp, c, rd, x = self._split(t, y)
        zs = self.element_states(y)
        u = self.controller.control(x, c)
        up = self._plant_input(t, u)
        v = self.plant.slot_values(yp, up) + self._gate_values(x, c, u)
        w = [s.element.output(modes[i], v[i], mems[i], zs[i]) for i, s in enumerate(self.slots)]
        nps = len(self.plant.slots)
        dyp = self.plant.derivative(yp, up, w[:nps])
        if self.disturbance is not None and self.disturbance_enters != "input":
            dyp[self.plant.state_names.index(self.disturbance_enters)] += float(self.disturbance.value(t)[0])
        dc, vd_gates = self.adaptation(x, c, modes, w[nps:])
        dz = []
        if self.element_state_names:
            xdot = self._measured_rate(t, dyp, rd)
            udot = self._plant_input(t, self.controller.control_rate(x, xdot, c, dc), 1)
            vdot = self.plant.slot_rates(yp, dyp, up, udot)
            for i, s in enumerate(self.plant.slots):
                dz.extend(s.element.state_rates(modes[i], mems[i], zs[i], v[i], vdot[i]).tolist())
        return list(dyp) + list(dc) + dz, u, v, w, vd_gates

    def derivative(self, t, y, modes, mems) -> np.ndarray:
        """dy/dt at (t, y) in the discrete state (modes, mems)."""
        return np.asarray(self.evaluate(t, y, modes, mems)[0])

    def slot_inputs(self, t, y, modes, mems):
        """(v, vdot) of every slot: inputs and their rates along the flow."""
        dy, u, v, w, vd_gates = self.evaluate(t, y, modes, mems)
        yp, c, rd, x = self._split(t, y)
        npl = self.n_plant
        xdot = self._measured_rate(t, dy, rd)
        udot = self._plant_input(t, self.controller.control_rate(x, xdot, c, dy[npl:npl + len(c)]), 1)
        return v, self.plant.slot_rates(yp, dy[:npl], self._plant_input(t, u), udot) + vd_gates.tolist()

    def outputs(self, t, y, modes, mems) -> dict[str, float]:
        """The named signals of one output sample."""
        dy, u, v, w, _ = self.evaluate(t, y, modes, mems)
        yp, c, rd, x = self._split(t, y)
        row = {"r_des": rd[0], "rdot_des": rd[1], "x1": yp[0] - rd[0], "x2": yp[1] - rd[1], "u": u}
        row.update(self.controller.fixed_gains())
        row.update(self.plant.outputs(yp, self._plant_input(t, u), w[:len(self.plant.slots)]))
        if self.disturbance is not None:
            row["d"] = float(self.disturbance.value(t)[0])
        return row

"""The closed loop: plant + controller + command, evaluated in a given discrete state.

The closed loop's continuous state is ``y = [plant states..., controller states..., element
states...]`` (the internal states of the slots' elements, e.g. Bouc-Wen's z, in slot order); its
discrete state is, per slot, the element's mode and memory (for a sliding slot, the memory
holds the Filippov equivalent unit value). The slots are the plant's, then the gates of the
controller's robust law (:mod:`oscadapt.control.robust`), whose outputs switch adaptation. Engines own the time loop; this class
only says what the vector field, the element inputs and the outputs are at ``(t, y)``.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

from ..control.robust import GatedSaturation, HoldGate
from ..errors import ParameterError
from ..nonlinear import Saturation
from ..plants.base import Slot


#: Up to this many states (a vector) :func:`magnitude` reduces a Python list: numpy's reduction costs about
#: 2.5 us whatever the size, four times the list's for a loop's few states.
_SMALL = 32


def magnitude(y: np.ndarray) -> float:
    """max |y_i| of a float array (the scale of the hybrid tolerances; nan where any y_i is).

    Evaluated at every step end and on every guard's dense output, so a small state is reduced
    as a list."""
    if y.ndim != 1 or y.size > _SMALL:
        return float(np.abs(y).max())
    values = y.tolist()
    m = max(map(abs, values))
    if math.isnan(sum(values)) and any(map(math.isnan, values)):  # max() skips a nan
        return math.nan
    return m


class HybridLoop:
    """What both closed loops share: a change of command, the robust law's gates, the sampled
    controller's instants and where the slots' internal states are in y (from the loop's ``slots`` and the offset
    ``_element_offset``). The hybrid semantics over the slots (guards' values, their rates along
    the flow, sliding) are :mod:`oscadapt.sim.transitions`', from the loop's
    ``_slot_values(t, y)``, ``slot_inputs(t, y, modes, mems)`` and ``derivative``."""

    def with_command(self, command) -> "HybridLoop":
        """The same loop following ``command`` (a smooth command between two jumps of the
        loop's own: see :meth:`oscadapt.control.command.Command.between`)."""
        new = copy.copy(self)
        object.__setattr__(new, "command", command)
        new.__dict__.pop("_wiring", None)
        return new

    @functools.cached_property
    def _wiring(self):
        """The loop's generated functions run as plain Python (:class:`~oscadapt.sim.loopcode.PlainLoop`)."""
        from .loopcode import PlainLoop

        return PlainLoop(self)

    # -- evaluation: the generated loop functions, run as plain Python -----------------------
    def _slot_values(self, t, y):
        """The slots' inputs at (t, y) (they do not depend on the modes)."""
        return self._wiring.values(t, np.asarray(y, dtype=float))

    def derivative(self, t, y, modes=(), mems=()) -> np.ndarray:
        """dy/dt at (t, y) in the discrete state (modes, mems)."""
        return self._wiring.field(t, np.asarray(y, dtype=float), modes, mems)

    def slot_inputs(self, t, y, modes, mems):
        """(v, vdot) of every slot: inputs and their rates along the flow."""
        return self._wiring.slot_inputs(t, np.asarray(y, dtype=float), modes, mems)

    def outputs(self, t, y, modes=(), mems=()) -> dict[str, float]:
        """The named signals of one output sample (the true outputs; the input the loop
        applied)."""
        return self._wiring.outputs(t, np.asarray(y, dtype=float), modes, mems)

    def measured(self, t, y) -> list[np.ndarray]:
        """What the controller measures at (t, y), noise included: the error [x1, x2] (the
        oscillator family), or y and z (a state-space plant)."""
        return self._wiring.measured(t, np.asarray(y, dtype=float))

    def _robust_gates(self) -> tuple:
        """The slots of the robust law's gates (none without a law)."""
        if self.robust is None:
            return ()
        return tuple(Slot(name, el, "controller")
                     for name, el in self.robust.gates(tuple(self.controller.state_names)))

    def __getstate__(self) -> dict:
        """The fields, without what is rebuilt on first use (the bound wiring, the discrete
        controller: closures do not pickle)."""
        return {k: v for k, v in self.__dict__.items() if k not in ("_wiring", "discrete")}

    # -- a sampled controller (``sampling``: oscadapt.sim.sampling) ------------------------------
    @property
    def _nu(self) -> int:
        """The number of control inputs."""
        return getattr(self.controller, "nu", 1)

    @functools.cached_property
    def sample_state_names(self) -> tuple[str, ...]:
        """What a sampled controller keeps between instants, after the loop's other states
        (none without sampling): the held input, the states it advanced to for the next
        instant, and, with a delay, the input on its way."""
        if self.sampling is None:
            return ()
        nu = self._nu
        inputs = lambda what: (what,) if nu == 1 else tuple(f"{what}{i + 1}" for i in range(nu))  # noqa: E731
        return (inputs("u_held") + tuple(f"{name}_next" for name in self.controller.state_names)
                + (inputs("u_next") if self.sampling.delay > 0.0 else ()))

    def sample_initial(self, y0: np.ndarray) -> np.ndarray:
        """The sampled controller's own states at the start, from the loop's other states
        ``y0``: no u has arrived (0), and the next states are the controller's states."""
        if self.sampling is None:
            return np.zeros(0)
        npl, nc, nu = self.n_plant, len(self.controller.state_names), self._nu
        pending = nu if self.sampling.delay > 0.0 else 0
        return np.concatenate([np.zeros(nu), y0[npl:npl + nc], np.zeros(pending)])

    @functools.cached_property
    def discrete(self):
        """The sampled controller (:func:`oscadapt.digital.discretize` of this loop), or None."""
        if self.sampling is None:
            return None
        from ..digital import discretize

        s = self.sampling
        return discretize(self, s.period, s.method, s.delay, s.quantization_table(),
                          adapt_from=s.adapt_from, compiled=False)

    def at_event(self, t: float, y: np.ndarray, events: tuple[str, ...]) -> np.ndarray:
        """The state just after the time ``events`` at t (``y`` is not changed): at a sample
        instant the controller takes the states it advanced to at the last one, measures,
        computes u (held, or sent on its way with a delay) and advances its states for the next
        instant; at the arrival of a delayed u it is held (the loop functions' ``loop_sample``)."""
        return self._wiring.at_event(t, np.asarray(y, dtype=float), events)

    def element_states(self, y) -> list[np.ndarray]:
        """Each slot's internal states (empty arrays for elements without)."""
        y = np.asarray(y, dtype=float)
        return [y[lo:hi] for lo, hi in self._element_ranges]

    def element_range(self, i: int) -> tuple[int, int]:
        """Where slot ``i``'s internal states are in y (``lo == hi`` for none)."""
        return self._element_ranges[i]

    @functools.cached_property
    def _element_ranges(self) -> tuple[tuple[int, int], ...]:
        out, k = [], self._element_offset
        for s in self.slots:
            n = len(s.element.state_names())
            out.append((k, k + n))
            k += n
        return tuple(out)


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
    With ``sampling`` (a :class:`~oscadapt.sim.sampling.Sampling`) the controller is its
    discrete form (:mod:`oscadapt.digital`), robust law and hold included, stepped at the
    sample instants (:meth:`at_event`); between them u and the controller states are constant.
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
    sampling: object = None

    def __post_init__(self):
        if self.controller.n != 2:
            raise ParameterError("controller", f"order {self.controller.n}",
                                 "a controller for the 2 error states [x1, x2] of this plant")
        # a sampled controller's robust law and hold are in its step map: no gates
        gates = self._robust_gates() if self.sampling is None else ()

        object.__setattr__(self, "robust_slots", gates)
        if self.hold_when_saturated:
            sat = next((s.element for s in self.plant.slots
                        if s.name == "input" and isinstance(s.element, Saturation)), None)
            if sat is None:
                raise ParameterError("controller.hold_when_saturated", True,
                                     "a plant whose input map is a saturation "
                                     "(plant.input = { kind = \"saturation\", limit = ... })")
            object.__setattr__(self, "hold_limit", float(sat.limit))
            if self.sampling is None:
                gates += (Slot("hold", HoldGate(sat.limit), "u"),)
                object.__setattr__(self, "plant", dataclasses.replace(
                    self.plant, input_map=GatedSaturation(sat.limit)))
        else:
            object.__setattr__(self, "hold_limit", None)
        object.__setattr__(self, "gate_slots", gates)
        if self.noise is not None and self.noise.channels != 2:
            raise ParameterError("noise", f"{self.noise.channels} channel(s)", "2, one per error state")
        enters = self.disturbance_enters
        if enters != "input" and enters not in self.plant.state_names:
            raise ParameterError("disturbance.enters", enters,
                                 "\"input\" or a state of the plant: " + ", ".join(self.plant.state_names))
        object.__setattr__(self, "slots", tuple(self.plant.slots) + gates)

    @functools.cached_property
    def state_names(self) -> tuple[str, ...]:
        return (tuple(self.plant.state_names) + tuple(self.controller.state_names)
                + self.element_state_names + self.sample_state_names)

    @functools.cached_property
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
        """The keys an ``[initial]`` table may have: the state names (not a sampled
        controller's own, which start from the controller's states)."""
        return self.state_names[:len(self.state_names) - len(self.sample_state_names)]

    def initial_vector(self, initial: dict) -> np.ndarray:
        """y(0) from initial values by state name (absent ones are 0; a sampled controller's
        own states after them, :meth:`~HybridLoop.sample_initial`)."""
        n = len(self.state_names) - len(self.sample_state_names)
        y0 = np.array([float(initial.get(name, 0.0)) for name in self.state_names[:n]])
        return np.concatenate([y0, self.sample_initial(y0)])

    # -- evaluation (the rest is HybridLoop's) ---------------------------------------------
    def evaluate(self, t, y, modes, mems, rates: bool = False):
        """(dy, u, v, w, vd) at (t, y) in the discrete state (modes, mems): the derivative, the
        control, the slots' inputs and outputs, and the slots' input rates (those of the gates
        and of elements with states only, unless ``rates``)."""
        dy, u, v, w, vd = self._wiring.evaluate(t, np.asarray(y, dtype=float), modes, mems, rates)
        return dy, float(u[0]), v, w, vd

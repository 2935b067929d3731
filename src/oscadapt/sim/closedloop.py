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

    def _robust_gates(self) -> tuple:
        """The slots of the robust law's gates (none without a law)."""
        if self.robust is None:
            return ()
        return tuple(Slot(name, el, "controller")
                     for name, el in self.robust.gates(tuple(self.controller.state_names)))

    def _robust_values(self, e, c, v: np.ndarray) -> None:
        """The inputs of the robust law's gates at error ``e`` and gains ``c`` (float arrays),
        into ``v``."""
        if len(self.robust_slots):
            self.robust.bind("values", 3)(e, c, v)

    def _robust_update(self, e, c, dc: np.ndarray, w_gates, vd: np.ndarray) -> None:
        """The robust law applied to the update ``dc`` (in place) at error ``e`` and gains
        ``c`` (float arrays), given its gates' outputs ``w_gates``; writes the gates' input rates
        (the update before the law) into ``vd``."""
        if self.robust is None:
            return
        nr = len(self.robust_slots)
        if nr and self.robust.declares("rates"):
            self.robust.bind("rates", 4)(e, c, dc, vd[:nr])
        self.robust.bind("modify", 4)(e, c, dc, w_gates[:nr])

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
        instant; at the arrival of a delayed u it is held."""
        from .sampling import APPLY, SAMPLE

        y = np.array(y, dtype=float)
        npl, nc, nu = self.n_plant, len(self.controller.state_names), self._nu
        iu = len(self.state_names) - len(self.sample_state_names)
        c, held, nxt = y[npl:npl + nc], y[iu:iu + nu], y[iu + nu:iu + nu + nc]
        pending = y[iu + nu + nc:iu + 2 * nu + nc]
        for event in events:
            if event == APPLY:
                held[:] = pending
            elif event == SAMPLE:
                c[:] = nxt
                ctrl = self.discrete
                meas = ctrl.form.measure(self, t, y)
                nxt[:] = c
                u = np.zeros(nu)
                ctrl.form.python(nxt, meas, t, ctrl.vector, np.zeros(max(ctrl.form.n_work, 1)), u)
                (pending if self.sampling.delay > 0.0 else held)[:] = u
        return y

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

    # -- evaluation --------------------------------------------------------------------------
    @functools.cached_property
    def _wiring(self) -> "_Wiring":
        return _Wiring(self)

    def _slot_values(self, t, y):
        """The elements' inputs at (t, y) (they do not depend on the modes)."""
        return self._wiring.values(t, np.asarray(y, dtype=float))[0].tolist()

    def evaluate(self, t, y, modes, mems, rates: bool = False):
        """(dy, u, v, w, vd) at (t, y) in the discrete state (modes, mems): the derivative, the
        control, the slots' inputs and outputs, and the slots' input rates (those of the gates
        only, unless ``rates``)."""
        return self._wiring.evaluate(t, np.asarray(y, dtype=float), modes, mems, rates)

    def derivative(self, t, y, modes, mems) -> np.ndarray:
        """dy/dt at (t, y) in the discrete state (modes, mems)."""
        return self._wiring.evaluate(t, np.asarray(y, dtype=float), modes, mems, False)[0]

    def slot_inputs(self, t, y, modes, mems):
        """(v, vdot) of every slot: inputs and their rates along the flow."""
        _, _, v, _, vd = self._wiring.evaluate(t, np.asarray(y, dtype=float), modes, mems, True)
        return v.tolist(), vd.tolist()

    def adaptation(self, x, c, modes, w_gates) -> tuple[np.ndarray, np.ndarray]:
        """(c', the gates' input rates): the controller's update at error ``x`` and gains
        ``c``, modified by the robust law and held while the input saturates
        (``hold_when_saturated``, the last gate), given the gates' outputs ``w_gates``."""
        c = np.asarray(c, dtype=float)
        dc = np.zeros(c.size)
        vd = np.zeros(len(self.gate_slots))
        self._wiring.adapt_into(np.asarray(x, dtype=float), c, dc, np.asarray(w_gates, dtype=float), vd)
        return dc, vd

    def outputs(self, t, y, modes, mems) -> dict[str, float]:
        """The named signals of one output sample."""
        return self._wiring.outputs(t, np.asarray(y, dtype=float), modes, mems)


#: The internal states of an element without any.
_NO_STATES = np.zeros(0)
_NO_STATES.flags.writeable = False


class _Wiring:
    """A :class:`ClosedLoop`'s wiring with every declared method bound to its parameters
    (:meth:`oscadapt.parts.Part.bound`), built once per loop: what the reference engine
    evaluates at every right-hand side, guard and sample.

    Every call allocates its own arrays (nothing is shared between calls, so loops may be
    evaluated from several threads).
    """

    def __init__(self, loop: ClosedLoop):
        plant, ctrl = loop.plant, loop.controller
        self.loop = loop
        self.npl, self.nc = len(plant.state_names), len(ctrl.state_names)
        self.nps, self.ns = len(plant.slots), len(loop.slots)
        self.nr = len(loop.robust_slots)
        self.ny = len(loop.state_names)
        self.level = loop.command.bind("level", 2)
        self.noise = loop.noise.bind("level", 4) if loop.noise is not None else None
        dist = loop.disturbance
        self.disturbance = dist.bind("level", 4) if dist is not None else None
        self.matched = dist is not None and loop.disturbance_enters == "input"
        self.dist_state = (plant.state_names.index(loop.disturbance_enters)
                           if dist is not None and not self.matched else -1)
        self.feedback = ctrl.bind("feedback", 2)
        self.feedback_rate = ctrl.bind("feedback_rate", 4)
        self.adapt = ctrl.bind("adapt", 3) if self.nc else None
        # a sampled controller: u held in y, the states constant between instants
        self.iu = (len(loop.state_names) - len(loop.sample_state_names)) if loop.sampling is not None else -1
        self.adapting = loop.adapting and self.nc > 0 and self.iu < 0
        self.inputs = plant.bind("inputs", 3)
        self.input_rates = plant.bind("input_rates", 5)
        self.field = plant.bind("field", 5)
        self.extras = plant.bind("extras", 5)
        self.laws = tuple(sp.bind("law", 1) for sp in plant.subparts())
        self.hold = loop.gate_slots[-1].element.bind("signal", 1) if loop.hold_when_saturated else None
        self.elements = tuple(s.element for s in loop.slots)
        self.maps = tuple(el.bind("map", 4) for el in self.elements)
        self.z_ranges = loop._element_ranges
        self.state_rates = tuple((i, el.bind("rates", 6)) for i, el in enumerate(self.elements[:self.nps])
                                 if el.state_names())
        self.n_extras = len(plant.extra_names)
        self._memories = None

    # -- pieces ------------------------------------------------------------------------------
    def memories(self, mems) -> list[np.ndarray]:
        """Each slot's memory as the declared methods take it (float arrays, read-only: made
        again only when the memories change, which is at switches)."""
        key = tuple(mems)
        cached = self._memories
        if cached is not None and cached[0] == key:
            return cached[1]
        arrays = [el.memory_array(m) for el, m in zip(self.elements, mems)]
        for a in arrays:
            a.flags.writeable = False
        self._memories = (key, arrays)
        return arrays

    def _measured(self, t, k: int, e0: float, e1: float) -> np.ndarray:
        """The error (k = 0) or its rate (k = 1) as the controller measures it: the true
        ``[e0, e1]`` plus the noise's k-th derivative."""
        if self.noise is None:
            return np.array((e0, e1))
        return np.array((e0 + self.noise(t, k, 0, 2), e1 + self.noise(t, k, 1, 2)))

    def _error(self, t, y):
        """(r_des, r_des', x as the controller measures it, its controller states c)."""
        r0, r1 = float(self.level(t, 0)), float(self.level(t, 1))
        y0, y1 = y[:2].tolist()  # Python floats: cheaper to subtract and to make an array of
        return r0, r1, self._measured(t, 0, y0 - r0, y1 - r1), y[self.npl:self.npl + self.nc]

    def _values(self, t, y, x, c):
        """(u, the plant's input, the slots' inputs v)."""
        u = float(self.feedback(x, c)) if self.iu < 0 else float(y[self.iu])
        up = u + float(self.disturbance(t, 0, 0, 1)) if self.matched else u
        v = np.zeros(self.ns)
        self.inputs(y[:self.npl], up, v)
        if self.nr:
            self.loop._robust_values(x, c, v[self.nps:self.nps + self.nr])
        if self.hold is not None:
            v[self.ns - 1] = float(self.hold(u))
        return u, up, v

    def values(self, t, y):
        """(the slots' inputs v, u) at (t, y) (they do not depend on the modes)."""
        _, _, x, c = self._error(t, y)
        u, _, v = self._values(t, y, x, c)
        return v, u

    def _outputs(self, modes, mem_arrays, y, v) -> np.ndarray:
        w = np.empty(self.ns)
        for i, fn in enumerate(self.maps):
            lo, hi = self.z_ranges[i]
            w[i] = fn(modes[i], mem_arrays[i], y[lo:hi] if hi > lo else _NO_STATES, v[i])
        return w

    def adapt_into(self, x, c, dc, w_gates, vd_gates) -> None:
        """The update at (x, c) into ``dc``, modified by the robust law (the gates' outputs
        ``w_gates``; their input rates into ``vd_gates``) and held while the input saturates
        (the last gate)."""
        if not self.adapting:
            return
        self.adapt(x, c, dc)
        self.loop._robust_update(x, c, dc, w_gates, vd_gates)
        if self.hold is not None:
            dc *= w_gates[-1]

    def evaluate(self, t, y, modes, mems, rates: bool):
        """(dy, u, v, w, vd): see :meth:`ClosedLoop.evaluate`."""
        r0, r1, x, c = self._error(t, y)
        u, up, v = self._values(t, y, x, c)
        npl, nc = self.npl, self.nc
        yp = y[:npl]
        w = self._outputs(modes, self.memories(mems), y, v)
        aux = np.empty(len(self.laws))
        for k, law in enumerate(self.laws):
            aux[k] = float(law(yp))
        dy = np.zeros(self.ny)
        dyp = dy[:npl]
        self.field(yp, up, w[:self.nps], aux, dyp)
        if self.dist_state >= 0:
            dyp[self.dist_state] += float(self.disturbance(t, 0, 0, 1))
        vd = np.zeros(self.ns)
        dc = dy[npl:npl + nc]
        if self.adapting:
            self.adapt_into(x, c, dc, w[self.nps:], vd[self.nps:])
        if rates or self.state_rates:
            xdot = self._measured(t, 1, dyp[0] - r1, dyp[1] - float(self.level(t, 2)))
            udot = float(self.feedback_rate(x, xdot, c, dc)) if self.iu < 0 else 0.0
            if self.matched:
                udot = udot + float(self.disturbance(t, 1, 0, 1))
            self.input_rates(yp, dyp, up, udot, vd[:self.nps])
            mem_arrays = self.memories(mems) if self.state_rates else None
            for i, fn in self.state_rates:
                lo, hi = self.z_ranges[i]
                fn(int(modes[i]), mem_arrays[i], y[lo:hi], v[i], vd[i], dy[lo:hi])
        return dy, u, v, w, vd

    def outputs(self, t, y, modes, mems) -> dict[str, float]:
        """The named signals of one output sample."""
        r0, r1, x, c = self._error(t, y)
        u, up, v = self._values(t, y, x, c)
        yp = y[:self.npl]
        w = self._outputs(modes, self.memories(mems), y, v)
        row = {"r_des": r0, "rdot_des": r1, "x1": float(yp[0] - r0), "x2": float(yp[1] - r1), "u": u}
        row.update(self.loop.controller.fixed_gains())
        aux = np.array([float(law(yp)) for law in self.laws])
        out = np.zeros(self.n_extras)
        self.extras(yp, up, w[:self.nps], aux, out)
        row.update(zip(self.loop.plant.extra_names, out.tolist()))
        if self.disturbance is not None:
            row["d"] = float(self.disturbance(t, 0, 0, 1))
        return row

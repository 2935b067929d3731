"""From a :class:`~oscadapt.sim.schedule.Schedule` to the flat arrays of the compiled kernel.

The description objects (plants, catalogue elements, controllers, commands) are read here and
nowhere else in the fast engine; the layout is :mod:`oscadapt.sim.fast.codes`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...control import AdaptiveStateFeedback, Constant, LinearStateFeedback, Sine
from ...errors import SimulationError
from ...plants import LinearDamping, Oscillator, StickSlip, VanDerPolDamping
from ..closedloop import ClosedLoop
from ..schedule import Schedule
from . import codes as C

#: Named outputs of each plant kind after the states and r_des, rdot_des, x1, x2, u.
PLANT_OUTPUTS = {C.PLANT_OSCILLATOR: ("f_u",), C.PLANT_STICKSLIP: ("zeta", "F_f")}
LOOP_OUTPUTS = ("r_des", "rdot_des", "x1", "x2", "u")
#: The fixed gains a linear controller reports, so its runs have an adaptive run's columns.
LINEAR_GAIN_OUTPUTS = ("K1", "K2", "phi")
_STICKSLIP_FIELDS = (
    (C.FP_SS_M, "m"), (C.FP_SS_K, "k"), (C.FP_SS_L, "L"), (C.FP_SS_A0, "a0"), (C.FP_SS_A1, "a1"),
    (C.FP_SS_A2, "a2"), (C.FP_SS_TAU_K, "tau_k"), (C.FP_SS_TAU_R, "tau_r"), (C.FP_SS_KS, "ks"),
    (C.FP_SS_DS, "ds"), (C.FP_SS_VS, "v_s"),
)


@dataclass(frozen=True)
class Encoded:
    """A schedule as the kernel's arrays, with the names needed to read its output back.

    Attributes
    ----------
    ip : ndarray of int64, shape (nseg, N_IP)
        Codes per segment.
    fp : ndarray of float64, shape (nseg, N_FP)
        Parameters per segment.
    tseg : ndarray, shape (nseg + 1,)
        Segment boundaries.
    ts : ndarray
        Output sample times (``Schedule.sample_times()``).
    y0 : ndarray
        Initial state.
    opt : ndarray, shape (N_OPT,)
        rtol, atol, divergence bound, max events, max step, method (``METHOD_*``).
    state_names, columns, slot_names
        Names of the states, of the kernel's output columns, and of the two slots.
    """

    ip: np.ndarray
    fp: np.ndarray
    tseg: np.ndarray
    ts: np.ndarray
    y0: np.ndarray
    opt: np.ndarray
    state_names: tuple[str, ...]
    columns: tuple[str, ...]
    slot_names: tuple[str, ...]


def _unsupported(what: str, obj, supported) -> SimulationError:
    names = ", ".join(supported)
    return SimulationError(f"the fast engine supports {what} {names}, not "
                           f"{type(obj).__name__}; use engine='reference'")


def _encode_element(element, ip: np.ndarray, fp: np.ndarray, ip_col: int, fp_col: int) -> None:
    try:
        code, fields = C.ELEMENTS[getattr(element, "kind", None)]
    except (KeyError, TypeError):
        raise _unsupported("the catalogue elements", element, C.ELEMENTS) from None
    ip[ip_col] = code
    for k, name in enumerate(fields):
        fp[fp_col + k] = getattr(element, name)


def encode_loop(loop: ClosedLoop) -> tuple[np.ndarray, np.ndarray]:
    """The integer codes and float parameters of one closed loop.

    Kinds are matched exactly (``type(x) is``), so a subclass or a new plant, controller or
    command kind is refused rather than misread.

    Raises
    ------
    SimulationError
        For a plant, damping, element, controller or command the kernel has no code for (the
        message names what the fast engine supports and points to ``engine='reference'``).
    """
    ip = np.zeros(C.N_IP, dtype=np.int64)
    fp = np.zeros(C.N_FP)
    plant = loop.plant
    if type(plant) is Oscillator:
        ip[C.IP_PLANT] = C.PLANT_OSCILLATOR
        fp[C.FP_MASS] = plant.mass
        fp[C.FP_B] = plant.b
        if type(plant.damping) is LinearDamping:
            ip[C.IP_DAMPING] = C.DAMPING_LINEAR
            fp[C.FP_DAMP] = plant.damping.c
        elif type(plant.damping) is VanDerPolDamping:
            ip[C.IP_DAMPING] = C.DAMPING_VANDERPOL
            fp[C.FP_DAMP] = plant.damping.eps
        else:
            raise _unsupported("the dampings", plant.damping, ("LinearDamping", "VanDerPolDamping"))
    elif type(plant) is StickSlip:
        ip[C.IP_PLANT] = C.PLANT_STICKSLIP
        for col, name in _STICKSLIP_FIELDS:
            fp[col] = getattr(plant, name)
    else:
        raise _unsupported("the plants", plant, ("Oscillator", "StickSlip"))
    _encode_element(plant.slots[0].element, ip, fp, C.IP_EL0, C.FP_EL0)
    _encode_element(plant.slots[1].element, ip, fp, C.IP_EL1, C.FP_EL1)

    ctrl = loop.controller
    if type(ctrl) is AdaptiveStateFeedback:
        ip[C.IP_CTRL] = C.CTRL_ADAPTIVE
        (g00, g01), (g10, g11) = ctrl.gain
        fp[C.FP_CTRL:C.FP_CTRL + 7] = (ctrl.m[0], ctrl.m[1], g00, g01, g10, g11, ctrl.lam)
    elif type(ctrl) is LinearStateFeedback:
        ip[C.IP_CTRL] = C.CTRL_LINEAR
        fp[C.FP_CTRL:C.FP_CTRL + 2] = ctrl.gains
    else:
        raise _unsupported("the controllers", ctrl, ("AdaptiveStateFeedback", "LinearStateFeedback"))
    ip[C.IP_ADAPTING] = int(bool(loop.adapting))

    cmd = loop.command
    if type(cmd) is Constant:
        ip[C.IP_CMD] = C.CMD_CONSTANT
        fp[C.FP_CMD] = cmd.value
    elif type(cmd) is Sine:
        ip[C.IP_CMD] = C.CMD_SINE
        fp[C.FP_CMD:C.FP_CMD + 4] = (cmd.amplitude, cmd.omega, cmd.phase, cmd.offset)
    else:
        raise _unsupported("the commands", cmd, ("Constant", "Sine"))
    return ip, fp


def encode_schedule(schedule: Schedule) -> Encoded:
    """The kernel's arrays for ``schedule``."""
    segs = schedule.segments
    ip = np.zeros((len(segs), C.N_IP), dtype=np.int64)
    fp = np.zeros((len(segs), C.N_FP))
    prev = None
    for k, seg in enumerate(segs):
        ip[k], fp[k] = encode_loop(seg.loop)
        ip[k, C.IP_RECONCILE] = int(prev is not None and seg.loop is not prev)
        prev = seg.loop
    if len(set(ip[:, C.IP_PLANT])) > 1 or len(set(ip[:, C.IP_CTRL])) > 1:
        raise SimulationError("the fast engine needs the same plant and controller kinds in every "
                              "segment (the state vector cannot change during a run)")
    tseg = np.array([segs[0].t_start] + [s.t_end for s in segs], dtype=float)
    opts = schedule.options
    method = C.METHOD_RODAS4 if opts.method in C.IMPLICIT_METHODS else C.METHOD_DP5
    opt = np.array([opts.rtol, opts.atol, opts.divergence_bound, float(opts.max_events),
                    opts.max_step, float(method)])
    names = tuple(schedule.state_names)
    gains = LINEAR_GAIN_OUTPUTS if ip[0, C.IP_CTRL] == C.CTRL_LINEAR else ()
    columns = names + LOOP_OUTPUTS + gains + PLANT_OUTPUTS[int(ip[0, C.IP_PLANT])]
    return Encoded(ip=ip, fp=fp, tseg=tseg, ts=schedule.sample_times(), y0=schedule.y0(), opt=opt,
                   state_names=names, columns=columns,
                   slot_names=tuple(s.name for s in segs[0].loop.slots))

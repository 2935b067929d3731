"""From validated scenario data to the objects the engines run.

The catalogue's dataclasses are the schema: a table's keys must be the fields of the class its
``kind`` names; missing required fields, unknown keys and bad values are errors that name the
dotted key and what is allowed.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ..control import COMMANDS, AdaptiveStateFeedback, LinearStateFeedback
from ..control.design import DesignError, check_theorem1
from ..control.lyapunov import LyapunovFunction
from ..control.nussbaum import NussbaumStateFeedback, nussbaum_corollary2
from ..control.robust import ROBUST, robust_law
from ..control.signals import band_limited_noise, disturbance
from ..control.theorem1 import corollary1, corollary2, lyapunov_P, theorem1
from ..errors import ParameterError, ScenarioError, shown
from ..nonlinear import CATALOGUE
from ..plants import DAMPING, Oscillator, StickSlip
from ..plants.statespace import CanonicalPlant, LinearPlant
from ..sim.closedloop import ClosedLoop
from ..sim.statespace import StateSpaceLoop
from .schema import table as _table


def _kind(table: dict, path: str, allowed) -> str:
    if "kind" not in table:
        raise ScenarioError(f"{path}.kind is missing: expected one of {', '.join(sorted(allowed))}")
    kind = table["kind"]
    if not isinstance(kind, str) or kind not in allowed:
        raise ScenarioError(f"{path}.kind = {shown(kind)} is not allowed: expected one of "
                            + ", ".join(sorted(allowed)))
    return kind


def construct(cls, table: dict, path: str):
    """``cls(**table)`` with the table's keys checked against the dataclass fields of ``cls``."""
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    kwargs = {}
    for key, value in table.items():
        if key == "kind":
            continue
        if key not in fields:
            raise ScenarioError(f"{path}.{key} is not a known key: expected one of "
                                + ", ".join(sorted(set(fields) | {"kind"})))
        kwargs[key] = value
    for name, f in fields.items():
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING and name not in kwargs:
            raise ScenarioError(f"{path}.{name} is missing")
    try:
        return cls(**kwargs)
    except ParameterError as exc:
        raise exc.prefixed(path) from None
    except TypeError as exc:
        raise ScenarioError(f"{path}: {exc}") from None


def build_element(table: Any, path: str):
    """A catalogue element from a ``{kind = ..., params...}`` table."""
    table = _table(table, path)
    return construct(CATALOGUE[_kind(table, path, CATALOGUE)], table, path)


PLANT_KINDS = ("oscillator", "stick_slip", "linear", "canonical")
STATE_SPACE_PLANTS = {"linear": LinearPlant, "canonical": CanonicalPlant}


def build_plant(table: Any, path: str = "plant"):
    table = _table(table, path)
    kind = _kind(table, path, PLANT_KINDS)
    if kind == "stick_slip":
        return construct(StickSlip, table, path)
    if kind in STATE_SPACE_PLANTS:
        return construct(STATE_SPACE_PLANTS[kind], table, path)
    known = {"kind", "mass", "b", "damping", "stiffness", "input"}
    for key in table:
        if key not in known:
            raise ScenarioError(f"{path}.{key} is not a known key: expected one of " + ", ".join(sorted(known)))
    if "stiffness" not in table:
        raise ScenarioError(f"{path}.stiffness is missing (a table with a kind, e.g. kind = \"linear\")")
    if "b" not in table:
        raise ScenarioError(f"{path}.b is missing")
    damping_table = _table(table.get("damping", {"kind": "linear", "c": 0.0}), f"{path}.damping")
    damping = construct(DAMPING[_kind(damping_table, f"{path}.damping", DAMPING)], damping_table,
                        f"{path}.damping")
    kwargs = dict(stiffness=build_element(table["stiffness"], f"{path}.stiffness"), damping=damping,
                  input_map=build_element(table.get("input", {"kind": "identity"}), f"{path}.input"))
    try:
        return Oscillator(b=table["b"], mass=table.get("mass", 1.0), **kwargs)
    except ParameterError as exc:
        raise exc.prefixed(path) from None


CONTROLLER_KINDS = ("adaptive", "linear")
GENERAL_CONTROLLERS = {
    "theorem1": ({"M", "Gamma", "Lambda", "lambda"}, set()),
    "corollary1": ({"Gamma", "Lambda", "lambda"}, {"B", "P", "A_s", "R"}),
    "corollary2": ({"Lambda", "lambda"}, {"sign_b", "a_s", "poles", "R", "Gamma"}),
}


def build_general_controller(table: dict, path: str, plant):
    """A Theorem 1 controller (``theorem1``, ``corollary1``, ``corollary2``) and adapt_from."""
    kind = _kind(table, path, GENERAL_CONTROLLERS)
    if kind == "corollary2" and isinstance(table.get("sign_b"), str):
        return build_nussbaum_controller(table, path)
    required, optional = GENERAL_CONTROLLERS[kind]
    _check_keys(table, path, required, optional | {"robust"})
    try:
        if kind == "theorem1":
            ctrl = theorem1(table["M"], table["Gamma"], table["Lambda"], table["lambda"])
        elif kind == "corollary1":
            B = table.get("B", getattr(plant, "B", None))
            if B is None:
                raise ScenarioError(f"{path}.B is missing (the plant has no B to take it from)")
            if "P" in table:
                P = table["P"]
            elif "A_s" in table:
                P = lyapunov_P(table["A_s"], table.get("R", np.eye(np.shape(table["A_s"])[0])))
            else:
                raise ScenarioError(f"{path}: give P, or A_s (and R) to compute it")
            ctrl = corollary1(B, P, table["Gamma"], table["Lambda"], table["lambda"])
        else:
            ctrl = corollary2(table.get("sign_b", 1), table["Lambda"], table["lambda"], a_s=table.get("a_s"),
                              poles=table.get("poles"), R=table.get("R"), Gamma=table.get("Gamma", 1.0))
    except ParameterError as exc:
        raise exc.prefixed(path) from None
    except DesignError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    return ctrl, adapt_from(table, path)


#: The keys of a controller table that choose its robust modification (any adaptive kind).
ROBUST_KEYS = ("robust", "hold_when_saturated")


def build_robust(table: dict, path: str, controller):
    """The robust law of ``table["robust"]`` (None without one) for ``controller``'s gains."""
    if "robust" not in table:
        return None
    where = f"{path}.robust"
    rtable = dict(_table(table["robust"], where))
    kind = _kind(rtable, where, ROBUST)
    names = tuple(controller.state_names)
    n_phi = sum(name.startswith("phi") for name in names)
    cls = ROBUST[kind]
    allowed = {f.name for f in dataclasses.fields(cls) if f.init}
    for key in rtable:
        if key != "kind" and key not in allowed:
            raise ScenarioError(f"{where}.{key} is not a known key: expected one of "
                                + ", ".join(sorted(allowed | {"kind"})))
    rtable.pop("kind")
    for key in sorted(allowed - {"K0", "phi0"}):
        if key not in rtable:
            raise ScenarioError(f"{where}.{key} is missing")
    try:
        return robust_law(kind, len(names) - n_phi, n_phi, **rtable)
    except ParameterError as exc:
        raise exc.prefixed(where) from None


NOISE_KEYS = {"kind", "amplitude", "bandwidth", "seed", "components"}
DISTURBANCE_KEYS = {"sines": {"amplitudes", "frequencies", "phases"}, "constant": {"value"}}


def _known(table: dict, path: str, allowed: set, required: set) -> None:
    """A table's keys: each one of ``allowed`` (else an error naming it and listing them), and
    every one of ``required`` present."""
    for key in table:
        if key not in allowed:
            raise ScenarioError(f"{path}.{key} is not a known key: expected one of " + ", ".join(sorted(allowed)))
    for key in sorted(required):
        if key not in table:
            raise ScenarioError(f"{path}.{key} is missing")


def build_noise(table: Any, channels: int):
    """The measurement noise of a ``[noise]`` table (``measured = { kind = "band_limited", ... }``)."""
    if table is None:
        return None
    table = _table(table, "noise")
    _known(table, "noise", {"measured"}, {"measured"})
    path = "noise.measured"
    measured = dict(_table(table["measured"], path))
    _kind(measured, path, ("band_limited",))
    _known(measured, path, NOISE_KEYS, {"amplitude", "bandwidth", "seed"})
    measured.pop("kind")
    try:
        return band_limited_noise(channels=channels, **measured)
    except ParameterError as exc:
        raise exc.prefixed(path) from None


def build_disturbance(table: Any):
    """(the disturbance, where it enters) of a ``[disturbance]`` table, or (None, "input")."""
    if table is None:
        return None, "input"
    table = dict(_table(table, "disturbance"))
    kind = _kind(table, "disturbance", DISTURBANCE_KEYS)
    required = DISTURBANCE_KEYS[kind] - {"phases"}
    _known(table, "disturbance", DISTURBANCE_KEYS[kind] | {"kind", "enters"}, required)
    enters = table.pop("enters", "input")
    if not isinstance(enters, str):
        raise ParameterError("disturbance.enters", enters, "\"input\" or the name of a plant state")
    table.pop("kind")
    try:
        return disturbance(kind, **table), enters
    except ParameterError as exc:
        raise exc.prefixed("disturbance") from None


def hold_when_saturated(table: dict, path: str) -> bool:
    """The controller table's ``hold_when_saturated`` (default false), checked: a boolean."""
    value = table.get("hold_when_saturated", False)
    if not isinstance(value, bool):
        raise ParameterError(f"{path}.hold_when_saturated", value, "true or false")
    return value


def _check_keys(table: dict, path: str, required: set, optional: set) -> None:
    """Unknown and missing keys of a controller table (``kind``, ``adapt_from`` and the sampling
    keys always allowed)."""
    _known(table, path, required | optional | {"kind", "adapt_from", *SAMPLING_KEYS}, required)


#: The keys of a controller table that sample it (``sample_period`` makes it a sampled-data
#: controller, docs/sampled.md).
SAMPLING_KEYS = ("sample_period", "delay", "quantization", "sample_method")


def build_sampling(table: dict, path: str, t_end: Any, t_on: float | None, channels: int = 2):
    """The controller's :class:`~oscadapt.sim.sampling.Sampling`, or None when it is not sampled.

    ``sample_period`` (Ts, at most t_end), ``delay`` (in [0, Ts], default 0), ``quantization``
    (``{ bits, range }``, an ADC on the measured error) and ``sample_method`` (``"exact"``,
    ``"euler"`` or ``"tustin"``, default exact), each error naming its key; ``channels``: the
    measured channels the ADC's ranges are for."""
    from ..digital.controller import check_delay, check_method, check_period, check_quantization
    from ..sim.sampling import Sampling

    if "sample_period" not in table:
        for key in SAMPLING_KEYS[1:]:
            if key in table:
                raise ScenarioError(f"{path}.{key} needs {path}.sample_period (it is a setting of a "
                                    "sampled controller)")
        return None

    def named(key, fn, *args):
        try:
            return fn(*args)
        except ParameterError as exc:
            raise ParameterError(f"{path}.{key}" + exc.name.partition("quantization")[2],
                                 exc.value, exc.allowed) from None

    horizon = t_end if isinstance(t_end, (int, float)) and not isinstance(t_end, bool) else None
    Ts = named("sample_period", check_period, table["sample_period"], horizon)
    delay = named("delay", check_delay, table.get("delay", 0.0), Ts)
    method = named("sample_method", check_method, table.get("sample_method", "exact"))
    adc = named("quantization", check_quantization, table.get("quantization"), channels)
    quantization = None if adc is None else (adc[0], tuple(adc[1].tolist()))
    return Sampling(period=Ts, delay=delay, method=method, quantization=quantization,
                    adapt_from=float("inf") if t_on is None else t_on)


def adapt_from(table: dict, path: str) -> float:
    """The controller table's ``adapt_from`` (default 0), checked: a finite time >= 0."""
    value = table.get("adapt_from", 0.0)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value < float("inf"):
        raise ParameterError(f"{path}.adapt_from", value, "a finite time >= 0")
    return float(value)


def build_controller(table: Any, path: str = "controller"):
    """The controller and the time adaptation starts (adaptive) or None (linear)."""
    table = _table(table, path)
    kind = _kind(table, path, CONTROLLER_KINDS)
    if kind == "linear":
        return construct(LinearStateFeedback, {k: v for k, v in table.items() if k not in SAMPLING_KEYS},
                         path), None
    if isinstance(table.get("sign_b"), str):
        return build_nussbaum_controller(table, path)
    _check_keys(table, path, {"p", "lambda1", "lambda2", "lambda3"},
                {"lambda12", "sign_b", *ROBUST_KEYS})
    t_on = adapt_from(table, path)
    try:
        ctrl = AdaptiveStateFeedback.second_order(
            table["p"], table["lambda1"], table["lambda2"], table["lambda3"],
            lambda12=table.get("lambda12", 0.0), sign_b=table.get("sign_b", 1))
    except ParameterError as exc:
        raise exc.prefixed(path) from None
    return ctrl, t_on


#: The keys of the Nussbaum gain (``sign_b = "unknown"``), optional, besides those of the
#: known-sign law of the same kind.
NUSSBAUM_KEYS = {"nussbaum_gain"}
#: The keys of ``kind = "adaptive"`` for the Nussbaum gain: required, optional.
NUSSBAUM_ADAPTIVE_KEYS = ({"p", "lambda1", "lambda2", "lambda3"}, {"lambda12", "sign_b"} | NUSSBAUM_KEYS)


def build_nussbaum_controller(table: dict, path: str):
    """Corollary 2 with a Nussbaum gain (``sign_b = "unknown"``, docs/unknown-sign.md): the
    n = 2 closed form for ``kind = "adaptive"``, any order for ``kind = "corollary2"``; and
    adapt_from."""
    if table["sign_b"] != "unknown":
        raise ParameterError(f"{path}.sign_b", table["sign_b"], '+1, -1 or "unknown"')
    if table["kind"] == "adaptive":
        required, optional = NUSSBAUM_ADAPTIVE_KEYS
    else:
        required, optional = GENERAL_CONTROLLERS["corollary2"]
        optional = optional | NUSSBAUM_KEYS
    _check_keys(table, path, required, optional)
    gamma = table.get("nussbaum_gain", 1.0)
    try:
        if table["kind"] == "adaptive":
            ctrl = NussbaumStateFeedback.second_order(
                table["p"], table["lambda1"], table["lambda2"], table["lambda3"],
                lambda12=table.get("lambda12", 0.0), nussbaum_gain=gamma)
        else:
            ctrl = nussbaum_corollary2(table["Lambda"], table["lambda"], a_s=table.get("a_s"),
                                       poles=table.get("poles"), R=table.get("R"),
                                       Gamma=table.get("Gamma", 1.0), nussbaum_gain=gamma)
    except ParameterError as exc:
        raise exc.prefixed(path) from None
    except DesignError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    return ctrl, adapt_from(table, path)


def build_command(table: Any, path: str = "command"):
    table = _table(table, path)
    return construct(COMMANDS[_kind(table, path, COMMANDS)], table, path)


def built(memo: dict | None, fn, *args, tables: tuple | None = None):
    """``fn(*args)``, kept in ``memo`` (a dict one batch of runs owns) under ``fn`` and the repr
    of the scenario ``tables`` it is built from (default: ``args``). Each build is a pure
    function of its tables (its other arguments are built from them alone, such as the
    controller of a controller table), so runs of a batch whose tables are equal share one
    build, and a run builds again only what it changes (:meth:`Scenario.check_runs
    <oscadapt.scenarios.Scenario.check_runs>`). Errors are raised, never kept. Without
    ``memo``: a plain call."""
    if memo is None:
        return fn(*args)
    key = (fn, repr(args if tables is None else tables))
    if key not in memo:
        memo[key] = fn(*args)
    return memo[key]


def build_loop(data: dict, t: float, memo: dict | None = None) -> ClosedLoop | StateSpaceLoop:
    """The closed loop described by scenario ``data`` in force at time ``t`` (its parts' builds
    kept in ``memo``, see :func:`built`)."""
    plant = built(memo, build_plant, data.get("plant"))
    command = built(memo, build_command, data.get("command", {"kind": "constant", "value": 0.0}))
    ctable = _table(data.get("controller"), "controller")
    if isinstance(plant, (Oscillator, StickSlip)):
        if "model" in data:
            raise ScenarioError("model: the design checks of Theorem 1 apply to state-space plants "
                                "(plant.kind = \"linear\" or \"canonical\"), not to this plant; remove [model]")
        controller, t_on = built(memo, build_controller, ctable, "controller")
        adapting = t_on is not None and t >= t_on
        robust = (built(memo, build_robust, ctable, "controller", controller, tables=(ctable,))
                  if t_on is not None else None)
        dist, enters = built(memo, build_disturbance, data.get("disturbance"))
        sampling = built(memo, build_sampling, ctable, "controller", data.get("t_end"), t_on)
        return ClosedLoop(plant=plant, controller=controller, command=command, adapting=adapting,
                          robust=robust, hold_when_saturated=hold_when_saturated(ctable, "controller"),
                          noise=built(memo, build_noise, data.get("noise"), 2), disturbance=dist,
                          disturbance_enters=enters, sampling=sampling)
    ptable = data.get("plant")
    controller, t_on = built(memo, build_general_controller, ctable, "controller", plant,
                             tables=(ctable, ptable))
    robust = built(memo, build_robust, ctable, "controller", controller, tables=(ctable, ptable))
    try:
        loop = StateSpaceLoop(plant, controller, command=command, adapting=t >= t_on, robust=robust)
    except ParameterError as exc:
        raise ScenarioError(f"the controller does not fit the plant: {exc}") from None
    dist, enters = built(memo, build_disturbance, data.get("disturbance"))
    noise = built(memo, build_noise, data.get("noise"), len(plant.state_names))
    if dist is not None or noise is not None:
        loop = dataclasses.replace(loop, noise=noise, disturbance=dist, disturbance_enters=enters)
    if "model" in data:
        mtable = _table(data["model"], "model")
        loop = dataclasses.replace(loop, lyapunov=built(
            memo, check_model, mtable, plant, ctable, controller, memo, tables=(mtable, ptable, ctable)))
    if "sample_period" in ctable or any(key in ctable for key in SAMPLING_KEYS):
        from ..digital import discretize

        channels = discretize(loop, 1.0, compiled=False).form.nm
        loop = dataclasses.replace(loop, sampling=built(
            memo, build_sampling, ctable, "controller", data.get("t_end"), t_on, channels,
            tables=(ctable, ptable, data.get("t_end"))))
    return loop


MODEL_KEYS = {"A", "B", "C", "E", "d", "K_s", "R"}


def _same_shape(key: str, value, shape: tuple) -> None:
    """``value`` as an array of ``shape`` (the plant's), else an error naming ``key``."""
    try:
        got = np.shape(np.asarray(value, dtype=float))
    except (TypeError, ValueError):
        got = None
    if got != tuple(shape):
        what = (f"{shape[0]} x {shape[1]} matrix" if len(shape) == 2
                else f"vector of {shape[0]} numbers")
        raise ParameterError(key, value, f"a {what}, the shape of the plant's {key.split('.')[-1]}"
                             + (f" (got {' x '.join(map(str, got))})" if got else ""))


def check_model(table: dict, plant, ctable: dict, controller, memo: dict | None = None):
    """Run Theorem 1's design checks against the ``[model]`` table (defaults from the plant);
    returns the run's :class:`~oscadapt.control.lyapunov.LyapunovFunction`. The checks depend on
    the model, the plant and the controller's M only: the runs of a batch that vary other
    controller keys (Lambda, Gamma, lambda) share one (``memo``, :func:`built`)."""
    for key in table:
        if key not in MODEL_KEYS:
            raise ScenarioError(f"model.{key} is not a known key: expected one of " + ", ".join(sorted(MODEL_KEYS)))
    if "K_s" not in table:
        raise ScenarioError("model.K_s is missing (the stabilising gain the theorem assumes)")
    if isinstance(plant, LinearPlant):
        A, B, C, E, d = plant.A, plant.B, plant.C, plant.E, plant.d
    elif isinstance(plant, CanonicalPlant):
        A, B, d = plant.companion()
        C = E = np.eye(A.shape[0])
    else:
        A = B = C = E = d = None
    plant_given = {"A": A, "B": B, "C": C, "E": E, "d": d}
    given = {**plant_given, **{k: v for k, v in table.items() if k != "K_s"}}
    for key in ("A", "B", "C", "E"):
        if given[key] is None:
            raise ScenarioError(f"model.{key} is missing (this plant kind gives no default)")
    for key in ("A", "B", "d"):  # the plant fixes the state and input dimensions
        default = plant_given[key]
        if key in table and default is not None:
            _same_shape(f"model.{key}", table[key], np.shape(default))
    R = table.get("R", ctable.get("R"))
    try:
        B = np.asarray(given["B"], dtype=float)
        # Corollary 2 updates with B0 = B / |b|, so its M is B^T P / |b| (proof of Corollary 2)
        scale = np.abs(B).max() if ctable.get("kind") == "corollary2" else 1.0
        inputs = (given["A"], B, given["C"], given["E"], np.asarray(controller.M) * scale, table["K_s"], R,
                  given["d"])
        key = tuple(None if x is None else np.asarray(x, dtype=float).tolist() for x in inputs)
        report = built(memo, check_theorem1, *inputs, tables=key)
    except ParameterError as exc:
        raise exc.prefixed("model") from None
    except DesignError as exc:
        raise ScenarioError(f"model: {exc}") from None
    # Theorem 1's Lambda and lambda for the updates the controller runs with M / scale
    return LyapunovFunction(P=report.P, K_s=np.atleast_2d(np.asarray(table["K_s"], dtype=float)),
                            phi_s=np.atleast_1d(report.phi_s), Gamma=np.atleast_2d(controller.Gamma),
                            Lambda=np.atleast_2d(controller.Lambda) / scale, lam=controller.lam / scale,
                            A=np.asarray(given["A"], dtype=float), B=B,
                            d=np.zeros(B.shape[0]) if given["d"] is None else np.asarray(given["d"], dtype=float))

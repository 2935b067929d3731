"""The paper's claims as checks computed from simulated trajectories (docs/assumptions.md,
"How the claims are checked").

Definitions: err[a, b] = max over t in [a, b] of max(|x1|, |x2|); *converged* means err over the
final 10% of the run < 0.01; a *sustained limit cycle* before adaptation starts at t_on means the
peaks of |r| and |r'| in the first and second halves of [0.6 t_on, t_on] differ by < 10%.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass

import numpy as np

from .errors import ScenarioError
from .scenarios import Claim, Scenario
from .sim import Trajectory

_OPS = {"<": operator.lt, ">": operator.gt}


@dataclass(frozen=True)
class ClaimResult:
    """A claim with its measured number and verdicts."""

    scenario: str
    claim: Claim
    measured: float
    holds: bool

    @property
    def as_expected(self) -> bool:
        """True when the simulation gives the verdict the scenario expects."""
        return self.holds == self.claim.expect

    def to_dict(self) -> dict:
        c = self.claim
        return {"scenario": self.scenario, "id": c.id, "says": c.says, "run": c.run,
                "measure": c.measure, "signal": c.signal, "measured": _json_number(self.measured),
                "op": c.op, "threshold": c.threshold, "holds": self.holds, "expected": c.expect,
                "as_expected": self.as_expected, "reason": c.reason}


def _json_number(x: float):
    return x if math.isfinite(x) else ("inf" if x > 0 else ("-inf" if x < 0 else "nan"))


def _window(claim: Claim, traj: Trajectory, scenario: Scenario) -> np.ndarray:
    t_end = scenario.t_end
    w = claim.window
    if w == "final10":
        a, b = 0.9 * t_end, t_end
    elif w == "held":
        t_on = scenario.adapt_from or t_end
        a, b = 0.6 * t_on, t_on
    else:
        a, b = float(w[0]), float(w[1])
    mask = traj.window(a, b)
    if claim.open_start:
        mask &= traj.t > a + 1e-12
    if claim.open_end:
        mask &= traj.t < b - 1e-12
    if not mask.any():
        raise ValueError(f"claim {claim.id}: no samples in the window [{a:g}, {b:g}]")
    return mask


def _peak_drift(traj: Trajectory, mask: np.ndarray) -> float:
    """Largest relative difference between the first- and second-half peaks of |r| and |r'|."""
    idx = np.flatnonzero(mask)
    first, second = idx[: idx.size // 2], idx[idx.size // 2:]
    drift = 0.0
    for key in ("r", "rdot"):
        p1 = float(np.max(np.abs(traj[key][first])))
        p2 = float(np.max(np.abs(traj[key][second])))
        drift = max(drift, abs(p1 - p2) / max(p1, p2, 1e-300))
    return drift


def _linear_fit(t: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """(slope, R^2) of the least-squares line through (t, y): how fast and how linearly a
    signal (a drifting gain) moves."""
    slope, intercept = np.polyfit(t, y, 1)
    resid = y - (slope * t + intercept)
    total = float(np.sum((y - y.mean()) ** 2))
    return float(slope), (1.0 - float(np.sum(resid ** 2)) / total) if total > 0 else 1.0


def measure(claim: Claim, traj: Trajectory, scenario: Scenario) -> float:
    """The number the claim's check compares with its threshold."""
    m = claim.measure
    if m == "diverged_at":
        return traj.t_stop if traj.diverged else math.inf
    if m == "phi_static_force_error":
        final = scenario.schedule().segments[-1].loop
        target = final.plant.static_force(traj["r_des"][-1]) / final.plant.b
        return abs(traj["phi"][-1] - target) / abs(target)
    if m == "abs_error_at":
        return abs(traj.at(claim.signal, claim.t) - claim.target)
    mask = _window(claim, traj, scenario)
    if m == "err":
        return float(np.max(np.maximum(np.abs(traj["x1"][mask]), np.abs(traj["x2"][mask]))))
    if m == "max":
        return float(np.max(traj[claim.signal][mask]))
    if m == "min":
        return float(np.min(traj[claim.signal][mask]))
    if m == "max_abs":
        return float(np.max(np.abs(traj[claim.signal][mask])))
    if m in ("slope", "fit_r2"):
        return _linear_fit(traj.t[mask], traj[claim.signal][mask])[0 if m == "slope" else 1]
    if m == "peak_relative_error":
        return abs(float(np.max(np.abs(traj[claim.signal][mask]))) - claim.target) / abs(claim.target)
    if m == "limit_cycle_drift":
        return _peak_drift(traj, mask)
    if m == "circle_deviation":
        return float(np.max(np.abs(traj["r"][mask] ** 2 + traj["rdot"][mask] ** 2 - claim.target ** 2)))
    if m == "sign_disagreement":
        return float(np.mean(traj["u"][mask] * traj["f_u"][mask] < 0))
    raise ValueError(f"unknown measure {m!r}")


#: The columns of a run that each measure reads besides ``claim.signal``.
_READS = {"err": ("x1", "x2"), "phi_static_force_error": ("phi", "r_des"), "circle_deviation": ("r", "rdot"),
          "sign_disagreement": ("u", "f_u")}
#: The measures that read ``claim.signal``.
_SIGNAL = ("max", "min", "max_abs", "slope", "fit_r2", "peak_relative_error", "abs_error_at")


def unmeasurable(claim: Claim, traj: Trajectory, scenario: Scenario) -> str:
    """Why ``claim``'s measure cannot be taken on this run (a column it reads is not one of the
    run's, a static force of a stiffness with memory), or "" when it can."""
    needs = list(_READS.get(claim.measure, ())) + ([claim.signal] if claim.measure in _SIGNAL else [])
    missing = [name for name in needs if name not in traj]
    if missing:
        return (f"measure {claim.measure!r} reads {', '.join(missing)}, which the run {claim.run!r} does "
                f"not have (its columns: {', '.join(traj.columns)})")
    if claim.measure == "phi_static_force_error":
        plant = scenario.schedule().segments[-1].loop.plant
        stiffness = getattr(plant, "stiffness", None)
        if stiffness is None or stiffness.has_memory or stiffness.state_names():
            what = (f"its stiffness {stiffness.kind!r} has memory" if stiffness is not None
                    else f"the plant {type(plant).__name__} has no stiffness")
            return (f"measure 'phi_static_force_error' needs the static force of a memoryless "
                    f"stiffness: {what}")
    return ""


def check_claims(scenario: Scenario, runs: dict[str, Trajectory]) -> list[ClaimResult]:
    """Evaluate every claim of ``scenario`` on its runs (``{"main": traj, variant: traj, ...}``).

    Raises
    ------
    ScenarioError
        Naming the claim and why, when its measure cannot be taken on its run.
    """
    return [check_claim(scenario.id, claim, runs[claim.run], scenario.variant(claim.run))
            for claim in scenario.claims]


def check_claim(scenario_id: str, claim: Claim, traj: Trajectory, run_scenario: Scenario) -> ClaimResult:
    """One claim measured on its run ``traj`` (simulated from ``run_scenario``).

    Raises
    ------
    ScenarioError
        Naming the claim and why, when its measure cannot be taken on the run.
    """
    why = unmeasurable(claim, traj, run_scenario)
    if why:
        raise ScenarioError(f"claims.{claim.id}: {why}")
    try:
        value = measure(claim, traj, run_scenario)
    except ValueError:
        if traj.status == "ok":
            raise
        value = math.nan  # the run stopped before the claim's window: the claim cannot hold
    return ClaimResult(scenario_id, claim, value, bool(_OPS[claim.op](value, claim.threshold)))

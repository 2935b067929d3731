"""The largest sampling period at which a scenario's claims still hold.

Adaptive laws are the hard case of sampling: their gains grow while they adapt, and the
largest safe period shrinks with them (Owens). :func:`sampling_limit` finds, for one run of a
scenario, the largest Ts at which its sampled loop (``controller.sample_period = Ts``, see
docs/sampled.md) still gives every claim of that run the verdict the scenario expects, and which
claim fails first beyond it: the period doubles from ``smallest`` until a claim fails, then is
bisected (in log scale) to a relative width ``rtol``. Bisection assumes one change of verdict
between the ends; the result is the largest period found below the first failure.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

from ..claims import ClaimResult, check_claim
from ..errors import DivergenceWarning, ParameterError, ScenarioError, check_real
from .laws import METHODS


@dataclass(frozen=True)
class SamplingLimit:
    """What :func:`sampling_limit` found.

    Attributes
    ----------
    scenario, run, method
        The scenario's id, the run (``"main"`` or a variant) and the discretisation.
    period
        The largest Ts tried at which every claim of the run has its expected verdict (None
        when even ``smallest`` fails).
    beyond
        The smallest Ts tried above ``period`` at which a claim fails (None when none failed up
        to ``largest``).
    failing
        The first claim (in the scenario's order) without its expected verdict at ``beyond``.
    runs
        The sampled simulations made, as (Ts, every verdict as expected).
    """

    scenario: str
    run: str
    method: str
    period: float | None
    beyond: float | None
    failing: ClaimResult | None
    runs: tuple[tuple[float, bool], ...] = field(default=(), repr=False)

    def summary(self) -> str:
        """One line: the limit and the claim that fails beyond it."""
        head = f"{self.scenario} ({self.run}, {self.method})"
        if self.period is None:
            return (f"{head}: a claim fails already at Ts = {self.beyond:.4g}: {_why(self.failing)}")
        if self.beyond is None:
            return f"{head}: every claim holds up to the largest period tried, Ts = {self.period:.4g}"
        return (f"{head}: the claims hold up to Ts = {self.period:.4g}; at Ts = {self.beyond:.4g} "
                f"{_why(self.failing)}")


def _why(result: ClaimResult) -> str:
    c = result.claim
    if math.isnan(result.measured):
        return f"claim {c.id!r} fails: the run stopped (diverged) before it could be measured"
    verdict = "fails" if c.expect else "holds, though expected not to"
    return (f"claim {c.id!r} {verdict} (measured {result.measured:.4g}, check {c.measure} {c.op} "
            f"{c.threshold:g})")


def sampling_limit(scenario, run: str = "main", method: str = "exact", engine: str = "fast",
                   smallest: float | None = None, largest: float | None = None,
                   rtol: float = 0.02) -> SamplingLimit:
    """The largest sampling period at which the claims of ``run`` keep their verdicts.

    Parameters
    ----------
    scenario
        A :class:`~oscadapt.Scenario`, an id or a TOML path.
    run
        ``"main"`` or a variant name: its claims are checked.
    method
        The discretisation of the controller: ``"exact"``, ``"euler"`` or ``"tustin"``.
    engine
        The engine of the sampled runs (``"fast"``: each run is a few milliseconds).
    smallest, largest
        The periods searched (default: t_end / 10^4 and t_end / 10).
    rtol
        The relative width the bisection stops at.

    Raises
    ------
    ParameterError, ScenarioError
        For a bad argument, naming it, and for a run without claims.
    """
    from .. import simulate
    from ..scenarios import Scenario, load_scenario

    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if not isinstance(method, str) or method not in METHODS:
        raise ParameterError("method", method, "one of " + ", ".join(METHODS))
    claims = [c for c in scenario.claims if c.run == run]
    if run != "main" and run not in scenario.variant_names:
        raise ParameterError("variant", run, "main or one of the scenario's variants: "
                             + (", ".join(scenario.variant_names) or "none"))
    if not claims:
        raise ScenarioError(f"{scenario.id}: the run {run!r} has no claims to keep")
    base = scenario.variant(run)
    t_end = base.t_end
    lo = check_real("smallest", smallest, positive=True) if smallest is not None else t_end / 1e4
    hi_limit = check_real("largest", largest, positive=True) if largest is not None else t_end / 10
    if lo >= hi_limit:
        raise ParameterError("smallest", lo, f"a period below largest = {hi_limit:g}")
    rtol = check_real("rtol", rtol, positive=True)
    tried: list[tuple[float, bool]] = []

    def verdicts(Ts: float) -> ClaimResult | None:
        """The first claim without its expected verdict at Ts, or None."""
        sampled = base.with_overrides({"controller.sample_period": Ts,
                                       "controller.sample_method": method})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DivergenceWarning)
            traj = simulate(sampled, engine=engine)
        bad = next((r for r in (check_claim(scenario.id, c, traj, sampled) for c in claims)
                    if not r.as_expected), None)
        tried.append((Ts, bad is None))
        return bad

    failing = verdicts(lo)
    if failing is not None:
        return SamplingLimit(scenario.id, run, method, None, lo, failing, tuple(tried))
    hi = None
    while lo < hi_limit:
        nxt = min(2.0 * lo, hi_limit)
        failing = verdicts(nxt)
        if failing is not None:
            hi = nxt
            break
        lo = nxt
    if hi is None:
        return SamplingLimit(scenario.id, run, method, lo, None, None, tuple(tried))
    while hi / lo > 1.0 + rtol:
        mid = math.sqrt(lo * hi)
        bad = verdicts(mid)
        if bad is None:
            lo = mid
        else:
            hi, failing = mid, bad
    return SamplingLimit(scenario.id, run, method, lo, hi, failing, tuple(tried))

"""The largest safe sampling period of every packaged scenario, and the two figures of
docs/sampled.md; rewrites the table between ``<!--max-ts-->`` and ``<!--/max-ts-->`` there.

    python benchmarks/max_ts_table.py

For each scenario's main run, :func:`oscadapt.digital.limits.sampling_limit` (fast engine,
bisection to 2%) with the ``exact`` and the ``euler`` step; then

* ``docs/figures/sampled-r.png``: r(t) of hardening-spring, continuous, at a small Ts, and just
  below and just above its limit;
* ``docs/figures/sampled-owens.png``: the limit against lambda3 (hardening-spring): the faster
  the gains grow, the shorter the period they tolerate.
"""

from __future__ import annotations

import re
import sys
import time
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import oscadapt as oa  # noqa: E402
from oscadapt.scenarios import all_ids  # noqa: E402
from oscadapt.digital.limits import sampling_limit  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "sampled.md"
FIGURES = ROOT / "docs" / "figures"


def _limit(sid: str, method: str):
    try:
        return sampling_limit(sid, method=method)
    except oa.OscadaptError as exc:
        return str(exc).split(":")[0] if "sample_period" in str(exc) else str(exc)


def _cell(limit) -> str:
    if isinstance(limit, str):
        return "not sampled"
    if limit.period is None:
        return f"< {limit.beyond:.3g}"
    return f"{limit.period:.3g}" if limit.beyond is not None else f">= {limit.period:.3g}"


def table() -> str:
    rows = ["| scenario | largest Ts, exact | largest Ts, euler | beyond it (exact) |",
            "|---|---|---|---|"]
    for sid in all_ids():
        exact, euler = _limit(sid, "exact"), _limit(sid, "euler")
        if isinstance(exact, str):
            why = "a state-space plant: not sampled"
        elif exact.failing is None:
            why = "every claim holds up to t_end / 10"
        else:
            why = exact.summary().split(f"at Ts = {exact.beyond:.4g} ")[-1]
        rows.append(f"| {sid} | {_cell(exact)} | {_cell(euler)} | {why} |")
        print(rows[-1], flush=True)
    return "\n".join(rows)


def figures() -> None:
    sc = oa.load_scenario("hardening-spring")
    limit = sampling_limit(sc)
    runs = {"continuous": sc}
    for label, Ts in ((f"Ts = {limit.period / 10:.3g}", limit.period / 10),
                      (f"Ts = {limit.period:.3g} (just below the limit)", limit.period),
                      (f"Ts = {limit.beyond:.3g} (just above)", limit.beyond)):
        runs[label] = sc.with_overrides({"controller.sample_period": Ts})
    fig, ax = plt.subplots(figsize=(8, 4), layout="constrained")
    styles = ["-", "--", "-.", ":"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", oa.DivergenceWarning)
        for (label, run), style in zip(runs.items(), styles):
            traj = oa.simulate(run, engine="fast")
            ax.plot(traj.t, traj["r"], style, label=label)
    ax.set_ylim(-4, 6)
    ax.set_xlabel("t")
    ax.set_ylabel("r")
    ax.set_title("hardening-spring (Fig. 1) with a sampled controller")
    fig.legend(loc="outside lower center", ncol=2, frameon=False)
    fig.savefig(FIGURES / "sampled-r.png", dpi=110)
    plt.close(fig)

    gains = [5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0]
    found = {g: sampling_limit(sc.with_overrides({"controller.lambda3": g})).period for g in gains}
    gains = [g for g in gains if found[g] is not None]  # (None: the claims fail even continuous)
    limits = [found[g] for g in gains]
    fig, ax = plt.subplots(figsize=(6, 4), layout="constrained")
    ax.loglog(gains, limits, "o-")
    ax.set_xlabel("lambda3 (the adaptation gain of phi)")
    ax.set_ylabel("largest Ts keeping the claims")
    ax.set_title("The Owens effect: faster adaptation, shorter safe period")
    fig.savefig(FIGURES / "sampled-owens.png", dpi=110)
    plt.close(fig)
    print("lambda3 -> largest Ts:", {g: None if v is None else f"{v:.3g}" for g, v in found.items()})


def main() -> int:
    t0 = time.perf_counter()
    text = table()
    doc = DOC.read_text(encoding="utf-8")
    block = f"<!--max-ts-->\n{text}\n<!--/max-ts-->"
    new, n = re.subn(r"<!--max-ts-->.*?<!--/max-ts-->", lambda m: block, doc, flags=re.S)
    if n != 1:
        print("docs/sampled.md has no <!--max-ts--> block", file=sys.stderr)
        return 1
    DOC.write_text(new, encoding="utf-8")
    figures()
    print(f"done in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

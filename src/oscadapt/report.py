"""The HTML report: one self-contained page, ``DIR/index.html``, of experiments and sweeps.

Per experiment the page shows an interactive figure of its runs (zoom, pan, hover values; every
panel shares the time axis, so a switch at t = 4.12 in a 60 s run can be zoomed to), its claims
(measured value, check, verdict), each run's diagnostics (status, steps, evaluations, events,
where and why it stopped, the Lyapunov monitor's verdict where it ran, and V(t) in the figure)
and the first :data:`MAX_EVENTS_SHOWN` switching events of each run. Sweeps show their maps.
The page carries the versions of the packages and the command that made it, and a filter box
narrows the experiments and claims.

Why plotly: its JavaScript ships inside the Python package (``plotly/package_data/
plotly.min.js``), so the page is made without a network and works without one; it draws SVG
(no WebGL: it renders in any browser, headless ones included) with zoom, pan and hover built in.
It is inlined once per page: the one file can be mailed or opened from a USB stick. A
Content-Security-Policy in the page forbids every request, so a page that tried to load
anything would show it as an error rather than quietly reach out.

Curves are drawn from at most :data:`MAX_POINTS` points each (the minimum and maximum of each
of :data:`MAX_POINTS` / 2 buckets of samples, so peaks and switches stay visible); the page
says so, and the CSV files hold every sample.
"""

from __future__ import annotations

import html
import json
import math
import os
import platform
import re
import shlex
import sys
import time
from dataclasses import dataclass, field
from importlib import metadata, resources
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from .names import quantity
from .plot import COLOURS

#: The page's file name in its folder.
PAGE = "index.html"
#: The most points a curve of the page is drawn from (see the module's docstring).
MAX_POINTS = 1600
#: The switching events listed per run (a run can switch 100 000 times; the page says how many
#: there were, and ``Trajectory.events`` has them all).
MAX_EVENTS_SHOWN = 200
#: Packages whose versions the page shows.
PACKAGES = ("oscadapt", "numpy", "scipy", "matplotlib", "numba", "xarray", "pandas", "plotly")
#: The panels of an experiment's figure: title and the signals drawn, by pattern; a panel is
#: drawn when a run has one of its signals (the outputs only where there is no position r).
PANELS = (("position", r"r|r_des"), ("outputs, states", r"y\d+|x\d+"), ("gains", r"K\d+(_\d+)?"),
          (r"offset phi", r"phi\d*"), ("control", r"u\d*"), ("actuator output f(u)", r"f_u"),
          ("bar position zeta", r"zeta"), ("disturbance", r"d"), ("Nussbaum gain k", r"k"),
          ("Lyapunov function V (Theorem 1)", r"V"))
#: Dashes by signal (colours by run, those of the PNG figures), so that curves differ by more
#: than colour.
DASHES = ("solid", "dash", "dashdot", "dot", "longdashdot", "longdash")
#: The page's Content-Security-Policy: inline scripts and styles, images from data: URLs or
#: beside the page, and no request of any kind.
CSP = ("default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; "
       "img-src data: 'self'; font-src data:; connect-src 'none'; base-uri 'none'; form-action 'none'")


def package_versions(packages: Sequence[str] = PACKAGES) -> dict[str, str]:
    """The installed versions of ``packages`` ("not installed" where one is missing)."""
    found = {}
    for name in packages:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = "not installed"
    return found


def command_line(argv: Sequence[str] | None = None) -> str:
    """The command that made the page, as a shell would read it back."""
    argv = sys.argv[1:] if argv is None else argv
    return shlex.join(["oscadapt", *argv])


def _decimate(t: np.ndarray, y: np.ndarray, limit: int = MAX_POINTS) -> np.ndarray:
    """The indices of at most ``limit`` samples of y(t): the first, the last, and the minimum
    and maximum of each bucket (in time order)."""
    n = len(t)
    if n <= limit:
        return np.arange(n)
    buckets = limit // 2
    edges = np.linspace(0, n, buckets + 1).astype(int)
    keep = [0, n - 1]
    finite = np.where(np.isfinite(y), y, 0.0)
    for a, b in zip(edges[:-1], edges[1:]):
        if b > a:
            keep += [a + int(np.argmin(finite[a:b])), a + int(np.argmax(finite[a:b]))]
    return np.unique(keep)


def _numbers(values) -> list:
    """Floats for the page's JSON, 6 significant digits, None for NaN and infinities."""
    return [float(f"{v:.6g}") if math.isfinite(v) else None for v in np.asarray(values, float).tolist()]


def _json_value(x: Any) -> Any:
    """``x`` (a number, or a dict of them) as JSON takes it: numpy scalars as Python's, and
    infinities and NaN as the strings "inf", "-inf", "nan" (as claims.json writes them)."""
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return _json_value(x.item())
    if isinstance(x, dict):
        return {k: _json_value(v) for k, v in x.items()}
    return x


def _figure(runs: dict) -> dict:
    """The experiment's figure as plotly traces and layout: one panel per :data:`PANELS` entry
    the runs have, all on one time axis; colour by run (one legend entry each, which hides or
    shows the run), dash by signal (named in the panel's y title); a run that stopped is marked
    where it stopped and, as in the PNG figures, the runs that finished set the panel's scale."""
    names = list(runs)
    panels = []
    has_r = any("r" in traj for traj in runs.values())
    for title, pattern in PANELS:
        if title.startswith("outputs") and has_r:
            continue
        rx = re.compile(f"(?:{pattern})$")
        keys = []
        for traj in runs.values():
            keys += [c for c in traj.columns[1:] if rx.match(c) and c not in keys]
        if keys:
            panels.append((title, keys))
    n = len(panels)
    gap = 0.25 / n if n > 1 else 0.0
    height = (1.0 - gap * (n - 1)) / max(n, 1)
    # one time axis under the last panel: every panel shows the same range, zoomed together
    layout = {"xaxis": {"title": {"text": quantity("t").label}, "anchor": f"y{n if n > 1 else ''}"},
              "annotations": [], "shapes": [], "hovermode": "closest", "dragmode": "zoom",
              "margin": {"l": 64, "r": 16, "t": 64 if len(names) > 1 else 30, "b": 48},
              "showlegend": len(names) > 1, "height": 100 + 190 * n, "font": {"size": 11},
              "legend": {"orientation": "h", "x": 0, "xref": "container", "y": 1.0, "yref": "container",
                         "yanchor": "top", "title": {"text": "runs:"}}}
    traces, legend = [], set()
    finished = [traj for traj in runs.values() if traj.status == "ok" and len(traj.t)]
    for p, (title, keys) in enumerate(panels):
        axis = f"y{p + 1 if p else ''}"
        top = 1.0 - p * (height + gap)
        dashes = ", ".join(f"{key} ({'thin grey' if key == 'r_des' else DASHES[k % len(DASHES)]})"
                           for k, key in enumerate(keys))
        yaxis = {"domain": [max(top - height, 0.0), top], "anchor": "x", "title": {"text": ", ".join(keys[:3])}}
        if len(finished) < len(runs) and finished:
            values = [traj[key] for traj in finished for key in keys if key in traj]
            if values:
                lo, hi = min(float(np.min(v)) for v in values), max(float(np.max(v)) for v in values)
                pad = 0.1 * max(hi - lo, 1e-12)
                yaxis["range"] = [lo - pad, hi + pad]
        layout[f"yaxis{p + 1 if p else ''}"] = yaxis
        layout["annotations"].append({"text": f"({chr(97 + p)}) {title}: {dashes}", "xref": "paper",
                                      "yref": "paper", "x": 0, "y": top, "xanchor": "left", "yanchor": "bottom",
                                      "showarrow": False, "font": {"size": 11}})
        for j, name in enumerate(names):
            traj = runs[name]
            for k, key in enumerate(keys):
                if key not in traj or (key == "r_des" and j > 0):  # one command line suffices
                    continue
                idx = _decimate(traj.t, traj[key])
                command = key == "r_des"
                first = not command and name not in legend
                legend.add(name) if first else None
                traces.append({
                    "type": "scatter", "mode": "lines", "x": _numbers(traj.t[idx]),
                    "y": _numbers(traj[key][idx]), "xaxis": "x", "yaxis": axis, "name": name,
                    "legendgroup": "command" if command else name, "showlegend": first,
                    "hovertemplate": f"{quantity(key).long_name}<br>t = %{{x}}<br>{key} = %{{y}}"
                                     f"<extra>{html.escape(name)}</extra>",
                    "line": {"color": "#777777" if command else COLOURS[j % len(COLOURS)],
                             "dash": "solid" if command else DASHES[k % len(DASHES)],
                             "width": 1 if command else 1.6}})
    for j, (name, traj) in enumerate(runs.items()):
        if traj.stopped and len(traj.t):
            layout["shapes"].append({"type": "line", "xref": "x", "yref": "paper", "x0": float(traj.t_stop),
                                     "x1": float(traj.t_stop), "y0": 0, "y1": 1,
                                     "line": {"color": COLOURS[j % len(COLOURS)], "dash": "dot", "width": 1}})
            layout["annotations"].append({"text": f"{html.escape(name)} {traj.status}, t = {traj.t_stop:.4g}",
                                          "xref": "x", "yref": "paper", "x": float(traj.t_stop), "y": 0,
                                          "xanchor": "left", "yanchor": "bottom", "showarrow": False,
                                          "font": {"size": 10, "color": COLOURS[j % len(COLOURS)]}})
    return {"data": traces, "layout": layout}


def _run_rows(runs: dict) -> list[dict]:
    rows = []
    for name, traj in runs.items():
        d = traj.diagnostics
        lyap = d.get("lyapunov")
        events = traj.events
        shown = events[:MAX_EVENTS_SHOWN]
        rows.append(_json_value({
            "run": name, "status": traj.status, "steps": int(d.get("steps", 0)), "nfev": int(d.get("nfev", 0)),
            "events": len(events), "t_stop": float(traj.t_stop), "message": traj.message,
            "lyapunov": (None if lyap is None else
                         {"holds": bool(lyap["holds"]), "max_rise": lyap["max_rise"], "t_rise": lyap["t_rise"],
                          "tolerance": lyap["tolerance"], "t_from": lyap["t_from"]}),
            "event_log": [[float(f"{t:.9g}"), slot, int(a), int(b)] for t, slot, a, b in shown]}))
    return rows


@dataclass
class Section:
    """What the page shows of one experiment (small: the curves are decimated)."""

    id: str
    title: str
    figure: dict
    claims: list[dict]
    runs: list[dict]
    seconds: float
    png: str | None = None

    @classmethod
    def of(cls, scenario, runs: dict, results: list, seconds: float, png: str | None = None) -> "Section":
        """The section of ``scenario`` from its runs and claim results."""
        fig = scenario.data.get("figure")
        title = scenario.title if fig is None or scenario.title.lower().startswith("fig") \
            else f"Fig. {fig}: {scenario.title}"
        claims = [_json_value({**r.to_dict(), "measured": r.measured}) for r in results]
        return cls(scenario.id, title, _figure(runs), claims, _run_rows(runs), seconds, png)


@dataclass
class SweepSection:
    """What the page shows of a sweep: its maps (plotly heat maps, lines or histograms)."""

    id: str
    title: str
    figure: dict
    summary: dict = field(default_factory=dict)

    @classmethod
    def of(cls, ds) -> "SweepSection":
        """The maps of a sweep dataset (:func:`oscadapt.sweep`): two grid axes give heat maps
        of the converged fraction and the median settle time (over the other dimensions),
        one grid axis lines along it, Monte-Carlo samples alone histograms."""
        grid = [d for d in ds.converged.dims if d != "sample"]
        conv = ds.converged.astype(float)
        settle = ds.settle_time.where(ds.converged)
        traces, layout = [], {"height": 420, "margin": {"l": 70, "r": 20, "t": 40, "b": 60},
                              "font": {"size": 11}, "annotations": []}
        maps = (("converged fraction", conv, "mean"), ("median settle time of the converged runs [s]", settle, "median"))
        if len(grid) >= 2:
            x, y = grid[0], grid[1]
            for k, (what, da, how) in enumerate(maps):
                other = [d for d in da.dims if d not in (x, y)]
                z = getattr(da, how)(other) if other else da
                traces.append({"type": "heatmap", "x": _numbers(ds[x].values), "y": _numbers(ds[y].values),
                               "z": [_numbers(row) for row in z.transpose(y, x).values],
                               "xaxis": f"x{k + 1 if k else ''}", "yaxis": f"y{k + 1 if k else ''}",
                               "colorscale": "Viridis", "name": what, **({"zmin": 0, "zmax": 1} if k == 0 else {}),
                               "colorbar": {"x": 0.45 if k == 0 else 1.0, "len": 0.9, "thickness": 12},
                               "hovertemplate": f"{x} = %{{x}}<br>{y} = %{{y}}<br>{what} = %{{z}}<extra></extra>"})
            for k in range(2):
                s = "" if k == 0 else "2"
                layout[f"xaxis{s}"] = {"domain": [0.0, 0.4] if k == 0 else [0.55, 0.95], "anchor": f"y{s}",
                                       "title": {"text": x}, **({"type": "log"} if _is_log(ds, x) else {})}
                layout[f"yaxis{s}"] = {"anchor": f"x{s}", "title": {"text": y},
                                       **({"type": "log"} if _is_log(ds, y) else {})}
                layout["annotations"].append({"text": maps[k][0], "xref": "paper", "yref": "paper",
                                              "x": 0.0 if k == 0 else 0.55, "y": 1.02, "showarrow": False,
                                              "xanchor": "left", "yanchor": "bottom"})
        elif len(grid) == 1:
            x = grid[0]
            for k, (what, da, how) in enumerate(maps):
                other = [d for d in da.dims if d != x]
                v = getattr(da, how)(other) if other else da
                s = "" if k == 0 else "2"
                traces.append({"type": "scatter", "mode": "lines+markers", "x": _numbers(ds[x].values),
                               "y": _numbers(v.values), "name": what, "xaxis": f"x{s}", "yaxis": f"y{s}",
                               "line": {"color": COLOURS[k], "dash": DASHES[k]}})
                layout[f"xaxis{s}"] = {"domain": [0.0, 0.45] if k == 0 else [0.55, 1.0], "anchor": f"y{s}",
                                       "title": {"text": x}, **({"type": "log"} if _is_log(ds, x) else {})}
                layout[f"yaxis{s}"] = {"anchor": f"x{s}", "title": {"text": what}}
            layout["legend"] = {"orientation": "h", "x": 0, "y": 1.0, "yanchor": "bottom"}
        else:
            for k, (key, label) in enumerate((("settle_time", "settle time [s] (converged runs)"),
                                              ("err_final", "log10 err_final"))):
                v = np.asarray((settle if key == "settle_time" else ds[key]).values, float).ravel()
                v = v[np.isfinite(v) & ((v > 0) if key == "err_final" else True)]
                if key == "err_final":
                    v = np.log10(v)
                s = "" if k == 0 else "2"
                traces.append({"type": "histogram", "x": _numbers(v), "name": label, "xaxis": f"x{s}",
                               "yaxis": f"y{s}", "marker": {"color": COLOURS[k]}})
                layout[f"xaxis{s}"] = {"domain": [0.0, 0.45] if k == 0 else [0.55, 1.0], "anchor": f"y{s}",
                                       "title": {"text": label}}
                layout[f"yaxis{s}"] = {"anchor": f"x{s}", "title": {"text": "runs"}}
        runs = int(ds.converged.size)
        summary = {"runs": runs, "converged": int(ds.converged.sum()), "diverged": int(ds.diverged.sum()),
                   "dimensions": {d: int(n) for d, n in ds.sizes.items()}}
        name = str(ds.attrs.get("scenario", "sweep"))
        return cls(f"sweep-{re.sub(r'[^A-Za-z0-9_-]', '-', name)}", str(ds.attrs.get("title", name)),
                   {"data": traces, "layout": layout}, summary)


def _is_log(ds, dim: str) -> bool:
    return str(ds[dim].attrs.get("axis", "")).endswith(":log")


def _plotly_js() -> str:
    """plotly.js as the installed plotly package ships it."""
    return (resources.files("plotly") / "package_data" / "plotly.min.js").read_text(encoding="utf-8")


def _esc(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _fmt(x: Any) -> str:
    if isinstance(x, float):
        return f"{x:.4g}"
    if isinstance(x, str) and x in ("inf", "-inf", "nan"):
        return x
    return str(x)


def _claims_table(claims: list[dict]) -> str:
    if not claims:
        return "<p class='none'>No claims for this experiment.</p>"
    rows = []
    for c in claims:
        ok = c["as_expected"]
        verdict = "as expected" if ok else "NOT as expected"
        text = " ".join(str(c[k]) for k in ("scenario", "id", "run", "says", "measure"))
        rows.append(
            f"<tr class='claim {'ok' if ok else 'bad'}' data-text='{_esc(text.lower())}'>"
            f"<td>{_esc(c['id'])}</td><td>{_esc(c['run'])}</td><td>{_esc(c['says'])}</td>"
            f"<td class='num'>{_esc(_fmt(c['measured']))}</td>"
            f"<td>{_esc(c['measure'])} {_esc(c['op'])} {_esc(_fmt(c['threshold']))}</td>"
            f"<td>{'yes' if c['holds'] else 'no'}</td><td>{'yes' if c['expected'] else 'no'}</td>"
            f"<td class='verdict'>{verdict}</td></tr>")
    return ("<div class='scroll'><table class='claims'><thead><tr><th>claim</th><th>run</th>"
            "<th>the paper says</th><th>measured</th><th>check</th><th>holds</th><th>expected</th>"
            "<th>verdict</th></tr></thead><tbody>" + "".join(rows) + "</tbody></table></div>")


def _runs_table(runs: list[dict]) -> str:
    rows = []
    for r in runs:
        ly = r["lyapunov"]
        lyap = ("not monitored" if ly is None else
                (f"V never rose by more than {ly['tolerance']:.3g} from t = {ly['t_from']:g}" if ly["holds"]
                 else f"V rose by {ly['max_rise']:.4g} up to t = {ly['t_rise']:.6g}"))
        stop = "" if r["status"] == "ok" else f"t = {_fmt(r['t_stop'])}: {r['message']}"
        rows.append(f"<tr class='{'ok' if r['status'] == 'ok' else 'bad'}'><td>{_esc(r['run'])}</td>"
                    f"<td>{_esc(r['status'])}</td><td class='num'>{r['steps']}</td>"
                    f"<td class='num'>{r['nfev']}</td><td class='num'>{r['events']}</td>"
                    f"<td>{_esc(stop)}</td><td>{_esc(lyap)}</td></tr>")
    return ("<div class='scroll'><table class='runs'><thead><tr><th>run</th><th>status</th><th>steps</th>"
            "<th>evaluations</th><th>events</th><th>stopped (where, why)</th><th>Lyapunov monitor</th>"
            "</tr></thead><tbody>" + "".join(rows) + "</tbody></table></div>")


def _event_logs(runs: list[dict]) -> str:
    parts = []
    for r in runs:
        n, shown = r["events"], len(r["event_log"])
        if not n:
            parts.append(f"<p class='none'>{_esc(r['run'])}: no switching events.</p>")
            continue
        note = (f"all {n} events" if shown == n else
                f"the first {shown} of {n} events (the page lists at most {MAX_EVENTS_SHOWN} per run; "
                "<code>Trajectory.events</code> and <code>to_xarray()</code> have them all)")
        body = "".join(f"<tr><td class='num'>{t:.9g}</td><td>{_esc(slot)}</td><td class='num'>{a}</td>"
                       f"<td class='num'>{b}</td></tr>" for t, slot, a, b in r["event_log"])
        parts.append(f"<details class='events'><summary>{_esc(r['run'])}: {note}</summary><div class='scroll'>"
                     "<table><thead><tr><th>t [s]</th><th>slot</th><th>mode before</th><th>mode after</th>"
                     f"</tr></thead><tbody>{body}</tbody></table></div></details>")
    return "".join(parts)


def _section_html(s: Section, k: int) -> str:
    bad = sum(not c["as_expected"] for c in s.claims)
    verdict = (f"{len(s.claims) - bad} of {len(s.claims)} claims as expected" if s.claims else "no claims")
    png = f" · <a href='{_esc(s.png)}'>static figure (PNG)</a>" if s.png else ""
    return (f"<section class='scenario{' has-bad' if bad else ''}' id='{_esc(s.id)}' "
            f"data-text='{_esc((s.id + ' ' + s.title).lower())}'>"
            f"<h2>{_esc(s.title)}</h2><p class='meta'><code>{_esc(s.id)}</code> · {verdict} · "
            f"{len(s.runs)} run(s) in {s.seconds:.2f} s{png}</p>"
            f"<div class='figure' id='fig-{k}' data-figure='{k}' role='img' "
            f"aria-label='{_esc(s.title)}: time histories of the runs'></div>"
            f"<h3>Claims</h3>{_claims_table(s.claims)}<h3>Diagnostics</h3>{_runs_table(s.runs)}"
            f"<h3>Event log</h3>{_event_logs(s.runs)}</section>")


def _sweep_html(s: SweepSection, k: int) -> str:
    dims = ", ".join(f"{d} ({n})" for d, n in s.summary["dimensions"].items())
    return (f"<section class='scenario sweep' id='{_esc(s.id)}' data-text='{_esc((s.id + ' ' + s.title).lower())}'>"
            f"<h2>{_esc(s.title)}</h2><p class='meta'>{s.summary['runs']} runs over {_esc(dims)}: "
            f"{s.summary['converged']} converged, {s.summary['diverged']} diverged</p>"
            f"<div class='figure' id='fig-{k}' data-figure='{k}' role='img' aria-label='{_esc(s.title)}: maps'>"
            "</div></section>")


STYLE = """
*{box-sizing:border-box}body{font:15px/1.45 system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;
color:#1b1b1b;background:#fafafa}header,main,footer{max-width:1240px;margin:0 auto;padding:0 16px}
header{padding-top:12px}h1{font-size:1.35rem;margin:.4em 0}h2{font-size:1.15rem;margin:.2em 0}
h3{font-size:1rem;margin:1em 0 .3em}section.scenario{background:#fff;border:1px solid #ddd;border-radius:6px;
padding:12px 14px;margin:14px 0}section.has-bad{border-left:5px solid #D55E00}.meta{color:#555;margin:.2em 0}
.bar{position:sticky;top:0;background:#fafafa;padding:8px 0;z-index:10;border-bottom:1px solid #ddd;
display:flex;gap:12px;align-items:center;flex-wrap:wrap}#filter{font-size:1rem;padding:6px 10px;
width:min(420px,100%);border:1px solid #999;border-radius:4px}.scroll{overflow-x:auto}
table{border-collapse:collapse;font-size:.88rem;width:100%}th,td{border-bottom:1px solid #e3e3e3;
padding:3px 6px;text-align:left;vertical-align:top}th{background:#f0f0f0}td.num{text-align:right;
font-variant-numeric:tabular-nums}tr.bad td.verdict,tr.bad td:nth-child(2){color:#B23C00;font-weight:600}
.figure{width:100%;min-height:200px}.none{color:#666}details summary{cursor:pointer}
code{font-size:.9em}footer{color:#555;font-size:.85rem;padding-bottom:24px}.hidden{display:none!important}
@media (max-width:640px){body{font-size:14px}header,main,footer{padding:0 8px}section.scenario{padding:8px}
table{font-size:.8rem}}
"""

SCRIPT = """
(function(){
var data=JSON.parse(document.getElementById('report-data').textContent);
var narrow=window.matchMedia('(max-width: 640px)').matches;
document.querySelectorAll('.figure').forEach(function(div){
  var fig=data.figures[+div.dataset.figure], layout=fig.layout;
  if(narrow){layout.margin={l:48,r:8,t:layout.showlegend?96:30,b:40};}
  Plotly.newPlot(div,fig.data,layout,{responsive:true,displaylogo:false,displayModeBar:narrow?false:'hover'});
});
var box=document.getElementById('filter'), count=document.getElementById('shown');
function apply(){
  var q=box.value.trim().toLowerCase(), n=0, all=document.querySelectorAll('section.scenario');
  all.forEach(function(sec){
    var own=!q||sec.dataset.text.indexOf(q)>=0, any=false;
    sec.querySelectorAll('tr.claim').forEach(function(tr){
      var hit=own||tr.dataset.text.indexOf(q)>=0; tr.classList.toggle('hidden',!hit); any=any||hit;});
    var show=own||any; sec.classList.toggle('hidden',!show); if(show){n++;}
  });
  count.textContent=n+' of '+all.length+' shown';
}
box.addEventListener('input',apply); apply();
})();
"""


def render(sections: Sequence[Section], sweeps: Sequence[SweepSection] = (), command: str = "",
           title: str = "oscadapt report") -> str:
    """The page, as text (see the module's docstring)."""
    import oscadapt

    versions = package_versions()
    versions["python"] = platform.python_version()
    figures = [s.figure for s in sections] + [s.figure for s in sweeps]
    body = "".join(_section_html(s, k) for k, s in enumerate(sections))
    body += "".join(_sweep_html(s, len(sections) + k) for k, s in enumerate(sweeps))
    n_claims = sum(len(s.claims) for s in sections)
    n_ok = sum(c["as_expected"] for s in sections for c in s.claims)
    toc = " · ".join(f"<a href='#{_esc(s.id)}'>{_esc(s.id)}</a>" for s in [*sections, *sweeps])
    summary = (f"{n_ok} of {n_claims} claims have the expected verdict. " if n_claims else "")
    data = json.dumps({"figures": figures}, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="{CSP}">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{_esc(title)}</title><style>{STYLE}</style></head>
<body><header><h1>{_esc(title)}</h1>
<p>{summary}Direct adaptive control of non-linear oscillators (Hong &amp; Bernstein 2001), simulated by
oscadapt {_esc(oscadapt.__version__)}. Drag on a figure to zoom (double-click resets), hover for values,
click a legend entry to hide a curve. Curves are drawn from at most {MAX_POINTS} points each (the
minimum and maximum of each stretch of samples); the CSV files hold every sample.</p>
<div class="bar"><label for="filter">Filter</label><input id="filter" type="search"
placeholder="scenario, claim, run or words of a claim" autocomplete="off"><span id="shown"></span></div>
<nav class="meta">{toc}</nav></header>
<main>{body}</main>
<footer><h3>Made by</h3><pre class="scroll" id="command">{_esc(command)}</pre>
<p>{_esc(time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime()))} on {_esc(platform.platform())}</p>
<table class="versions"><tbody>{''.join(f'<tr><td>{_esc(k)}</td><td>{_esc(v)}</td></tr>' for k, v in versions.items())}
</tbody></table></footer>
<script type="application/json" id="report-data">{data}</script>
<script>{_plotly_js()}</script>
<script>{SCRIPT}</script>
</body></html>
"""


def check_page(out) -> None:
    """Refuse, without writing anything, an ``out`` where ``index.html`` could not be written:
    a folder that holds files oscadapt did not write, or an ``index.html`` it did not write
    (:mod:`oscadapt.output`'s policy)."""
    from .errors import OutputError
    from .output import OutputDir, check_output_dir

    folder = Path(out)
    if check_output_dir(folder) and PAGE not in OutputDir(folder).written() and \
            os.path.lexists(folder / PAGE):
        raise OutputError(f"{folder / PAGE} exists and oscadapt did not write it; move it away or "
                          "choose another --out")


def write_report(out_dir, sections: Sequence[Section], sweeps: Sequence[SweepSection] = (),
                 command: str = "") -> Path:
    """Write ``index.html`` into the prepared output folder ``out_dir``
    (:func:`oscadapt.output.prepare_output_dir`), whole or not at all."""
    from .output import write_text_atomic

    return write_text_atomic(out_dir.file(PAGE), render(sections, sweeps, command))


def report(out, ids: Sequence[str] | None = None, engine: str = "reference", jobs: int | None = None,
           command: str = "", progress: Callable[[str], None] | None = None) -> Path:
    """Simulate the experiments ``ids`` (ids or TOML paths; default: the paper's), check their
    claims and write ``out/index.html`` (nothing else). Every id is loaded, and the folder
    checked, before anything runs."""
    from .errors import check_integer
    from .output import prepare_output_dir
    from .reproduce import _experiments, available_cores
    from .scenarios import load_scenario, paper_ids

    ids = list(ids) if ids else paper_ids()
    for sid in ids:
        load_scenario(sid)  # an unknown id is refused here, before anything runs
    check_page(out)
    out_dir = prepare_output_dir(out)
    jobs = available_cores() if jobs is None else check_integer("jobs", jobs, minimum=1)
    sections = []
    for k, done in enumerate(_experiments(ids, engine, False, jobs), start=1):
        sections.append(Section.of(done.scenario, done.runs, done.results, done.seconds))
        if progress:
            progress(f"[{k:2d}/{len(ids)}] {done.scenario.id:<22s} {len(done.runs)} run(s) in "
                     f"{done.seconds:6.2f} s")
    return write_report(out_dir, sections, command=command)

"""Figures in the paper's panel layouts: one PNG per scenario.

    runs = {n: oa.simulate(sc.variant(n)) for n in ["main", *sc.variant_names]}
    plot_figure(sc, runs, "out/fig.png")

The layout is ``scenario.data["plot"]["layout"]`` (``"gains"`` when a scenario has none):

- ``gains`` (Figs. 1, 3): (a) K1, K2 (b) phi (c) u (d) r_des, r.
- ``phase`` (Figs. 5, 7, 8, 9): (a) phase plot r, r' (held part dashed, adapting part solid,
  and the command's path when it moves) beside (b) K1, K2 (c) phi (d) u (e) r, r_des.
- ``stick-slip`` (Fig. 12): (a) K1, K2 (b) phi (c) u (d) command, r and the bar position zeta.
- ``comparison`` (Figs. 13-15): the linear controller (a) u with the non-linearity and (b) r with
  and without it, the adaptive controller (c) u (d) r; any further variant (input-relay's M = 1)
  adds (e) r (f) u of that run, marked where it diverged.
- ``quadratic`` (Fig. 16): (a) u (b) r with a linear input, (c) u (d) r with the odd quadratic.
- ``overlay`` (the scenarios beyond the paper): every run on the same axes, one colour each:
  (a) r and r_des (b) K1 (c) K2 (d) phi (e) u, and (f) the disturbance or the Nussbaum gain k
  where the runs have one; the runs that finished set the scale, and a run that diverged leaves
  the axes and ends where it stopped. ``plot.main_label`` names the main run in the legend.

Figures are drawn on a :class:`matplotlib.figure.Figure` (no pyplot state) and written whole or
not at all.
"""

from __future__ import annotations

import io
import math
import re
from pathlib import Path

import matplotlib
import numpy as np
from cycler import cycler
from matplotlib.figure import Figure

from .output import atomic_file
from .scenarios.schema import LAYOUTS  # the values of plot.layout, one per entry of DRAW

__all__ = ["DRAW", "LAYOUTS", "SINGLE_RUN_LAYOUTS", "plot_figure", "plot_run"]

TIME = "t [s]"
FIGSIZE, DPI = (10.0, 7.0), 110
#: Line styles in the order the curves of a panel (or the runs of an overlay) take them, so that
#: curves differ by style as well as by colour (a figure printed in grey, a reader who cannot
#: tell the colours apart).
LINESTYLES = ("-", "--", "-.", ":", (0, (5, 1, 1, 1, 1, 1)), (0, (1, 1)))
#: Colours that stay apart for the common colour-vision deficiencies (Okabe & Ito 2008).
COLOURS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9")
STYLE = {"font.size": 9, "axes.titlesize": 9, "legend.fontsize": 8, "axes.labelsize": 9,
         "xtick.labelsize": 8, "ytick.labelsize": 8, "lines.linewidth": 1.3,
         "axes.prop_cycle": cycler(color=COLOURS) + cycler(linestyle=LINESTYLES)}
#: The fixed layout (inches): margins, and the gaps between panels that hold a panel's title,
#: its x label and tick labels. Cheaper than matplotlib's constrained layout, which measured
#: every text of a figure for about half of its drawing time.
MARGIN = {"left": 0.7, "right": 0.25, "right_twin": 0.75, "top": 0.5, "bottom": 0.5, "legend_row": 0.2}
GAP_H, GAP_W, GAP_W_TWIN = 0.62, 0.7, 1.05
SOLID, DASHED = {"ls": "-"}, {"ls": "--"}
DIVERGED = {"color": "k", "ls": (0, (4, 2)), "lw": 1.0}  # where a run stopped
THIN = {"ls": "-", "lw": 0.9, "color": "0.45", "zorder": 1.5}  # under the other curves
LABELS = {"K1": "$K_1$", "K2": "$K_2$", "phi": r"$\phi$", "u": "$u$", "f_u": "$f(u)$", "r": "$r$",
          "rdot": r"$\dot r$", "r_des": r"$r_{des}$", "zeta": r"$\zeta$"}


def _math_label(key: str) -> str:
    """``K1_2`` -> $K_{1,2}$, ``phi2`` -> $\\phi_{2}$, ``x3`` -> $x_{3}$; others as they are."""
    m = re.fullmatch(r"([A-Za-z]+?)(\d+(?:_\d+)?)", key)
    if not m:
        return LABELS.get(key, key)
    name = {"phi": r"\phi"}.get(m.group(1), m.group(1))
    return f"${name}_{{{m.group(2).replace('_', ',')}}}$"


def _line(traj, key, label=None, style=SOLID, color=None):
    """One curve of a panel: signal ``key`` of ``traj``."""
    return traj, key, label or LABELS.get(key) or _math_label(key), {**({"color": color} if color else {}), **style}


def _panel(ax, letter, title, lines, ylabel, *, adapt_from=None, twin=None, note=None):
    """A time panel: the curves, axis labels, a legend where there are several curves, the
    instant adaptation starts (dotted) and where a run diverged. ``twin`` = (lines, ylabel)
    puts more curves on a right-hand axis; ``note`` is written in the top left corner."""
    handles, runs = [], {}
    for axis, group, label in ((ax, lines, ylabel), *([(ax.twinx(), *twin)] if twin else [])):
        for traj, key, name, style in group:
            if key in traj:
                # a curve the y label names alone needs no legend entry
                handles += axis.plot(traj.t, traj[key], label=f"_{name}" if name == label else name, **style)
                runs.setdefault(id(traj), (traj, handles[-1].get_color()))
        axis.set_ylabel(label)
        if axis is not ax and group:  # the right-hand axis in its curves' colour
            axis.tick_params(axis="y", colors=group[0][3].get("color", "k"))
            axis.yaxis.label.set_color(group[0][3].get("color", "k"))
    if twin:  # the left axis (legend, insets) above the right one
        ax.set_zorder(1)
        ax.patch.set_visible(False)
    ax.set_xlabel(TIME)
    ax.set_title(f"({letter}) {title}", loc="left", y=1.0)  # placed, not measured
    _adapt_line(ax, adapt_from, [traj for traj, _ in runs.values()])
    if len(handles) == 1:  # a lone curve is named by the panel's y label, not in the legend
        handles[0].set_label(f"_{handles[0].get_label().lstrip('_')}")
    several = len(runs) > 1
    for traj, colour in runs.values():  # in the colour of the run that diverged, where there are several
        if traj.diverged:
            handles.append(ax.axvline(traj.t_stop, **{**DIVERGED, **({"color": colour} if several else {})},
                                      label=f"diverged, t = {traj.t_stop:.3g}"))
    if not handles:
        ax.text(0.5, 0.5, "not in this run", transform=ax.transAxes, ha="center", color="0.4")
    if note:
        ax.text(0.02, 0.96, note, transform=ax.transAxes, va="top", fontsize=8,
                bbox={"boxstyle": "round", "fc": "w", "ec": "k", "alpha": 0.9})


def _adapt_line(ax, adapt_from, runs):
    t_end = max((traj.t[-1] for traj in runs if len(traj.t)), default=0.0)
    if adapt_from is not None and 0 < adapt_from < t_end:
        ax.axvline(adapt_from, color="0.3", ls=":", lw=1)


def _zoom(ax, t1, bounds=(0.45, 0.1, 0.5, 0.38)):
    """An inset repeating the panel's curves over [0, t1], where a fast start is crowded."""
    ins = ax.inset_axes(bounds)
    for line in ax.get_lines():
        x = np.asarray(line.get_xdata(), float)
        if len(x) > 2:  # the curves, not the vertical markers
            keep = x <= t1
            ins.plot(x[keep], np.asarray(line.get_ydata(), float)[keep], color=line.get_color(),
                     ls=line.get_linestyle(), lw=line.get_linewidth())
    ins.set_xlim(0.0, t1)
    ins.tick_params(labelsize=7)
    ins.set_title(f"$0 \\leq t \\leq {t1:g}$ s", fontsize=7, pad=2)


def _gains(ax, letter, traj, adapt_from=None):
    _panel(ax, letter, "gains", [_line(traj, "K1"), _line(traj, "K2", style=DASHED)],
           "$K_1$, $K_2$", adapt_from=adapt_from)


def _phase(ax, letter, traj, adapt_from):
    """r' against r: the held part (t < adapt_from) dashed, the adapting part solid, the
    command's own path thin when it moves, the start marked."""
    r, rdot, t = traj["r"], traj["rdot"], traj.t
    a = adapt_from if adapt_from is not None else 0.0  # no adaptation: one solid path
    cut = int(np.searchsorted(t, a))  # first adapting sample; both parts share it
    if cut > 0:
        ax.plot(r[:cut + 1], rdot[:cut + 1], color="C0", ls="--", lw=1.0,
                label=f"adaptation held ($t < {a:g}$)")
    if cut < len(t):
        ax.plot(r[cut:], rdot[cut:], color="C1", ls="-",
                label=(f"adapting ($t \\geq {a:g}$)" if cut > 0 else
                       "adapting" if adapt_from is not None else "trajectory"))
    if "r_des" in traj and len(t) and np.ptp(traj["r_des"]) > 0:
        rdot_des = traj["rdot_des"] if "rdot_des" in traj else np.gradient(traj["r_des"], t)
        ax.plot(traj["r_des"], rdot_des, label=r"$r_{des}$, $\dot r_{des}$", **THIN)
    if len(t):
        ax.plot(r[:1], rdot[:1], "ko", ms=4, label="start")
    ax.set_xlabel("$r$")
    ax.set_ylabel(r"$\dot r$")
    ax.set_title(f"({letter}) phase plot", loc="left", y=1.0)
    ax.set_aspect("equal", adjustable="datalim")


def _grid(fig, rows, cols):
    return [fig.add_subplot(rows, cols, k + 1) for k in range(rows * cols)]


def _draw_gains(fig, sc, runs, stick_slip=False):
    m, a = runs["main"], sc.adapt_from
    axes = _grid(fig, 2, 2)
    _gains(axes[0], "a", m, a)
    _panel(axes[1], "b", r"$\phi$", [_line(m, "phi")], r"$\phi$", adapt_from=a)
    _panel(axes[2], "c", "control", [_line(m, "u")], "$u$", adapt_from=a)
    if stick_slip:
        _panel(axes[3], "d", r"command, $r$ and bar position $\zeta$",
               [_line(m, "r_des", "command", THIN), _line(m, "r", color="C0")], "$r$",
               twin=([_line(m, "zeta", style=DASHED, color="C1")], r"$\zeta$ (dashed)"))
        _zoom(axes[3], 1.0)
    else:
        _panel(axes[3], "d", "position", [_line(m, "r_des", color="0.3"),
                                          _line(m, "r", style=DASHED, color="C0")],
               r"$r_{des}$, $r$", adapt_from=a)


def _signals(traj, pattern: str) -> list[str]:
    """The signals of ``traj`` whose names match ``pattern`` (in CSV order)."""
    rx = re.compile(pattern + "$")
    return [c for c in traj.columns if rx.match(c)]


def _draw_statespace(fig, sc, runs):
    """A state-space loop (Theorem 1 and its corollaries): the error or output signals (with
    the command when there is one), the inputs, the gains K and phi."""
    m, a = runs["main"], sc.adapt_from
    axes = _grid(fig, 2, 2)
    if "r_des" in m:
        first = ([_line(m, "r_des", color="0.3"), _line(m, "r", style=DASHED, color="C0")], r"$r_{des}$, $r$")
    else:
        first = ([_line(m, k) for k in _signals(m, r"y\d+|x\d+")], "$y$, $x$")
    _panel(axes[0], "a", "output" if "r_des" not in m else "position", *first, adapt_from=a)
    _panel(axes[1], "b", "control", [_line(m, k) for k in _signals(m, r"u\d*")], "$u$", adapt_from=a)
    _panel(axes[2], "c", "gains", [_line(m, k) for k in _signals(m, r"K\d+(_\d+)?")], "$K$", adapt_from=a)
    _panel(axes[3], "d", r"$\phi$", [_line(m, k) for k in _signals(m, r"phi\d*")], r"$\phi$", adapt_from=a)


def _draw_phase(fig, sc, runs):
    m, a = runs["main"], sc.adapt_from
    gs = fig.add_gridspec(2, 3, width_ratios=[1.7, 1, 1])
    _phase(fig.add_subplot(gs[:, 0]), "a", m, a)
    small = [fig.add_subplot(gs[i, j]) for i in (0, 1) for j in (1, 2)]
    _gains(small[0], "b", m, a)
    _panel(small[1], "c", r"$\phi$", [_line(m, "phi")], r"$\phi$", adapt_from=a)
    _panel(small[2], "d", "control", [_line(m, "u")], "$u$", adapt_from=a)
    _panel(small[3], "e", "position", [_line(m, "r", color="C0"), _line(m, "r_des", style=THIN)],
           "$r$", adapt_from=a)


def _draw_comparison(fig, sc, runs):
    bare = next((n for n in sc.variant_names if n.startswith("linear-no-")), None)
    if bare is None or "linear" not in sc.variant_names:
        raise ValueError(f"{sc.id}: layout 'comparison' needs the variants 'linear' and "
                         f"'linear-no-...'; it has: {', '.join(sc.variant_names) or 'none'}")
    what = bare[len("linear-no-"):]
    extra = [n for n in sc.variant_names if n not in ("linear", bare)]
    _require(runs, ["main", "linear", bare, *extra])
    m, lin, lin0 = runs["main"], runs["linear"], runs[bare]
    fig.set_size_inches(FIGSIZE[0], FIGSIZE[1] + 1.5 * len(extra))
    axes = _grid(fig, 2 + len(extra), 2)
    _panel(axes[0], "a", f"linear controller, with {what}", [_line(lin, "u")], "$u$")
    _panel(axes[1], "b", "linear controller",
           [_line(lin0, "r", f"without {what}", DASHED, "C1"), _line(lin, "r", f"with {what}", SOLID, "C0"),
            _line(lin, "r_des", style=THIN)], "$r$")
    _panel(axes[2], "c", "adaptive controller", [_line(m, "u")], "$u$")
    _panel(axes[3], "d", "adaptive controller", [_line(m, "r"), _line(m, "r_des", style=THIN)], "$r$")
    letters = iter("efghijklmnop")
    for k, name in enumerate(extra):
        run = runs[name]
        title = f"adaptive controller, variant {name}"
        _panel(axes[4 + 2 * k], next(letters), title, [_line(run, "r"), _line(run, "r_des", style=THIN)],
               "$r$", note=run.message.replace(": ", ":\n", 1) if run.diverged else None)
        _panel(axes[5 + 2 * k], next(letters), title, [_line(run, "u")], "$u$")
        if len(run.t) and np.ptp(run["u"]) > 1e3:  # a blow-up: a scale that shows the decades
            axes[5 + 2 * k].set_yscale("symlog", linthresh=10.0)
            axes[5 + 2 * k].yaxis.get_major_locator().set_params(numticks=7)


def _draw_quadratic(fig, sc, runs):
    _require(runs, ["main", "linear-input"])
    axes = _grid(fig, 2, 2)
    for row, (name, what) in enumerate((("linear-input", "linear input $f(u) = u$"),
                                        ("main", r"odd quadratic input $f(u) = \mathrm{sign}(u)\,u^2$"))):
        run = runs[name]
        _panel(axes[2 * row], "ac"[row], what, [_line(run, "u")], "$u$")
        axes[2 * row].axhline(0.0, color="0.6", lw=0.7)
        _panel(axes[2 * row + 1], "bd"[row], what, [_line(run, "r"), _line(run, "r_des", style=THIN)], "$r$")


def _draw_overlay(fig, sc, runs):
    names = ["main", *sc.variant_names]
    _require(runs, names)
    label = {"main": sc.data.get("plot", {}).get("main_label", "main")}
    m = runs["main"]
    extra = next((k for k in ("d", "k") if any(k in runs[n] for n in names)), None)
    keys = ["r", "K1", "K2", "phi", "u"] + ([extra] if extra else [])
    axes = _grid(fig, 3, 2)
    titles = {"r": "position (thin: r_des)", "K1": "$K_1$", "K2": "$K_2$", "phi": r"$\phi$",
              "u": "control", "d": "disturbance", "k": "Nussbaum gain $k$"}
    for ax, letter, key in zip(axes, "abcdef", keys):
        lines = [_line(runs[n], key, label.get(n, n), {"ls": LINESTYLES[j % len(LINESTYLES)]}, f"C{j}")
                 for j, n in enumerate(names) if key in runs[n]]
        if key == "r":
            lines.append(_line(m, "r_des", "$r_{des}$", THIN))
        _panel(ax, letter, titles[key], lines, LABELS.get(key, key))
        finished = [runs[n][key] for n in names if runs[n].status == "ok" and len(runs[n].t) and key in runs[n]]
        if finished and any(runs[n].status != "ok" for n in names):  # the runs that finished set the scale;
            lo = min(float(np.min(v)) for v in finished)  # a diverging one leaves the axes
            hi = max(float(np.max(v)) for v in finished)
            pad = 0.1 * max(hi - lo, 1e-12)
            ax.set_ylim(lo - pad, hi + pad)
        elif any(len(runs[n].t) and np.ptp(runs[n][key]) > 1e3 for n in names):
            ax.set_yscale("symlog", linthresh=10.0)
    for ax in axes[len(keys):]:
        ax.set_axis_off()


def _require(runs, names):
    missing = [n for n in names if n not in runs]
    if missing:
        raise ValueError(f"runs is missing {', '.join(map(repr, missing))}: this layout plots "
                         + ", ".join(names))


DRAW = {"gains": _draw_gains, "phase": _draw_phase, "comparison": _draw_comparison,
        "quadratic": _draw_quadratic, "statespace": _draw_statespace, "overlay": _draw_overlay,
        "stick-slip": lambda fig, sc, runs: _draw_gains(fig, sc, runs, stick_slip=True)}


def figure_png(scenario, runs: dict) -> bytes:
    """``scenario``'s figure in the paper's panel layout, drawn from ``runs`` (``"main"`` and
    each variant name -> :class:`~oscadapt.sim.trajectory.Trajectory`), as PNG bytes."""
    layout = scenario.data.get("plot", {}).get("layout", "gains")  # one of DRAW: checked on load
    _require(runs, ["main"])
    figure = scenario.data.get("figure")
    title = scenario.title
    if figure is not None and not title.lower().startswith("fig"):
        title = f"Fig. {figure}: {title}"
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=FIGSIZE, dpi=DPI)
        DRAW[layout](fig, scenario, runs)
        _finish(fig, title)
        buffer = io.BytesIO()
        # zlib's fastest level: the same pixels in half the encoding time (30 ms against 65
        # ms a figure) for files about 8% larger
        fig.savefig(buffer, format="png", dpi=DPI, pil_kwargs={"compress_level": 1})
    return buffer.getvalue()


def _legend_entries(fig) -> tuple[list, list[str]]:
    """The labelled curves and markers of every panel, one per label (the first drawn)."""
    handles, labels = [], []
    for ax in fig.axes:
        for h in [*ax.get_lines(), *ax.collections]:
            label = h.get_label()
            if label and not label.startswith("_") and label not in labels:
                handles.append(h)
                labels.append(label)
    return handles, labels


def _finish(fig, title: str) -> None:
    """The title, one legend for the whole figure below the panels (never over the data), and
    the fixed layout of :data:`MARGIN`: the panels fill what the title, the legend and the
    gaps leave."""
    width, height = fig.get_size_inches()
    handles, labels = _legend_entries(fig)
    ncols = min(len(labels), 5) or 1
    rows = math.ceil(len(labels) / ncols)
    if labels:
        fig.legend(handles, labels, loc="lower center", ncols=ncols, frameon=False,
                   bbox_to_anchor=(0.5, 0.0), borderaxespad=0.3, handlelength=3.0)
    grids = [ax.get_subplotspec().get_gridspec() for ax in fig.axes if ax.get_subplotspec()]
    nrows = max(g.nrows for g in grids)
    ncols_panels = max(g.ncols for g in grids)
    twin = any(ax.yaxis.get_label_position() == "right" for ax in fig.axes)  # a twinx panel
    bottom = (MARGIN["bottom"] + rows * MARGIN["legend_row"]) / height
    top = 1.0 - MARGIN["top"] / height
    left = MARGIN["left"] / width
    right = 1.0 - (MARGIN["right_twin"] if twin else MARGIN["right"]) / width
    gap_w = GAP_W_TWIN if twin else GAP_W
    panel_h = (height * (top - bottom) - (nrows - 1) * GAP_H) / nrows
    panel_w = (width * (right - left) - (ncols_panels - 1) * gap_w) / ncols_panels
    fig.subplots_adjust(left=left, right=right, bottom=bottom, top=top,
                        hspace=GAP_H / panel_h, wspace=gap_w / panel_w)
    fig.suptitle(title, fontsize=11, y=1.0 - 0.12 / height, va="top")


def write_png(data: bytes, path) -> Path:
    """Write PNG bytes at ``path``, whole or not at all. Returns the path."""
    path = Path(path)
    with atomic_file(path, "wb") as fh:
        fh.write(data)
    return path


def plot_figure(scenario, runs: dict, path) -> Path:
    """Draw ``scenario``'s figure (:func:`figure_png`) and write it as a PNG at ``path``,
    whole or not at all. Returns the path."""
    return write_png(figure_png(scenario, runs), path)


#: Layouts that draw one run only; the others compare variants.
SINGLE_RUN_LAYOUTS = ("gains", "phase", "stick-slip", "statespace")


def plot_run(scenario, traj, path) -> Path:
    """Draw one run (``oscadapt run``): the scenario's own layout where it shows a single run,
    the gains layout otherwise."""
    default = "gains" if "f_u" in traj or "zeta" in traj else "statespace"
    layout = scenario.data.get("plot", {}).get("layout", default)
    if layout not in SINGLE_RUN_LAYOUTS:
        layout = default
    scenario = scenario.with_overrides({"plot.layout": layout})
    return plot_figure(scenario, {"main": traj}, path)

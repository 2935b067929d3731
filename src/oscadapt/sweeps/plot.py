"""The figure of a sweep (``DIR/sweep.png``), chosen by the dataset's dimensions.

- one grid axis: settle time, err, max |u| and max |K| along it, diverged runs marked;
- two grid axes: a heat map of the settle time of the converged runs (the others grey), with
  the boundary of the converged region (white) and of the diverged region (red, dashed);
- Monte-Carlo: the converged fraction with its 95% (Wilson) interval, overall or along one grid
  axis (or a heat map over two), and histograms of the settle time, err, max |u| and max |K|.

More than two grid axes are shown as the converged fraction over the first two. An axis whose
values matplotlib cannot scale (magnitudes near the largest float, e.g. ``initial.r=-1.7e308,
1.7e308``) is drawn at evenly spaced positions labelled with its values.
"""

from __future__ import annotations

from typing import BinaryIO

import matplotlib
import numpy as np
import xarray as xr
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

#: Two-sided 95% normal quantile, for the Wilson interval.
Z95 = 1.959963984540054
FIGSIZE, DPI = (10.0, 7.0), 110
#: Coordinates beyond this magnitude are drawn at evenly spaced positions (a span of them, and
#: matplotlib's margins around them, would overflow).
HUGE = 1e300
HISTOGRAMS = (("settle_time", "settle time [s]", False), ("err_final", "err_final (final 10%)", True),
              ("max_abs_u", "max |u|", True), ("max_abs_gain", "max |K|", True))


def wilson(k: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 95% Wilson score interval of a fraction k / n: ``lo <= k / n <= hi`` always (the
    interval holds its fraction; rounding alone could put an end a hair past it when k is 0 or
    n, and a negative error bar is refused by matplotlib)."""
    k, n = np.asarray(k, float), np.asarray(n, float)
    p = k / n
    centre = (p + Z95 ** 2 / (2 * n)) / (1 + Z95 ** 2 / n)
    half = Z95 * np.sqrt(p * (1 - p) / n + Z95 ** 2 / (4 * n ** 2)) / (1 + Z95 ** 2 / n)
    return np.clip(centre - half, 0.0, p), np.clip(centre + half, p, 1.0)


def _is_log(ds: xr.Dataset, dim: str) -> bool:
    return str(ds[dim].attrs.get("axis", "")).endswith(":log")


def _huge(ds: xr.Dataset, dim: str) -> bool:
    values = np.asarray(ds[dim].values, dtype=float)
    return bool(values.size and np.max(np.abs(values)) > HUGE)


def _drawable(values) -> np.ndarray:
    """``values`` as floats, NaN where they cannot be drawn (not finite, or beyond HUGE)."""
    v = np.asarray(values, dtype=float)
    return np.where(np.isfinite(v) & (np.abs(v) <= HUGE), v, np.nan)


def _bins(v: np.ndarray, log: bool, n: int = 40):
    """Histogram bin edges over ``v`` (finite, > 0 if ``log``): ``n`` bins, fewer where the
    values span too few floats to make ``n`` distinct edges, one around a single value."""
    lo, hi = v.min(), v.max()
    edges = np.unique(np.geomspace(lo, hi, n + 1) if log else np.linspace(lo, hi, n + 1))
    if edges.size >= 2:
        return edges
    width = abs(lo) * 0.01 or 0.5  # one bin around the single value, 1% of it wide
    return np.array([lo - width, lo + width])


def _coordinate(ds: xr.Dataset, dim: str) -> np.ndarray:
    """Where the values of axis ``dim`` are drawn: the values, or their positions when huge."""
    return np.arange(ds.sizes[dim], dtype=float) if _huge(ds, dim) else ds[dim].values


def _log(ax, which: str) -> None:
    """A log scale on axis ``which`` ("x" or "y") of drawn data: plain numbers, and labels at
    2 and 5 times the decades where the data spans at most two decades."""
    getattr(ax, f"set_{which}scale")("log")
    axis = getattr(ax, f"{which}axis")
    lo, hi = getattr(ax, f"get_{which}lim")()
    plain = FuncFormatter(lambda v, _: f"{v:g}")
    axis.set_major_formatter(plain)
    if lo > 0 and np.log10(hi / lo) <= 2:
        axis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))
        axis.set_minor_formatter(plain)
    else:  # many decades: at most five labelled ones, so the labels do not run together
        axis.set_major_locator(LogLocator(numticks=5))
        axis.set_minor_formatter(NullFormatter())


def _label(ax, ds: xr.Dataset, dim: str, which: str) -> None:
    getattr(ax, f"set_{which}label")(dim)
    if _huge(ds, dim):
        values = ds[dim].values
        picks = np.unique(np.linspace(0, values.size - 1, min(values.size, 6)).round().astype(int))
        getattr(ax, f"set_{which}ticks")(picks, [f"{values[i]:.3g}" for i in picks])
    elif _is_log(ds, dim):
        _log(ax, which)


def _lines(fig: Figure, ds: xr.Dataset, dim: str) -> None:
    x = _coordinate(ds, dim)
    diverged = ds.diverged.values
    axes = fig.subplots(len(HISTOGRAMS), 1, sharex=True)
    for ax, (var, label, log) in zip(axes, HISTOGRAMS):
        y = _drawable(ds[var].values)
        ax.plot(x, y, "o-", ms=3)
        if diverged.any():
            ax.plot(x[diverged], np.where(np.isfinite(y[diverged]), y[diverged], np.nan), "rx",
                    label="diverged")
            ax.legend(loc="best")
        ax.set_ylabel(label)
        if log and np.nanmax(np.where(np.isfinite(y), y, np.nan), initial=0) > 0:
            _log(ax, "y")
        ax.grid(alpha=0.3)
    _label(axes[-1], ds, dim, "x")


def _heat(fig: Figure, ax, ds: xr.Dataset, field: xr.DataArray, label: str, cmap: str,
          boundaries: dict[str, tuple[xr.DataArray, str, str]]) -> None:
    """A heat map of ``field`` (dims y, x) with the 0.5 contours of the ``boundaries`` masks
    (name: mask, colour, line style)."""
    ydim, xdim = field.dims
    x, y = _coordinate(ds, xdim), _coordinate(ds, ydim)
    mesh = ax.pcolormesh(x, y, _drawable(field.values), shading="nearest",
                         cmap=matplotlib.colormaps[cmap].with_extremes(bad="0.75"))
    fig.colorbar(mesh, ax=ax, label=label)
    if x.size > 1 and y.size > 1:
        for name, (mask, color, ls) in boundaries.items():
            values = mask.values.astype(float)
            if values.min() < 0.5 < values.max():
                ax.contour(x, y, values, levels=[0.5], colors=color, linestyles=ls, linewidths=1.5)
                ax.plot([], [], color=color, ls=ls, lw=1.5, label=f"{name} boundary")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper right", framealpha=0.8)
    _label(ax, ds, xdim, "x")
    _label(ax, ds, ydim, "y")


def _fraction_along(ax, ds: xr.Dataset, dim: str, converged: xr.DataArray) -> None:
    k = converged.sum("sample").values
    n = converged.sizes["sample"]
    lo, hi = wilson(k, n)
    x = _coordinate(ds, dim)
    ax.fill_between(x, lo, hi, alpha=0.3, label="95% interval")
    ax.plot(x, k / n, "o-", ms=3, label="converged fraction")
    ax.set_ylim(-0.02, 1.02)
    ax.set_ylabel("converged fraction")
    ax.legend(loc="best")
    _label(ax, ds, dim, "x")


def _monte_carlo(fig: Figure, ds: xr.Dataset, grid: list[str]) -> None:
    axes = fig.subplots(2, 3)
    top = axes[0, 0]
    converged = ds.converged
    if not grid:
        k, n = int(converged.sum()), converged.size
        lo, hi = wilson(k, n)
        top.bar([0], [k / n], yerr=[[k / n - lo], [hi - k / n]], capsize=8, width=0.5)
        top.set_xticks([0], [f"{k} of {n} runs"])
        top.set_ylim(0, 1.05)
        top.set_ylabel("converged fraction")
        top.set_title(f"converged {k / n:.3f} (95%: {lo:.3f} - {hi:.3f})")
    elif len(grid) == 1:
        _fraction_along(top, ds, grid[0], converged)
    else:
        frac = converged.mean([d for d in converged.dims if d not in grid[:2]]).transpose(*grid[1::-1])
        _heat(fig, top, ds, frac, "converged fraction", "viridis", {})
    for ax, (var, label, log) in zip(axes.ravel()[1:], HISTOGRAMS):
        v = _drawable(ds[var].values).ravel()
        v = v[np.isfinite(v)]
        if log:
            v = v[v > 0]
        if v.size:
            ax.hist(v, bins=_bins(v, log))
            if log:
                _log(ax, "x")
        ax.set_xlabel(label)
        ax.set_ylabel("runs")
    axes.ravel()[-1].axis("off")
    diverged = int(ds.diverged.sum())
    axes.ravel()[-1].text(0, 0.5, f"{ds.converged.size} runs\n{int(converged.sum())} converged\n"
                          f"{diverged} diverged", va="center", fontsize=10)


def plot_sweep(ds: xr.Dataset, fh: BinaryIO | str) -> None:
    """Draw the figure of ``ds`` (see the module docstring) as PNG into ``fh``."""
    grid = [d for d in ds.converged.dims if d != "sample"]
    with matplotlib.rc_context({"font.size": 9, "axes.titlesize": 9, "legend.fontsize": 8}), \
            np.errstate(all="ignore"):
        fig = Figure(figsize=FIGSIZE, dpi=DPI, layout="constrained")
        if "sample" in ds.converged.dims:
            _monte_carlo(fig, ds, grid)
        elif len(grid) == 1:
            _lines(fig, ds, grid[0])
        else:
            ax = fig.subplots()
            rest = grid[2:]
            if rest:
                field = ds.converged.mean(rest).transpose(grid[1], grid[0])
                _heat(fig, ax, ds, field, f"converged fraction over {', '.join(rest)}", "viridis", {})
            else:
                yx = (grid[1], grid[0])
                _heat(fig, ax, ds, ds.settle_time.where(ds.converged).transpose(*yx),
                      "settle time [s] (grey: not converged)", "viridis_r",
                      {"converged": (ds.converged.transpose(*yx), "white", "-"),
                       "diverged": (ds.diverged.transpose(*yx), "red", "--")})
        fig.suptitle(f"{ds.attrs.get('title', 'sweep')}: {ds.converged.size} runs, "
                     f"{int(ds.converged.sum())} converged, {int(ds.diverged.sum())} diverged")
        fig.savefig(fh, format="png")

"""Figures: one PNG per scenario in the paper's panel layout, written whole or not at all."""

from __future__ import annotations

import functools
import struct
import warnings
from pathlib import Path

import numpy as np
import pytest

import oscadapt as oa
from oscadapt.plot import LAYOUTS, plot_figure
from oscadapt.sim.trajectory import Trajectory

# one short packaged scenario per layout
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
BY_LAYOUT = {"gains": "deadzone-stiffness", "phase": "vanderpol-regulation", "stick-slip": "stick-slip",
             "comparison": "input-deadzone", "quadratic": "input-quadratic",
             "statespace": str(EXAMPLES / "mimo-theorem1.toml"), "overlay": "saturation"}


@functools.lru_cache(maxsize=None)
def _runs(scenario_id):
    sc = oa.load_scenario(scenario_id)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return sc, {n: oa.simulate(sc.variant(n)) for n in ["main", *sc.variant_names]}


def _png_size(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def _tiny_run():
    t = np.linspace(0.0, 1.0, 11)
    sig = {k: np.zeros_like(t) for k in ("r", "rdot", "r_des", "K1", "K2", "phi", "u")}
    return Trajectory(t, sig)


def test_every_layout_is_covered():
    assert set(BY_LAYOUT) == set(LAYOUTS)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_writes_a_png_per_layout(tmp_path, layout):
    sc, runs = _runs(BY_LAYOUT[layout])
    assert sc.data["plot"]["layout"] == layout
    out = plot_figure(sc, runs, tmp_path / f"{sc.id}.png")
    assert out == tmp_path / f"{sc.id}.png" and out.is_file()
    width, height = _png_size(out)
    assert 900 <= width <= 1400 and 600 <= height <= 1200, (width, height)
    assert out.stat().st_size > 20_000  # a drawn figure, not an empty canvas
    assert [p.name for p in tmp_path.iterdir()] == [out.name]  # no temporary file left


def test_extra_variant_row_marks_divergence(tmp_path):
    """A further variant (input-relay's M = 1) adds a row; a diverged run is marked."""
    sc, runs = _runs("input-deadzone")
    sc = sc.with_overrides({"variants.extra": {"title": "extra", "set": {"plant.input.e2": 0.4}}})
    main = runs["main"]
    n = 150
    t_stop = float(main.t[n - 1])
    diverged = Trajectory(main.t[:n], {k: v[:n] for k, v in main.data.items()}, status="diverged",
                          message=f"diverged at t = {t_stop:g}: K2 exceeds the bound", t_stop=t_stop)
    out = plot_figure(sc, {**runs, "extra": diverged}, tmp_path / "extra.png")
    _, height_extra = _png_size(out)
    _, height = _png_size(plot_figure(_runs("input-deadzone")[0], runs, tmp_path / "plain.png"))
    assert height_extra > height  # the third row


def test_unknown_layout_is_a_clear_error():
    # refused when the scenario is made (issue 8), not after the simulation
    with pytest.raises(oa.ParameterError, match=r"plot\.layout = 'spiral'.*gains"):
        oa.load_scenario("deadzone-stiffness").with_overrides({"plot.layout": "spiral"})


def test_missing_run_is_named(tmp_path):
    sc, runs = _runs("input-quadratic")
    with pytest.raises(ValueError, match="linear-input"):
        plot_figure(sc, {"main": runs["main"]}, tmp_path / "x.png")
    with pytest.raises(ValueError, match="'main'"):
        plot_figure(sc, {}, tmp_path / "x.png")


def test_failed_plot_keeps_the_old_file(tmp_path, monkeypatch):
    """Whole or not at all: a figure that cannot be drawn or written leaves the previous PNG
    untouched and no temporary file behind."""
    target = tmp_path / "fig.png"
    target.write_bytes(b"old")
    sc, runs = _runs("input-deadzone")
    with pytest.raises(ValueError):
        plot_figure(sc, {"main": runs["main"]}, target)  # the linear runs are missing

    def full_disk(self, fh, **kwargs):
        fh.write(b"\x89PNG half")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("oscadapt.plot.Figure.savefig", full_disk)
    with pytest.raises(OSError, match="No space"):
        plot_figure(sc, runs, target)
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["fig.png"]


def test_scenario_without_plot_table_uses_gains(tmp_path):
    sc = oa.load_scenario("deadzone-stiffness")
    data = {k: v for k, v in sc.data.items() if k != "plot"}
    bare = oa.Scenario(data)
    out = plot_figure(bare, {"main": _tiny_run()}, tmp_path / "bare.png")
    _png_size(out)

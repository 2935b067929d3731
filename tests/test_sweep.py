"""Sweeps in this process: axes, runs, determinism, the dataset and its file, resume, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import xarray as xr

import oscadapt as oa
from oscadapt.cli import main
from oscadapt.errors import OscadaptError
from oscadapt.sweeps import Plan, VARIABLES, parse_axis, run_plan
from oscadapt.sweeps.plot import plot_sweep, wilson
from oscadapt.sweeps.spec import grid_axis, sample_axis, values_axis
from oscadapt.sweeps.store import missing

HS = "hardening-spring"
GRID = {"controller.lambda3": "1:100:4:log", "controller.p": "0.5:4:3"}


@pytest.fixture(scope="module")
def hardening():
    return oa.load_scenario(HS)


@pytest.fixture(scope="module")
def grid_ds(hardening):
    return oa.sweep(hardening, grid=GRID)


def run_cli(capsys, *argv):
    code = main(["sweep", *argv])
    out, err = capsys.readouterr()
    return code, out, err


# -- axes ----------------------------------------------------------------------------------------
def test_grid_values_and_sample_axes():
    assert np.array_equal(grid_axis("k", "1:3:3").values, [1.0, 2.0, 3.0])
    assert np.allclose(grid_axis("k", "1:100:3:log").values, [1.0, 10.0, 100.0])
    assert grid_axis("k", (1, 100, 3, "log")).spec == "1:100:3:log"
    assert np.array_equal(grid_axis("k", "5:5:1").values, [5.0])
    assert np.array_equal(values_axis("k", "0.1,2,-3").values, [0.1, 2.0, -3.0])
    assert np.array_equal(values_axis("k", [1, 2]).values, [1.0, 2.0])
    assert sample_axis("k", ("normal", 1, 2)).spec == "normal:1.0:2.0"
    axis = parse_axis("grid", "controller.lambda3=1:10:4")
    assert (axis.key, axis.argument) == ("controller.lambda3", "--grid controller.lambda3=1:10:4")


@pytest.mark.parametrize("kind, text, names", [
    ("grid", "controller.lambda3", "--grid"),
    ("grid", "=1:2:3", "--grid"),
    ("grid", "k=1:2", "--grid k"),
    ("grid", "k=1:2:3:4", "--grid k"),
    ("grid", "k=a:2:3", "--grid k"),
    ("grid", "k=1:inf:3", "--grid k"),
    ("grid", "k=1:2:0", "--grid k NUM"),
    ("grid", "k=1:2:1.5", "--grid k NUM"),
    ("grid", "k=0:2:3:log", "--grid k"),
    ("grid", "k=-1:-2:3:log", "--grid k"),
    ("values", "k=1,,2", "--values k"),
    ("values", "k=1,x", "--values k"),
    ("sample", "k=gauss:0:1", "--sample k"),
    ("sample", "k=uniform:2:1", "--sample k"),
    ("sample", "k=uniform:1", "--sample k"),
    ("sample", "k=normal:0:0", "--sample k"),
    ("sample", "k=lognormal:-1:0.5", "--sample k"),
])
def test_malformed_axes_name_the_argument(kind, text, names):
    with pytest.raises(OscadaptError) as info:
        parse_axis(kind, text)
    message = str(info.value)
    assert message.startswith(names) and "\n" not in message


def test_plan_refuses_inconsistent_definitions(hardening):
    lam = grid_axis("controller.lambda3", "1:2:2")
    b = sample_axis("plant.b", "uniform:2:4")
    for axes, kw, text in [([], {}, "at least one"), ([lam, lam], {}, "more than one axis"),
                           ([b], {}, "--samples"), ([lam], {"n": 3}, "--sample"),
                           ([b], {"n": 0}, "--samples"), ([b], {"n": 3, "seed": -1}, "--seed")]:
        with pytest.raises(OscadaptError, match=text):
            Plan(hardening, axes, **kw)


def test_runs_are_the_grid_in_c_order_and_chunks_do_not_change_them(hardening):
    plan = Plan(hardening, [grid_axis("controller.lambda3", "1:3:3"),
                            values_axis("plant.b", "2,3"), sample_axis("initial.r", "normal:0:1")],
                n=4, seed=1)
    assert plan.dims == ("controller.lambda3", "plant.b", "sample") and plan.shape == (3, 2, 4)
    full = plan.overrides(np.arange(plan.size))
    lam = np.broadcast_to(np.array([1.0, 2.0, 3.0])[:, None, None], (3, 2, 4)).ravel()
    assert np.array_equal(full["controller.lambda3"], lam)
    assert np.array_equal(full["plant.b"], np.tile(np.repeat([2.0, 3.0], 4), 3))
    assert np.array_equal(full["initial.r"], np.tile(plan.draws["initial.r"], 6))
    for start, stop in missing([], plan.size, 5):
        part = plan.overrides(np.arange(start, stop))
        assert all(np.array_equal(part[k], full[k][start:stop]) for k in full)


def test_draws_depend_only_on_the_seed(hardening):
    axes = [sample_axis("plant.b", "uniform:2:4"), sample_axis("initial.r", "lognormal:1:0.5"),
            sample_axis("plant.damping.c", "normal:0.2:0.05")]
    a, b = Plan(hardening, axes, n=50, seed=7), Plan(hardening, axes, n=50, seed=7)
    rng = np.random.Generator(np.random.PCG64(7))
    assert np.array_equal(a.draws["plant.b"], rng.uniform(2, 4, 50))
    assert np.array_equal(a.draws["initial.r"], rng.lognormal(0.0, 0.5, 50))
    assert np.array_equal(a.draws["plant.damping.c"], rng.normal(0.2, 0.05, 50))
    assert all(np.array_equal(a.draws[k], b.draws[k]) for k in a.draws)
    assert not np.array_equal(Plan(hardening, axes, n=50, seed=8).draws["plant.b"], a.draws["plant.b"])


def test_array_entries_vary_the_whole_array():
    linear = oa.load_scenario("input-relay").variant("linear")
    plan = Plan(linear, [values_axis("controller.gains[1]", "-5,-3"),
                         grid_axis("controller.gains[0]", "-3:-1:3")])
    over = plan.overrides(np.arange(plan.size))
    assert list(over) == ["controller.gains"] and over["controller.gains"].shape == (6, 2)
    assert np.array_equal(over["controller.gains"][:3], [[-3, -5], [-2, -5], [-1, -5]])
    for axes, text in [([values_axis("controller.gains[2]", "1")], "not an entry"),
                       ([values_axis("controller.gains[0][0]", "1")], "not an entry"),
                       ([values_axis("controller.gainz[0]", "1")], "not a key"),
                       ([values_axis("controller.gains[0", "1")], "not a dotted key"),
                       ([values_axis("controller.gains[0]", "1"),
                         grid_axis("controller.gains", "1:2:2")], "cannot both")]:
        with pytest.raises(OscadaptError, match=text):
            Plan(linear, axes)
    ds = oa.sweep(linear, values={"controller.gains[1]": [-4.0, -3.0]})
    assert ds.max_abs_gain.values.tolist() == [4.0, 3.0]


# -- results ---------------------------------------------------------------------------------------
def test_dataset_labels_and_matches_simulate_many(hardening, grid_ds):
    ds = grid_ds
    assert ds.converged.dims == ("controller.lambda3", "controller.p")
    assert np.allclose(ds["controller.lambda3"], np.geomspace(1, 100, 4))
    assert set(ds.data_vars) == set(VARIABLES)
    lam, p = np.meshgrid(ds["controller.lambda3"], ds["controller.p"], indexing="ij")
    s = oa.simulate_many(hardening, {"controller.lambda3": lam.ravel(), "controller.p": p.ravel()},
                         summary=True)
    assert np.array_equal(ds.err_final.values.ravel(), s.err_final)
    assert np.array_equal(ds.settle_time.values.ravel(), s.settle_time, equal_nan=True)
    assert np.array_equal(ds.max_abs_gain.values.ravel(), s.max_abs_gain)
    assert np.array_equal(ds.converged.values, ds.err_final.values < 0.01)
    assert ds.converged.any() and not ds.converged.all()
    settled = ds.settle_time.values[ds.converged.values]
    assert np.all((settled > 20) & (settled < 40))  # the command steps at t = 20
    assert set(ds.status.values.ravel()) == {"ok"} and ds.steps.dtype == np.int64
    definition = json.loads(ds.attrs["sweep"])
    assert definition["axes"] == ["--grid controller.lambda3=1:100:4:log",
                                  "--grid controller.p=0.5:4:3"]
    assert json.loads(ds.attrs["scenario_data"])["id"] == HS
    assert "numba" in json.loads(ds.attrs["versions"]) and "fast" in ds.attrs["engine"]


def test_settle_time_against_a_trajectory(hardening):
    sc = hardening.with_overrides({"controller.lambda3": 20.0})
    ds = oa.sweep(sc, values={"controller.p": [1.0]})
    traj = oa.simulate(sc, engine="fast")
    err = np.maximum(np.abs(traj["x1"]), np.abs(traj["x2"]))
    assert float(ds.settle_time[0]) == traj.t[np.flatnonzero(err > 0.01)[-1]]
    assert float(ds.err_final[0]) == err[traj.t >= 0.9 * traj.t[-1] - 1e-12].max()


def test_diverged_runs_are_data():
    ds = oa.sweep("input-relay", values={"plant.input.M": [1.0, 2.0]})
    assert ds.diverged.values.tolist() == [True, False]
    assert ds.status.values.tolist() == ["diverged", "ok"]
    with pytest.warns(oa.DivergenceWarning):
        single = oa.simulate(oa.load_scenario("input-relay").variant("relay-M1"), engine="fast")
    assert float(ds.t_diverged[0]) == single.t_stop < 10 and np.isnan(ds.t_diverged[1])
    assert np.isnan(ds.settle_time[0]) and np.isinf(ds.err_final[0])


def test_any_chunk_size_gives_the_same_dataset(hardening, grid_ds):
    for chunk in (1, 5):
        assert oa.sweep(hardening, grid=GRID, chunk=chunk).identical(grid_ds)


def test_monte_carlo_with_a_grid_axis(hardening):
    kw = dict(values={"controller.lambda3": [5.0, 50.0]}, samples={"plant.b": "uniform:2:4"},
              n=6, seed=3)
    ds = oa.sweep(hardening, **kw)
    assert ds.converged.dims == ("controller.lambda3", "sample")
    assert np.array_equal(ds["plant.b"], np.random.Generator(np.random.PCG64(3)).uniform(2, 4, 6))
    assert oa.sweep(hardening, chunk=4, **kw).identical(ds)


# -- the folder: file, checkpoints, resume -------------------------------------------------------
def test_folder_file_resume_and_refusals(hardening, grid_ds, tmp_path):
    out = tmp_path / "s"
    ds = oa.sweep(hardening, grid=GRID, chunk=4, out=out)
    assert ds.identical(grid_ds)
    with xr.open_dataset(out / "sweep.nc") as back:
        assert back.load().identical(grid_ds)
    assert (out / "sweep.png").read_bytes()[:4] == b"\x89PNG"
    chunks = sorted((out / "chunks").iterdir())
    assert len(chunks) == 3
    chunks[1].unlink()
    dead = 2**22 + 12345  # above Linux's default pid_max: a killed writer's temporary
    (out / "chunks" / f".runs-000000000004-000000000008.npz.{dead}.abc123.tmp").write_bytes(b"partial")
    (out / "chunks" / ".notes.tmp").write_bytes(b"a user's")  # not a writer's name: kept
    again, done = run_plan(Plan(hardening, [parse_axis("grid", f"{k}={v}") for k, v in GRID.items()]),
                           chunk=3, out=out)
    assert done.resumed == 8 and again.identical(grid_ds)
    assert [p.name for p in (out / "chunks").glob(".*")] == [".notes.tmp"]
    names = sorted(p.name for p in (out / "chunks").glob("runs-*"))
    assert names[1:3] == ["runs-000000000004-000000000007.npz", "runs-000000000007-000000000008.npz"]
    for kw, text in [(dict(grid={**GRID, "controller.p": "0.5:4:4"}), "the axes"),
                     (dict(grid=GRID, samples={"plant.b": "uniform:2:4"}, n=2), "the axes"),
                     (dict(grid=GRID, scenario=hardening.with_overrides({"plant.b": 2.0})),
                      r"the scenario.s plant\.b \(2\.0 here, 3\.0 there\)")]:
        sc = kw.pop("scenario", hardening)
        with pytest.raises(OscadaptError, match=f"holds a different sweep: {text}"):
            oa.sweep(sc, out=out, **kw)
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(OscadaptError, match="did not write"):
        oa.sweep(hardening, grid=GRID, out=foreign)
    (out / "sweep.json").unlink()
    with pytest.raises(OscadaptError, match="chunks of no known sweep"):
        oa.sweep(hardening, grid=GRID, out=out)


def test_inconsistent_chunks_and_definitions_are_named(hardening, tmp_path):
    from oscadapt.sweeps.store import Store, differences

    plan = Plan(hardening, [parse_axis("grid", "controller.p=1:2:4")])
    definition = {**plan.definition(), "oscadapt": oa.__version__}
    store = Store(tmp_path / "o", definition, plan.size)
    store.prepare()
    # chunks that cannot be this sweep's are recomputed, each named in a warning (issue 16)
    for name, text in [("runs-000000000000-000000000002.npz", "cannot be read"),
                       ("runs-000000000002-000000000009.npz", "not runs of this sweep of 4")]:
        (store.chunks / name).write_bytes(b"")
        with pytest.warns(oa.errors.SweepWarning, match=f"{name}: it {text}|{name}: runs"):
            assert store.done() == []
        (store.chunks / name).unlink()
    # overlapping chunks of the same sweep (two runs with different --chunk) are both used
    results = {k: np.zeros(4, dtype=d) for k, (d, _) in VARIABLES.items()}
    store.write_chunk(0, 3, {k: v[:3] for k, v in results.items()})
    store.write_chunk(1, 4, {k: v[1:] for k, v in results.items()})
    assert store.done() == [(0, 3), (1, 4)] and missing(store.done(), 4, 2) == []
    other = {**definition, "scenario": "input-relay", "seed": 3, "oscadapt": "9.9"}
    assert [d.split(" (")[0] for d in differences(definition, other)] == [
        "the scenario", "--seed", "the oscadapt version"]
    (tmp_path / "o" / "sweep.json").write_text("{")
    with pytest.raises(OscadaptError, match="cannot be read"):
        Store(tmp_path / "o", definition, plan.size)


def test_missing_ranges():
    assert missing([], 7, 3) == [(0, 3), (3, 6), (6, 7)]
    assert missing([(0, 2), (5, 6)], 9, 2) == [(2, 4), (4, 5), (6, 8), (8, 9)]
    assert missing([(0, 9)], 9, 2) == []


# -- keys that cannot vary, loops the engine cannot run -------------------------------------------
def test_structure_and_unknown_keys_are_refused_naming_the_axis(hardening):
    with pytest.raises(OscadaptError, match=r"^--grid controller\.lambda33=1:2:2: .*not a known key"):
        oa.sweep(hardening, grid={"controller.lambda33": "1:2:2"}, chunk=1)
    with pytest.raises(OscadaptError, match=r"^--values t_end=.*cannot vary"):
        oa.sweep("input-relay", values={"t_end": [10, 20]})
    with pytest.raises(OscadaptError, match=r"^--values controller\.adapt_from=.*cannot vary"):
        oa.sweep("deadzone-stiffness", grid={"plant.b": "4:6:3"},
                 values={"controller.adapt_from": [5.0, 10.0]})
    with pytest.raises(OscadaptError, match=r"^--values plant\.b=-1\.0,0\.0,1\.0: plant\.b = 0"):
        oa.sweep(hardening, values={"plant.b": [-1.0, 0.0, 1.0]}, chunk=3)  # not at an end


MIMO_A = [[0.5, 1.0, 0.0], [0.0, 0.2, 1.0], [0.0, -1.0, -1.0]]


def test_mimo_study_runs_on_the_fast_engine(tmp_path):
    """The MIMO Monte-Carlo study of docs/studies.md: matrix entries varied per run."""
    sc = oa.load_scenario("examples/mimo-theorem1.toml").with_overrides({"model.A": MIMO_A})
    samples = {"plant.A[0][0]": "uniform:0.25:0.75", "plant.A[2][2]": "uniform:-1.5:-0.5"}
    ds = oa.sweep(sc, samples=samples, n=8, out=tmp_path / "m")
    assert ds.converged.dims == ("sample",) and (tmp_path / "m" / "sweep.nc").exists()
    assert bool(ds.converged.all()) and np.all(ds["plant.A[0][0]"].values >= 0.25)


# -- command line ------------------------------------------------------------------------------------
def test_cli_sweep_writes_and_resumes(capsys, tmp_path):
    out = str(tmp_path / "c")
    argv = ["input-relay", "--values", "plant.input.delta=0.05,0.2", "--grid",
            "plant.input.M=1:3:3", "--set", "controller.lambda3=500", "--chunk", "2", "--out", out]
    code, stdout, err = run_cli(capsys, *argv)
    assert code == 0 and stdout == ""
    assert err.count("\n") == 1 and "6 runs (0 resumed)" in err and "sweep.nc" in err
    ds = xr.open_dataset(f"{out}/sweep.nc")
    assert ds.converged.dims == ("plant.input.delta", "plant.input.M")
    assert json.loads(ds.attrs["scenario_data"])["controller"]["lambda3"] == 500
    code, _, err = run_cli(capsys, *argv)
    assert code == 0 and "6 runs (6 resumed)" in err
    code, _, err = run_cli(capsys, *argv[:-1], str(tmp_path / "c2"), "--seed", "1")
    assert code == 0


@pytest.mark.parametrize("argv, names", [
    (["--grid", "controller.lambda3=1:2", "--out", "X"], "--grid controller.lambda3"),
    (["--grid", "controller.lambda3=1:2:0", "--out", "X"], "--grid controller.lambda3 NUM"),
    (["--grid", "controller.lambda3=0:2:3:log", "--out", "X"], "--grid controller.lambda3"),
    (["--grid", "controller.nope=1:2:3", "--out", "X"], "--grid controller.nope=1:2:3"),
    (["--sample", "plant.b=beta:1:2", "--samples", "3", "--out", "X"], "--sample plant.b"),
    (["--sample", "plant.b=uniform:1:2", "--out", "X"], "--samples"),
    (["--grid", "plant.b=1:2:2", "--set", "plant.b=2", "--out", "X"], "plant.b"),
    (["--grid", "plant.b=1:2:2", "--workers", "0", "--out", "X"], "--workers"),
    (["--grid", "plant.b=1:2:2", "--chunk", "0", "--out", "X"], "--chunk"),
    (["--grid", "plant.b=1:2:2", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1",
      "--out", "X"], "--workers and --scheduler"),
    (["--out", "X"], "at least one"),
])
def test_cli_bad_input_is_one_line_and_exit_2(capsys, tmp_path, argv, names):
    argv = [str(tmp_path / a) if a == "X" else a for a in argv]
    code, _, err = run_cli(capsys, HS, *argv)
    assert code == 2 and err.count("\n") == 1 and names in err, err
    assert not (tmp_path / "X").exists()


def test_progress_bar_on_a_terminal(monkeypatch, capsys, hardening):
    monkeypatch.setattr("sys.stderr.isatty", lambda: True, raising=False)
    oa.sweep(hardening, values={"controller.p": [1.0, 2.0]}, chunk=1, progress=True)
    err = capsys.readouterr().err
    assert "2/2" in err and "run" in err


# -- figures -----------------------------------------------------------------------------------------
def _synthetic(dims: dict[str, int], log: str | None = None) -> xr.Dataset:
    rng = np.random.default_rng(0)
    shape = tuple(dims.values())
    err = rng.lognormal(-4, 2, shape)
    coords = {d: (d, np.geomspace(1, 100, n) if d == log else np.linspace(0, 1, n),
                  {"axis": f"--grid {d}=1:100:{n}" + (":log" if d == log else "")})
              for d, n in dims.items()}
    data = {"converged": err < 0.01, "err_final": err, "settle_time": rng.uniform(0, 30, shape),
            "max_abs_u": rng.lognormal(0, 1, shape), "max_abs_gain": rng.lognormal(0, 1, shape),
            "diverged": err > 1}
    return xr.Dataset({k: (tuple(dims), v) for k, v in data.items()}, coords=coords)


@pytest.mark.parametrize("dims", [{"a": 7}, {"a": 6, "b": 5}, {"a": 4, "b": 3, "c": 2},
                                  {"sample": 200}, {"a": 5, "sample": 40},
                                  {"a": 4, "b": 3, "sample": 20}, {"a": 1, "b": 1}])
def test_figures_for_every_layout(tmp_path, dims):
    path = tmp_path / "f.png"
    plot_sweep(_synthetic(dims, log="a"), str(path))
    assert path.read_bytes()[:4] == b"\x89PNG"


def test_wilson_interval():
    lo, hi = wilson(np.array([0, 50, 100]), 100)
    assert lo[0] == pytest.approx(0, abs=1e-12) and 0 < hi[0] < 0.05 and lo[1] < 0.5 < hi[1] and hi[2] == pytest.approx(1)

"""Trajectories and batch summaries as pandas and xarray objects, and one set of names."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import xarray as xr

import oscadapt as oa
from oscadapt import names
from oscadapt.sweeps.dataset import VARIABLES


@pytest.fixture(scope="module")
def relay_run():
    """A run with switching events and a stop (input-relay's M = 1 variant diverges)."""
    sc = oa.load_scenario("input-relay")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", oa.DivergenceWarning)
        return oa.simulate(sc.variant("relay-M1"), engine="fast")


def test_to_pandas_is_indexed_by_t(relay_run):
    frame = relay_run.to_pandas()
    assert frame.index.name == "t"
    assert np.array_equal(frame.index.to_numpy(), relay_run.t)
    assert list(frame.columns) == relay_run.columns[1:]
    for c in frame.columns:
        assert np.array_equal(frame[c].to_numpy(), relay_run[c], equal_nan=True)
    assert frame.attrs["status"] == relay_run.status == "diverged"


def test_to_xarray_round_trips_through_netcdf(relay_run, tmp_path):
    ds = relay_run.to_xarray()
    assert ds.t.attrs == {"units": "s", "long_name": "time"}
    assert ds.r.attrs["long_name"] == "position r" and ds.K1.attrs["long_name"] == "adaptive gain K1"
    assert all("units" in ds[v].attrs and "long_name" in ds[v].attrs for v in ds.variables)
    assert ds.sizes["event"] == len(relay_run.events) > 0
    t, slot, before, after = relay_run.events[0]
    assert (float(ds.event_t[0]), str(ds.event_slot[0].values), int(ds.event_from[0]),
            int(ds.event_to[0])) == (t, slot, before, after)
    assert json.loads(ds.attrs["diagnostics"])["steps"] == relay_run.diagnostics["steps"]
    assert ds.attrs["status"] == "diverged" and ds.attrs["t_stop"] == relay_run.t_stop
    path = tmp_path / "run.nc"
    ds.to_netcdf(path, engine="h5netcdf")
    with xr.open_dataset(path, engine="h5netcdf") as back:
        xr.testing.assert_identical(back.load(), ds)


def test_reference_engine_events_too():
    traj = oa.simulate("input-relay", engine="reference")
    ds = traj.to_xarray()
    assert ds.sizes["event"] == len(traj.events) > 0
    assert [str(s) for s in ds.event_slot.values[:3]] == [e[1] for e in traj.events[:3]]


def test_batch_summary_and_sweep_share_names():
    s = oa.simulate_many("deadzone-stiffness", {"controller.lambda3": [1.0, 10.0]}, summary=True)
    ds = s.to_xarray()
    assert ds.sizes == {"run": 2}
    assert np.array_equal(ds.err_final.values, s.err_final)
    assert np.array_equal(ds.converged.values, s.err_final < names.CONVERGED_BELOW)
    sweep = oa.sweep("deadzone-stiffness", values={"controller.lambda3": [1.0, 10.0]})
    for k in VARIABLES:  # the sweep's variables are the summary's, with the same attributes
        assert k in ds, k
        assert sweep[k].attrs == ds[k].attrs == names.quantity(k).attrs
        a, b = sweep[k].values, ds[k].values
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), k


def test_old_sweep_names_are_deprecated_aliases():
    sweep = oa.sweep("deadzone-stiffness", values={"controller.lambda3": [1.0, 10.0]})
    with pytest.warns(DeprecationWarning, match="'err' is now called 'err_final'"):
        old = sweep.err
    assert np.array_equal(old.values, sweep.err_final.values)
    with pytest.warns(DeprecationWarning, match="'diverged_at' is now called 't_diverged'"):
        assert np.array_equal(sweep.diverged_at.values, sweep.t_diverged.values, equal_nan=True)
    own = xr.Dataset({"err": ("x", [1.0, 2.0])})  # a dataset with its own 'err' keeps it
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert own.err.values.tolist() == [1.0, 2.0]


def test_names_table():
    assert names.quantity("K1_2").long_name == "adaptive gain K1,2"
    assert names.quantity("phi").long_name == "adaptive offset phi"
    assert names.quantity("t_diverged").units == "s"
    assert names.quantity("my_signal") == names.Quantity("my_signal", "1", "my_signal")
    with pytest.warns(DeprecationWarning):
        assert names.renamed("err") == "err_final"
    assert names.renamed("settle_time") == "settle_time"


def test_chunks_written_under_the_old_names_resume(tmp_path):
    """A sweep folder whose chunk files name err_final and t_diverged by their old names
    (err, diverged_at) resumes from them: nothing is recomputed, and the dataset is the same."""
    import zipfile

    from oscadapt.sweeps import Plan, parse_axis, run_plan

    sc = oa.load_scenario("deadzone-stiffness")
    plan = Plan(sc, [parse_axis("values", "controller.lambda3=1,3,10")])
    first, _ = run_plan(plan, chunk=2, out=tmp_path)
    for path in (tmp_path / "chunks").glob("runs-*.npz"):
        with zipfile.ZipFile(path) as archive:
            members = {i.filename: archive.read(i) for i in archive.infolist()}
        with zipfile.ZipFile(path, "w") as archive:
            for name, data in members.items():
                stem = name.removesuffix(".npy")
                old = {new: old for old, new in names.DEPRECATED.items()}.get(stem)
                archive.writestr(f"{old}.npy" if old else name, data)
        assert "err.npy" in zipfile.ZipFile(path).namelist()
    with warnings.catch_warnings():
        warnings.simplefilter("error", oa.SweepWarning)
        again, done = run_plan(plan, chunk=2, out=tmp_path)
    assert done.resumed == 3 and again.identical(first)

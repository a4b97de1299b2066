"""Provenance in every output: fields.nc (CF-1.8), fit JSON, model output, figures."""

import datetime as dt
import json
import platform
import socket
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from unittest import mock

import netCDF4
import numpy as np
import pytest
import xarray as xr

import heapflow.provenance as prov_mod
from heapflow.analysis.synthetic import SyntheticHeap, write_synthetic_run
from heapflow.cli import main
from heapflow.io.netcdf import read_fields, write_fields
from heapflow.provenance import figure_metadata, provenance

ROOT = Path(__file__).resolve().parents[1]
HEAP = SyntheticHeap(W=0.3, C=0.117 * (0.3 / 0.69) ** 2, h_wall=0.03)
MODEL_FLAGS = ["--q1", "11 cm^2/s", "--q2", "35 cm^2/s", "--width", "0.3 m", "--alpha1",
               "27.9", "--alpha-w", "29.7 deg", "--A", "0.028 m^2/s", "--B", "-0.015",
               "--nx", "30", "--times", "0.5,1.0"]


def _head_commit():
    out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                         text=True)
    return out.stdout.strip() if out.returncode == 0 else None


def check_provenance(p: dict, command: str | None = None):
    """The keys every output's provenance has, with the values of this environment."""
    assert p["heapflow_version"] == metadata.version("heapflow")
    assert p["python"] == platform.python_version()
    for lib in ("numpy", "numba", "h5py"):
        assert p[lib] == metadata.version(lib), lib
    assert p["lammps"] == metadata.version("lammps")  # installed with heapflow[lammps]
    assert p["git_commit"] == _head_commit()
    assert p["host"] == socket.gethostname()
    t = dt.datetime.strptime(p["time_utc"], "%Y-%m-%dT%H:%M:%SZ").replace(tzinfo=dt.UTC)
    assert abs((dt.datetime.now(dt.UTC) - t).total_seconds()) < 600
    assert p["command_line"] == (sys.argv if command is None else ["heapflow", command, "..."])


def test_provenance_records_the_environment():
    p = provenance(config={"a": 1}, seed=7)
    check_provenance(p)
    assert provenance(["heapflow", "x"])["command_line"] == ["heapflow", "x"]
    assert p["config"] == {"a": 1} and p["seed"] == 7
    assert "config" not in provenance() and "seed" not in provenance()
    json.dumps(p)  # plain JSON


def test_no_commit_outside_heapflows_own_repository(tmp_path, monkeypatch):
    """A heapflow installed inside some other git repository reports no commit."""
    other = tmp_path / "other"
    (other / "lib" / "heapflow").mkdir(parents=True)
    subprocess.run(["git", "init", "-q", str(other)], check=True)
    subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q",
                    "--allow-empty", "-m", "other"], cwd=other, check=True)
    monkeypatch.setattr(prov_mod, "__file__", str(other / "lib" / "heapflow" / "p.py"))
    prov_mod.git_state.cache_clear()
    try:
        assert prov_mod.git_state() == (None, None)
        assert provenance()["git_commit"] is None
    finally:
        monkeypatch.undo()
        prov_mod.git_state.cache_clear()
    assert prov_mod.git_state()[0] == _head_commit()


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    """fields.nc from ``heapflow analyze``, fit.json from ``heapflow fit``, model.nc from
    ``heapflow model``, figures from ``heapflow figures``."""
    d = tmp_path_factory.mktemp("prov")
    run = write_synthetic_run(d / "run", HEAP, np.arange(-0.5, 5.0, 0.1),
                              feed_zone_width=0.02, noise=(0.2e-3, 0.02))
    out = {"fields": d / "fields.nc", "fit": d / "fit.json", "model": d / "model.nc",
           "figs": d / "figs"}
    for args in (["analyze", str(run), "-o", str(out["fields"]), "--quiet"],
                 ["fit", str(out["fields"]), "-o", str(out["fit"])],
                 ["model", *MODEL_FLAGS, "-o", str(out["model"])],
                 ["figures", str(out["fields"]), "-o", str(out["figs"])]):
        # as the console script sees it: sys.argv is the command line
        with mock.patch.object(sys, "argv", ["heapflow", args[0], "..."]):
            assert main(args) == 0
    return out


def test_fields_nc_follows_cf_and_carries_provenance(outputs):
    with netCDF4.Dataset(outputs["fields"]) as nc:
        assert nc.Conventions == "CF-1.8"
        assert "heapflow analyze" in nc.history.splitlines()[0]
        check_provenance(json.loads(nc.provenance), "analyze")
        assert nc.heapflow_version == metadata.version("heapflow")
        want = {"x": ("X", "m"), "z": ("Z", "m"), "t": ("T", "s")}
        for name, (axis, units) in want.items():
            v = nc.variables[name]
            assert v.axis == axis and v.units == units and v.standard_name, name
            assert "_FillValue" not in v.ncattrs(), name
        assert nc.variables["t"].standard_name == "time"
        assert nc.variables["z"].positive == "up"
    ds = read_fields(outputs["fields"])
    assert ds.t.dtype == np.float64  # not decoded into datetimes


def test_fit_json_carries_provenance(outputs):
    fit = json.loads(outputs["fit"].read_text())
    check_provenance(fit["provenance"], "fit")
    assert "A" in fit and "C" in fit  # the fit itself is still there


def test_model_output_carries_provenance(outputs):
    with netCDF4.Dataset(outputs["model"]) as nc:
        assert nc.Conventions == "CF-1.8"
        check_provenance(json.loads(nc.provenance), "model")
        assert "_FillValue" not in nc.variables["x"].ncattrs()
    # the in-memory Dataset of the solver has it too
    from heapflow.model import solve

    ds = solve(feed=(11e-4, 35e-4), width=0.3, A=0.028, B=-0.015, alpha1=27.9,
               alpha_w=29.7, times=[0.5], nx=20)
    check_provenance(json.loads(ds.attrs["provenance"]))


def test_figures_carry_provenance_in_their_metadata(outputs):
    from PIL import Image

    pngs = sorted(outputs["figs"].glob("*.png"))
    assert pngs
    for png in pngs:
        with Image.open(png) as im:
            info = dict(im.info)
        assert info["Software"].startswith("heapflow ")
        check_provenance(json.loads(info["provenance"]), "figures")
    for pdf in outputs["figs"].glob("*.pdf"):
        raw = pdf.read_bytes()
        assert b"/Creator (heapflow " in raw and b"heapflow_version" in raw


def test_rewriting_a_file_keeps_its_history(tmp_path):
    ds = xr.Dataset({"a": (("t", "x"), np.zeros((2, 3)))},
                    coords={"t": [0.0, 1.0], "x": [0.0, 0.1, 0.2]})
    write_fields(ds, tmp_path / "a.nc", prov=provenance(command_line=["first"]))
    again = read_fields(tmp_path / "a.nc")
    write_fields(again, tmp_path / "b.nc", prov=provenance(command_line=["second"]))
    hist = read_fields(tmp_path / "b.nc").attrs["history"].splitlines()
    assert len(hist) == 2 and "second" in hist[0] and "first" in hist[1]
    assert "Conventions" not in ds.attrs  # the caller's Dataset is not changed


def test_figure_metadata_per_format():
    p = provenance(command_line=["x"])
    assert set(figure_metadata("png", p)) == {"Software", "provenance"}
    assert json.loads(figure_metadata("pdf", p)["Subject"]) == p
    assert "Description" in figure_metadata("svg", p) and figure_metadata("eps", p) == {}


def test_the_model_plot_carries_provenance_in_its_metadata(tmp_path):
    from PIL import Image

    png = tmp_path / "model.png"
    with mock.patch.object(sys, "argv", ["heapflow", "model", "..."]):
        assert main(["model", *MODEL_FLAGS, "-o", str(tmp_path / "m.nc"),
                     "--plot", str(png)]) == 0
    with Image.open(png) as im:
        info = dict(im.info)
    check_provenance(json.loads(info["provenance"]), "model")

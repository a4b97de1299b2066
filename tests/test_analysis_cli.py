"""heapflow analyze / fit / figures on a run directory that follows the contract."""

import json

import numpy as np
import pytest

from heapflow.analysis.synthetic import SyntheticHeap, write_synthetic_run
from heapflow.cli import main

HEAP = SyntheticHeap(W=0.3, C=0.117 * (0.3 / 0.69) ** 2, h_wall=0.03)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return write_synthetic_run(tmp_path_factory.mktemp("cli") / "run", HEAP,
                               np.arange(-0.5, 7.0, 0.1), feed_zone_width=0.02,
                               noise=(0.2e-3, 0.02))


@pytest.mark.slow
def test_analyze_fit_figures(run_dir, tmp_path, capsys):
    nc = tmp_path / "fields.nc"
    assert main(["analyze", str(run_dir), "-o", str(nc), "--quiet"]) == 0
    assert nc.is_file() and "wrote" in capsys.readouterr().out
    assert main(["fit", str(nc), "--json", "-o", str(tmp_path / "fit.json")]) == 0
    fit = json.loads(capsys.readouterr().out)
    assert fit == json.loads((tmp_path / "fit.json").read_text())
    assert fit["A"]["method"] == "deming"
    assert fit["A"]["value"] == pytest.approx(HEAP.A, rel=0.05)
    assert set(fit["flux_slope"]["methods"]) == {"deming", "ols_q_on_slope", "ols_slope_on_q"}
    assert main(["fit", str(nc)]) == 0
    table = capsys.readouterr().out
    assert "paper" in table and "alpha_w" in table
    # the measured fields serve as a "model" too: same names, zero RMS against themselves
    assert main(["fit", str(nc), "--json", "--model", str(nc)]) == 0
    rms = json.loads(capsys.readouterr().out)["model_rms"]
    assert rms["q_dev"] < 1e-15 and rms["h_dev"] < 1e-15 and rms["mean_slope"] < 1e-12
    assert main(["fit", str(nc), "--model", "auto"]) == 0
    assert "RMS measured - model (moving-front" in capsys.readouterr().out
    figs = tmp_path / "figs"
    assert main(["figures", str(nc), "-o", str(figs), "--model", str(nc)]) == 0
    names = sorted(p.name for p in figs.iterdir())
    assert names == ["transition.pdf", "transition.png", "wedge.pdf", "wedge.png"]
    assert all((figs / n).stat().st_size > 10_000 for n in names)


def test_cli_errors_are_one_line_exit_2(tmp_path, capsys):
    assert main(["analyze", str(tmp_path), "-o", str(tmp_path / "f.nc")]) == 2
    err = capsys.readouterr().err
    # an empty folder is neither a run directory nor a folder of dumps: the error says both
    assert err.startswith("heapflow: error:") and err.count("\n") == 1
    assert "no run.h5 and no LAMMPS dump files" in err
    assert not (tmp_path / "f.nc").exists()
    (tmp_path / "broken.nc").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 50)
    assert main(["fit", str(tmp_path / "broken.nc")]) == 2
    assert "broken.nc: not a readable netCDF file" in capsys.readouterr().err
    assert main(["analyze", str(tmp_path), "-o", "x.nc", "--q1", "11 kg"]) == 2
    assert "--q1" in capsys.readouterr().err


def test_surface_only_fields_like_a_video(run_dir, tmp_path, capsys):
    """Experiments give h(x, t) only: fit gives C, n and the angles (A, B n/a) and figures
    draws the wedge panels only."""
    from heapflow.analysis.pipeline import analyze_run
    from heapflow.io.netcdf import write_fields

    ds = analyze_run(run_dir)
    surf = ds[["surface_height", "h_dev", "x_front", "mean_slope", "slope"]]
    surf.attrs = {k: ds.attrs[k] for k in ("width", "q1", "q2", "diameter",
                                            "feed_zone_width")}
    nc = write_fields(surf, tmp_path / "video.nc")
    assert main(["fit", str(nc), "--json"]) == 0
    fit = json.loads(capsys.readouterr().out)
    assert fit["A"]["value"] is None and "surface only" in fit["A"]["method"]
    assert fit["C"]["value"] > 0 and fit["a_w"]["value"] > fit["a_1"]["value"]
    assert main(["figures", str(nc), "-o", str(tmp_path / "f")]) == 0
    assert sorted(p.name for p in (tmp_path / "f").iterdir()) == ["wedge.pdf", "wedge.png"]


def test_fit_without_feed_rates_is_a_one_line_error(run_dir, tmp_path, capsys):
    from heapflow.analysis.pipeline import analyze_run
    from heapflow.io.netcdf import write_fields

    ds = analyze_run(run_dir)
    ds.attrs = {k: v for k, v in ds.attrs.items() if not k.startswith(("q1", "q2"))}
    nc = write_fields(ds, tmp_path / "norates.nc")
    assert main(["fit", str(nc)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("heapflow: error:") and "q1, q2" in err and "\n" == err[-1]
    assert err.count("\n") == 1

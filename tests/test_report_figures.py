"""Figures: both panels sets, PNG and PDF, labelled axes with units, legends."""

import numpy as np
import pytest

from heapflow.analysis.fits import fit_all
from heapflow.analysis.pipeline import analyze_run
from heapflow.analysis.synthetic import SyntheticHeap, write_synthetic_run
from heapflow.report.figures import (
    figure_transition,
    figure_wedge,
    make_figures,
    profile_times,
)

HEAP = SyntheticHeap(W=0.3, C=0.117 * (0.3 / 0.69) ** 2, h_wall=0.03)


@pytest.fixture(scope="module")
def fields(tmp_path_factory):
    d = write_synthetic_run(tmp_path_factory.mktemp("fig") / "run", HEAP,
                            np.arange(-0.5, 8.0, 0.1), feed_zone_width=0.02)
    return analyze_run(d)


def _check_axes(fig):
    for ax in fig.axes:
        assert "(" in ax.get_xlabel() and ")" in ax.get_xlabel(), ax.get_xlabel()
        assert ax.get_ylabel()
        assert ax.get_legend() is not None, ax.get_title()


def test_panels_are_labelled(fields):
    fit = fit_all(fields)
    fig = figure_wedge(fields, fit)
    assert len(fig.axes) == 4
    _check_axes(fig)
    fig2 = figure_transition(fields, fit, model=fields)
    _check_axes(fig2)
    # the model curves are drawn: lines without markers in panel (a)
    lines = [ln for ln in fig2.axes[0].get_lines() if ln.get_marker() in ("None", "")]
    assert len(lines) >= 3


def test_profile_times_follow_the_paper_fractions(fields):
    times = profile_times(fields, t_wall=3.8)
    assert times[0] == pytest.approx(0.0, abs=1e-9)
    assert times == sorted(times) and len(set(times)) == len(times)
    assert any(abs(t - 3.8) < 0.06 for t in times)


def test_make_figures_writes_png_and_pdf(fields, tmp_path):
    paths = make_figures(fields, tmp_path / "out")
    assert sorted(p.name for p in paths) == ["transition.pdf", "transition.png",
                                             "wedge.pdf", "wedge.png"]
    assert (tmp_path / "out" / "wedge.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "out" / "wedge.pdf").read_bytes()[:4] == b"%PDF"
    assert not list((tmp_path / "out").glob(".*"))  # no temporary files left

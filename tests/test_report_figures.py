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


# --- issue 18: the figures of the shipped real run read well ------------------------


@pytest.fixture(scope="module")
def real():
    """The shipped 30 cm DEM run (heapflow/data/heap_medium), its fit and model."""
    import matplotlib

    matplotlib.use("Agg")
    from heapflow.analysis.fits import predict_model
    from heapflow.workflows import shipped_run

    ds = analyze_run(shipped_run())
    fit = fit_all(ds)
    return ds, fit, predict_model(ds, fit)


def _bboxes_overlap(a, b) -> bool:
    return not (a.x1 <= b.x0 or b.x1 <= a.x0 or a.y1 <= b.y0 or b.y1 <= a.y0)


def test_nothing_is_drawn_before_the_change_reaches_the_heap(real):
    ds, fit, _ = real
    t0 = ds.attrs["feed_delay"]
    assert t0 > 0.1  # the stream takes ~0.15 s to fall to the heap
    assert min(profile_times(ds, fit["t_wall"]["value"])) >= t0 - 1e-9
    fig = figure_wedge(ds, fit)
    front = fig.axes[2]
    measured = [ln for ln in front.get_lines() if ln.get_label().startswith("measured")][0]
    assert np.nanmin(measured.get_xdata()) >= t0 - 1e-9
    # the fits are drawn on the front panel: sqrt(C t), the wedge tip and Eq. 2
    labels = " ".join(ln.get_label() for ln in front.get_lines())
    assert "(fit)" in labels and "wedge tip" in labels and "Eq. 2" in labels


def test_profile_y_range_comes_from_the_heap_beyond_the_feed_zone(real):
    ds, fit, model = real
    fig = figure_transition(ds, fit, model=model)
    ax = fig.axes[1]  # h~ profiles
    x0 = ds.attrs["feed_zone_width"]
    inside, outside = [], []
    for ln in ax.get_lines():
        x, y = np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float)
        if x.size == ds.sizes["x"]:
            inside.append(np.nanmax(y[x <= x0]))
            outside.append(np.nanmax(y[x > x0]))
    lo, hi = ax.get_ylim()
    assert max(outside) <= hi < max(inside)  # the feed zone leaves the frame, the heap not


def test_legends_sit_outside_the_data_and_labels_do_not_overlap(real):
    ds, fit, model = real
    for fig in (figure_wedge(ds, fit), figure_transition(ds, fit, model=model)):
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        for ax in fig.axes:
            leg = ax.get_legend()
            assert leg is not None
            box = leg.get_window_extent(renderer)
            assert not _bboxes_overlap(box, ax.get_window_extent(renderer)), ax.get_title()
    fig = figure_wedge(ds, fit)
    fig.canvas.draw()
    texts = [t for t in fig.axes[1].texts if t.get_text().startswith("x = ")]
    assert len(texts) >= 6
    boxes = [t.get_window_extent(fig.canvas.get_renderer()) for t in texts]
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            assert not _bboxes_overlap(a, b)

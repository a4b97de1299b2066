"""Static-bed skipping on the LAMMPS backend (a few hundred particles, 0.09 s simulated):
the buried bed at rest is frozen and the deep bed removed to /static by the rules of our
engine, frozen atoms stay put, a resumed run continues the same heap, and the standalone
deck (no driver) never freezes.

The heap is the small one of test_lammps_heap.py with a freeze depth of 6 mm (3 d) and a
removal depth of 11 mm, so that half of it is frozen or removed within the run. LAMMPS is
required here (CI installs it).
"""

import os
import shutil
import signal

import numpy as np
import pytest

from heapflow.backends.lammps import build_scene, drive, run_lammps
from heapflow.backends.lammps_deck import write_deck
from heapflow.heap import run_heap
from heapflow.heap.run import RunInterrupted, resolve_config
from heapflow.heap.sampling import FieldSampler
from heapflow.io.runstore import open_run
from test_lammps_heap import SMALL  # the small heap of the LAMMPS tests

SKIP = SMALL + "\n[static_bed]\nfreeze_depth = 0.006\nremove_depth = 0.011\n"


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "skip.toml"
    path.write_text(SKIP)
    return path


@pytest.fixture(scope="module")
def rundir(config, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "lammps"
    run_lammps(config, out, progress=False)
    return out


def _frozen_counts(rundir):
    """(frozen in the engine, in /static) at every snapshot."""
    with open_run(rundir) as run:
        return [(int((s.frozen.astype(bool) & ~s.static).sum()), int(s.static.sum()))
                for s in run.iter_snapshots()]


def _by_id(snap):
    order = np.argsort(snap.ids)
    return snap.ids[order], snap.position[order], snap.frozen[order].astype(bool)


def _frozen_stay_put(snaps, atol=0.0):
    """Atoms frozen (or in /static) in two consecutive snapshots did not move."""
    checked = 0
    for a, b in zip(snaps[:-1], snaps[1:], strict=True):
        ia, pa, fa = _by_id(a)
        ib, pb, fb = _by_id(b)
        assert np.array_equal(ia, ib[: ia.size])
        both = fa & fb[: ia.size]
        if both.any():
            assert np.allclose(pa[both], pb[: ia.size][both], rtol=0, atol=atol)
            checked += int(both.sum())
    return checked


def test_the_buried_bed_freezes_and_stays_put(rundir, config):
    cfg = resolve_config(config)
    with open_run(rundir) as run:
        assert run.attrs["static_bed"] == 1
        snaps = list(run.iter_snapshots())
    last = snaps[-1]
    frozen = last.frozen.astype(bool)
    assert frozen.sum() > 0.4 * last.n and 0 < last.static.sum() < frozen.sum()
    assert np.array_equal(np.sort(last.ids), np.arange(1, last.n + 1))  # live + /static
    assert np.all(last.velocity[frozen] == 0.0)
    # frozen atoms are not integrated: the same position in the next snapshot (to the
    # last bit on one rank)
    assert _frozen_stay_put(snaps) > 0
    # and every frozen atom is buried: deeper than freeze_depth / 2 below the surface
    s = cfg.sampling
    sampler = FieldSampler(cfg.geometry.width, cfg.box_height(cfg.schedule()),
                           cfg.geometry.gap, cfg.feeder.phi_bar, s.dx, s.dz,
                           s.surface_bin, cfg.particles.diameter, s.surface_fraction)
    live = ~last.static
    h = sampler.surface_height(last.position[live], last.radius[live])
    xs = sampler.sgrid.x
    h_at = np.interp(last.position[frozen, 0], xs[np.isfinite(h)], h[np.isfinite(h)])
    depth = h_at - last.position[frozen, 2]
    assert depth.min() > 0.5 * cfg.static_bed.freeze_depth
    assert "frozen" in (rundir / "log.txt").read_text()


def test_lammps_freezes_as_much_as_our_engine(rundir, config, tmp_path):
    ours = run_heap(config, tmp_path / "ours", progress=False, threads=1)
    a, b = _frozen_counts(rundir), _frozen_counts(ours)
    assert len(a) == len(b)
    # the same rules on the same built heap: the counts of frozen and of removed particles
    # agree within 20 % at every snapshot (the flowing layers differ chaotically)
    for (fa, ra), (fb, rb) in zip(a, b, strict=True):
        assert fa == pytest.approx(fb, rel=0.2) and ra == pytest.approx(rb, rel=0.2)
    assert a[-1][0] > 0 and a[-1][1] > 0
    with open_run(rundir) as la, open_run(ours) as ob:
        assert la.attrs["n_removed"] == a[-1][1]
        # the removed bed still counts in the packing fraction
        pa, pb = la.read_fields().packing_fraction, ob.read_fields().packing_fraction
        assert np.nanmean(pa[-1]) == pytest.approx(np.nanmean(pb[-1]), rel=0.03)


def test_skipping_run_resumes_to_the_same_heap(config, rundir, tmp_path):
    out = tmp_path / "resumed"
    shutil.copytree(rundir, out)
    for name in ("run.h5", "checkpoint", "lammps", "log.txt"):
        p = out / name
        shutil.rmtree(p) if p.is_dir() else p.unlink()
    stop = build_scene(resolve_config(config)).s_zero + 200

    def interrupt(step, total, natoms, sps, t):
        if step == stop:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(RunInterrupted):
        drive(out, resume=False, n_classes=5, progress=interrupt)
    run_lammps(config, out, resume=True, progress=False)
    with open_run(out) as a, open_run(rundir) as b:
        sa, sb = a.snapshot(-1), b.snapshot(-1)
        assert sa.n == sb.n and a.attrs["n_removed"] == b.attrs["n_removed"] > 0
        ia, pa, fa = _by_id(sa)
        ib, pb, fb = _by_id(sb)
        assert np.array_equal(ia, ib) and np.array_equal(fa, fb)
        assert np.allclose(pa, pb, rtol=0, atol=1e-9)


def test_two_ranks_freeze_the_same_bed(config, rundir, tmp_path):
    out = run_lammps(config, tmp_path / "np2", np=2, progress=False)
    a, b = _frozen_counts(out), _frozen_counts(rundir)
    for (fa, ra), (fb, rb) in zip(a, b, strict=True):
        assert fa == pytest.approx(fb, rel=0.1) and ra == pytest.approx(rb, rel=0.1)
    with open_run(out) as run:
        snaps = list(run.iter_snapshots())
    # a migrating atom may come back one rounding step off
    assert _frozen_stay_put(snaps, atol=1e-15) > 0


def test_standalone_deck_has_no_skipping(config, tmp_path):
    out = write_deck(config, tmp_path / "deck")
    text = "".join(p.read_text() for p in sorted(out.glob("in.*")))
    assert "frozen" not in text
    assert "fix integrate all nve/sphere" in text

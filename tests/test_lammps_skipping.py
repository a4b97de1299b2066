"""Static-bed skipping on the LAMMPS backend (a few hundred particles, 0.09 s simulated):
the buried bed at rest is frozen by the rules of our engine, frozen atoms stay put, a
resumed run continues the same heap, and the standalone deck (no driver) never freezes.

The heap is the small one of test_lammps_heap.py with a freeze depth of 6 mm (3 d), so
that a third of it freezes within the run. LAMMPS is required here (CI installs it).
"""

import os
import shutil
import signal

import numpy as np
import pytest

from heapflow.backends.lammps import _drive, build_scene, run_lammps, write_deck
from heapflow.heap import run_heap
from heapflow.heap.run import RunInterrupted, resolve_config
from heapflow.heap.sampling import FieldSampler
from heapflow.io.runstore import open_run
from test_lammps_heap import SMALL  # the small heap of the LAMMPS tests

SKIP = SMALL + "\n[static_bed]\nfreeze_depth = 0.006\n"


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
    with open_run(rundir) as run:
        return [int(s.frozen.sum()) for s in run.iter_snapshots()]


def test_the_buried_bed_freezes_and_stays_put(rundir, config):
    cfg = resolve_config(config)
    with open_run(rundir) as run:
        assert run.attrs["static_bed"] == 1
        snaps = list(run.iter_snapshots())
    last = snaps[-1]
    frozen = last.frozen.astype(bool)
    assert frozen.sum() > 0.2 * last.n
    assert np.all(last.velocity[frozen] == 0.0)
    # frozen atoms are not integrated: the same position in the next snapshot (to the
    # last bit on one rank)
    for a, b in zip(snaps[:-1], snaps[1:], strict=True):
        fz = a.frozen.astype(bool) & b.frozen[: a.n].astype(bool)
        if fz.any():
            assert np.array_equal(a.position[fz], b.position[: a.n][fz])
    # and every frozen atom is buried: deeper than freeze_depth / 2 below the surface
    s = cfg.sampling
    sampler = FieldSampler(cfg.geometry.width, cfg.box_height(cfg.schedule()),
                           cfg.geometry.gap, cfg.feeder.phi_bar, s.dx, s.dz,
                           s.surface_bin, cfg.particles.diameter, s.surface_fraction)
    h = sampler.surface_height(last.position, last.radius)
    xs = sampler.sgrid.x
    h_at = np.interp(last.position[frozen, 0], xs[np.isfinite(h)], h[np.isfinite(h)])
    depth = h_at - last.position[frozen, 2]
    assert depth.min() > 0.5 * cfg.static_bed.freeze_depth
    assert "frozen" in (rundir / "log.txt").read_text()


def test_lammps_freezes_as_much_as_our_engine(rundir, config, tmp_path):
    ours = run_heap(config, tmp_path / "ours", progress=False, threads=1)
    a, b = _frozen_counts(rundir), _frozen_counts(ours)
    assert len(a) == len(b)
    # the same rules on the same built heap: the counts agree within 20 % at every
    # snapshot (the flowing layers differ chaotically)
    for na, nb in zip(a, b, strict=True):
        assert na == pytest.approx(nb, rel=0.2)
    assert a[-1] > 0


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
        _drive(out, resume=False, n_classes=5, progress=interrupt)
    run_lammps(config, out, resume=True, progress=False)
    with open_run(out) as a, open_run(rundir) as b:
        sa, sb = a.snapshot(-1), b.snapshot(-1)
        assert sa.n == sb.n
        assert np.array_equal(sa.frozen, sb.frozen)
        assert np.allclose(sa.position, sb.position, rtol=0, atol=1e-9)


def test_two_ranks_freeze_the_same_bed(config, rundir, tmp_path):
    out = run_lammps(config, tmp_path / "np2", np=2, progress=False)
    a, b = _frozen_counts(out), _frozen_counts(rundir)
    for na, nb in zip(a, b, strict=True):
        assert na == pytest.approx(nb, rel=0.1)
    with open_run(out) as run:
        snaps = list(run.iter_snapshots())
    for s0, s1 in zip(snaps[:-1], snaps[1:], strict=True):
        fz = s0.frozen.astype(bool) & s1.frozen[: s0.n].astype(bool)
        if fz.any():  # a migrating atom may come back one rounding step off
            assert np.allclose(s0.position[fz], s1.position[: s0.n][fz], rtol=0,
                               atol=1e-15)


def test_standalone_deck_has_no_skipping(config, tmp_path):
    out = write_deck(config, tmp_path / "deck")
    text = "".join(p.read_text() for p in sorted(out.glob("in.*")))
    assert "frozen" not in text
    assert "fix integrate all nve/sphere" in text

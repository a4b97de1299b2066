"""The bounded-heap scene pinned bit for bit: a tiny heap with insertion, static-bed
skipping and a checkpoint/resume (a 0.01 s run extended to 0.03 s after the change) must
reach exactly the state recorded before the one-scene redesign (issue 14).

The hash covers the final snapshot (ids, positions, velocities, spins, frozen flags), the
sampled fields, the feed record and the removed static bed. Re-record it only in a commit of
its own that says why (a change of the order of floating-point sums), after the physics
validation tests and a seed-spread comparison show the same physics.
"""

import hashlib

import h5py
import numpy as np

from conftest import tiny_heap_config
from heapflow.heap import run_heap

SKIP = {"freeze_depth": 0.008, "remove_depth": 0.016, "interval": 0.005, "rest_speed": 0.01}

#: re-recorded at commit 1520740 (processor-independent arithmetic, issue 29), threads = 1;
#: the same on an AMD EPYC (AVX2) natively, with numba for a generic and a haswell target
#: and with numpy's AVX2 paths off. The first pin (65e0f779..., commit 521480d) held only on
#: AVX-512 processors: numpy's SVML pow in the masses (rad**3) and the preparation's cube
#: root gave other last bits on AVX2 ones (e77512f8...).
PINNED = "6e8c861863508eb441486d50b2948ce5ec2e806732fa714584072f1728a0854a"


def pin_config(duration: float) -> dict:
    return tiny_heap_config(static_bed=SKIP, run={"duration": duration, "threads": 1},
                            preparation={"duration": 0.04, "steady_window": 0.02})


def run_digest(rundir) -> str:
    h = hashlib.sha256()
    with h5py.File(rundir / "run.h5") as f:
        names = sorted(f["snapshots"].keys())
        last = f["snapshots"][names[-1]]
        for key in sorted(last.keys()):
            if not isinstance(last[key], h5py.Dataset):
                continue  # e.g. /contacts (contact forces), added to snapshots after 521480d
            h.update(key.encode())
            h.update(np.ascontiguousarray(last[key][()]).tobytes())
        for group in ("fields", "feed", "static"):
            if group not in f:
                continue
            for key in sorted(f[group].keys()):
                obj = f[group][key]
                if isinstance(obj, h5py.Dataset):
                    h.update(f"{group}/{key}".encode())
                    h.update(np.ascontiguousarray(obj[()]).tobytes())
    return h.hexdigest()


def test_tiny_heap_with_skipping_and_resume_is_bitwise_pinned(tmp_path):
    out = tmp_path / "run"
    run_heap(pin_config(0.01), out, progress=False)
    run_heap(pin_config(0.03), out, progress=False, resume=True)
    log = (out / "log.txt").read_text()
    assert "extending the run" in log
    with h5py.File(out / "run.h5") as f:
        assert "static" in f and f["static/ids"].shape[0] > 0  # skipping removed particles
        assert int(f.attrs["complete"]) == 1
    assert run_digest(out) == PINNED

"""The engine on a CUDA GPU: :class:`CudaSimulation` is a :class:`Simulation` whose steps
run as numba-cuda kernels (:mod:`heapflow.dem.cuda_kernels`) on arrays held on the device.

What runs where:

- **Device**: every step (kick-drift, moving walls, pair forces into the contact buffer,
  the ordered gather with the walls and gravity, the second kick) and the skin check that
  stops a block of steps for a list rebuild. Steps are launched back to back in blocks;
  the host reads one small flag array per block (no per-step synchronisation).
- **Host** (this version): the cell and Verlet list build, with its history carry and
  cell re-sort, is the CPU engine's own :meth:`Simulation.rebuild`, run on a copy of the
  state brought back from the device; so are additions, removals, freezing, checkpoints
  and the diagnostics. The lists and the state then go back to the device. A rebuild
  therefore costs one round trip of the arrays (see docs/dem.md, "GPU engine", for what
  this costs and what a device-side build would change).

Because the bookkeeping is the CPU engine's, a CUDA run and a CPU run use the same lists,
the same row order and the same summation order; they differ only by the GPU's
floating-point contraction (FMA), and under the CUDA simulator not at all. A CUDA
checkpoint is the CPU engine's checkpoint (the same arrays), so either engine continues
the other's.

``lazy=False`` (default, for scripts and tests that read ``sim.state`` after a run): the
state comes back to the host at the end of every :meth:`run` and goes to the device at the
start of the next (direct writes into the state arrays are seen). ``lazy=True`` (what
:class:`heapflow.engines.cuda.CudaEngine` uses): the state stays on the device after a
run, and comes back only when a method that reads or changes it is called.
"""

from __future__ import annotations

import numpy as np

from .simulation import Simulation

#: Arrays the step kernels change (copied back from the device): State rows and the
#: simulation's own contact arrays.
_STATE_DYNAMIC = ("_position", "_velocity", "_angular_velocity", "_acceleration",
                  "_angular_acceleration")  # fmt: skip
_STATE_STATIC = ("_radius", "_mass", "_inertia", "_frozen")
_SIM_DYNAMIC = ("_hist", "_sbuf", "_pflag", "_whist", "_wmask", "_disp2")
_SIM_STATIC = ("_pair_a", "_pair_b", "_slot_a", "_slot_b", "_seg_start", "_pos0",
               "_pair_key", "_first_start")
#: What a list build on the device rewrites besides the step arrays (brought back with
#: them after one): the re-sorted rows and the lists.
_STATE_SORTED = _STATE_STATIC + ("_ids",)
_PAIR_ARRAYS = ("_pair_a", "_pair_b", "_pair_key", "_hist", "_slot_a", "_slot_b", "_sbuf",
                "_pflag")


def _copy_rows_back(dev, host) -> None:
    """host[:m] = dev[:m] for the rows both have (a device workspace may hold spare rows)."""
    if dev.shape == host.shape:
        dev.copy_to_host(host)
    else:
        rows = min(host.shape[0], dev.shape[0])
        host[:rows] = dev.copy_to_host()[:rows]


def cuda_available() -> tuple[bool, str]:
    """(True, "") when numba-cuda can run kernels here (a GPU, or the simulator under
    NUMBA_ENABLE_CUDASIM=1), else (False, the reason in one line)."""
    try:
        from numba import cuda
    except ImportError as exc:  # numba-cuda (or its CUDA bindings) not installed
        return False, f"numba-cuda is not installed ({exc}); pip install \"heapflow[cuda]\""
    try:
        if not cuda.is_available():
            return False, ("no CUDA GPU or driver found (set NUMBA_ENABLE_CUDASIM=1 to run the "
                           "GPU kernels in numba's CUDA simulator on the CPU)")  # fmt: skip
    except Exception as exc:  # noqa: BLE001 - the driver can fail in many ways
        return False, f"CUDA unavailable: {exc}"
    return True, ""


class CudaSimulation(Simulation):
    """A :class:`Simulation` stepped on a CUDA device (same constructor, same methods, same
    checkpoint arrays). ``block``: the most steps launched before the host looks at the
    rebuild flags (blocks are sized to the measured steps between rebuilds, at most
    this)."""

    def __init__(self, *args, lazy: bool = False, block: int = 64, device_lists: bool = True,
                 **kwargs):
        ok, why = cuda_available()
        if not ok:
            from ..errors import ConfigError

            raise ConfigError(f"engine cuda: {why}")
        from . import cuda_kernels as CK
        from . import cuda_lists as CL

        self._ck = CK
        self._cl = CL
        #: Rebuild the lists on the device when the skin is used up (False: on the host).
        self.device_lists = bool(device_lists)
        self._dev_lists = False  # the device holds lists (and row order) the host lacks
        #: List builds made on the device (the others, after host edits, on the host).
        self.device_builds = 0
        self._order_stale = False  # the device re-sorted rows the host has not seen
        self._old_row_valid = False  # the device's old-row map holds edits since a build
        self._build_every = float(block)  # smoothed steps between skin-triggered rebuilds
        self._since_build = 0
        self._dev: dict = {}
        self._where = "host"  # "host": host newer; "device": device newer; "both": equal
        self.lazy = bool(lazy)
        self.block = max(1, int(block))
        self._wall_dev = None
        super().__init__(*args, **kwargs)

    # ------------------------------------------------------------------------------------
    # host <-> device
    def _to_device(self, name, host):
        """Copy ``host`` into the device array ``name`` (re-allocated when its shape or
        dtype changed)."""
        from numba import cuda

        dev = self._dev.get(name)
        if dev is None or dev.shape != host.shape or dev.dtype != host.dtype:
            self._dev[name] = cuda.to_device(np.ascontiguousarray(host))
        else:
            dev.copy_to_device(np.ascontiguousarray(host))

    def push(self) -> None:
        """Send the host state, lists and contact arrays to the device."""
        st = self.state
        for key in _STATE_DYNAMIC + _STATE_SORTED:
            self._to_device(key, getattr(st, key))
        for key in _SIM_DYNAMIC + _SIM_STATIC:
            self._to_device(key, getattr(self, key))
        nw, wp, wn, wv, wlo, whi, wmu = self._wall_arrays()
        moving = np.array([np.any(w.velocity != 0) for w in self.walls] or [False],
                          dtype=np.uint8)  # fmt: skip
        for key, arr in (("wpoint", wp), ("wnormal", wn), ("wvel", wv), ("wlo", wlo),
                         ("whi", whi), ("wmu", wmu), ("moving", moving)):  # fmt: skip
            self._to_device(key, arr)
        self._wall_dev = (int(nw), bool(moving.any()))
        self._where = "both"
        self._dev_lists = False
        self._order_stale = False
        self._old_row_valid = False

    def pull(self) -> None:
        """Bring the device's state and contact arrays back to the host (if newer)."""
        if self._where != "device":
            return
        st = self.state
        if self._dev_lists:
            self._pull_lists()
        for key in _STATE_DYNAMIC:
            self._dev[key].copy_to_host(getattr(st, key))
        for key in _SIM_DYNAMIC:
            _copy_rows_back(self._dev[key], getattr(self, key))
        if self._wall_dev is not None and self._wall_dev[1]:
            wp = self._dev["wpoint"].copy_to_host()
            for i, w in enumerate(self.walls):
                if np.any(w.velocity != 0):
                    w.point = wp[i].copy()
        self._where = "both"

    #: Engine field names -> the state's arrays.
    _FIELD_ARRAYS = {"ids": "_ids", "position": "_position", "velocity": "_velocity",
                     "angular_velocity": "_angular_velocity", "radius": "_radius",
                     "frozen": "_frozen"}  # fmt: skip

    def gather_region(self, names, lo, hi) -> dict:
        """The arrays ``names`` (engine field names) of the particles whose centre lies in
        the box [lo, hi] (m), in increasing id order: selected and compacted on the device,
        so only those rows are copied to the host."""
        from numba import cuda

        if self._where != "device":
            self.pull()
            st = self.state
            rows = np.flatnonzero(np.all((st.position >= lo) & (st.position <= hi), axis=1))
            order = rows[np.argsort(st.ids[rows], kind="stable")]
            return {k: getattr(st, k)[order].copy() for k in names}
        CL, launch, D = self._cl, self._ck.launch, self._dev
        n = int(self.state.n)
        mask = self._work("region_mask", (n,), np.int64)
        start = self._work("region_start", (n + 1,), np.int64)
        sums = self._work("scan_sums", (n // CL.SCAN_CHUNK + 2,), np.int64)
        lo_t = tuple(float(v) for v in lo)
        hi_t = tuple(float(v) for v in hi)
        CL.in_box[launch(n)](n, D["_position"], lo_t, hi_t, mask)
        CL.exclusive_scan(n, mask, start, sums, launch)
        m = int(start[n : n + 1].copy_to_host()[0])
        rows = self._work("region_rows", (max(m, 1),), np.int64)
        CL.compact[launch(n)](n, mask, start, rows)
        out = {}
        for name in set(names) | {"ids"}:
            src = D[self._FIELD_ARRAYS[name]]
            dst = cuda.device_array((max(m, 1),) + src.shape[1:], dtype=src.dtype)
            if m:
                CL.gather_rows(m, rows, src, dst, launch)
            out[name] = dst.copy_to_host()[:m]
        order = np.argsort(out["ids"], kind="stable")
        return {k: out[k][order].copy() for k in names}

    def pull_state(self) -> None:
        """Bring back only the particle state (positions, velocities, spins, accelerations
        and, after a re-sort on the device, the row order), not the lists: enough for a
        read-only gather. The host's lists stay stale until :meth:`pull`."""
        if self._where != "device":
            return
        st = self.state
        self._pull_order()
        for key in _STATE_DYNAMIC:
            self._dev[key].copy_to_host(getattr(st, key))

    def _pull_lists(self) -> None:
        """After list builds on the device: the re-sorted rows and the lists to the host."""
        D = self._dev
        st = self.state
        n = int(st.n)
        for key in _STATE_SORTED:
            D[key].copy_to_host(getattr(st, key))
        cap = int(D["_pair_a"].shape[0])
        if self._pair_cap != cap:
            self._alloc_pairs(cap)
        for key in _PAIR_ARRAYS + ("_pos0",):
            _copy_rows_back(D[key], getattr(self, key))
        self._seg_start = D["_seg_start"].copy_to_host()[: n + 1].copy()
        self._first_start = D["_first_start"].copy_to_host()[: n + 1].copy()
        self._dev_lists = False
        self._order_stale = False

    def _host_changed(self) -> None:
        self._where = "host"

    # ------------------------------------------------------------------------------------
    # methods that read or change the host state: bring it back first
    def _device_mode(self) -> bool:
        """Edits (add, remove, freeze) and the list build after them run on the device."""
        return (self.device_lists and self._where in ("device", "both") and self.state.n > 0
                and self._pending_history is None)

    def _pull_order(self) -> None:
        """The host's ids, radii, masses and frozen flags in the device's row order (after
        a re-sort on the device), so that rows can be found by id on the host."""
        if self._order_stale:
            for key in _STATE_SORTED:
                self._dev[key].copy_to_host(getattr(self.state, key))
            self._order_stale = False

    def _old_rows(self):
        """The device map from the current rows to the rows of the last list build (-1:
        added since), started as the identity when the first edit after a build needs it."""
        if not self._old_row_valid:
            n = int(self.state.n)
            old = self._work("old_row", (self.state.capacity,), np.int64)
            self._cl.iota[self._ck.launch(n)](n, old)
            self._old_row_valid = True
        return self._dev["old_row"]

    def _capacity_arrays(self):
        """(name, host array) of every (capacity, ...) array the device mirrors."""
        st = self.state
        return ([(k, getattr(st, k)) for k in _STATE_DYNAMIC + _STATE_SORTED]
                + [(k, getattr(self, k)) for k in ("_whist", "_wmask", "_pos0", "_disp2")])

    def _gather_all(self, m, rows) -> None:
        """Every capacity array on the device (and the old-row map) replaced by its rows
        ``rows[:m]`` (a device int64 array): new row i = old row rows[i]."""
        CL, D = self._cl, self._dev
        for key, _ in self._capacity_arrays() + [("old_row", None)]:
            src = D[key]
            dst = self._work(key + "~", src.shape, src.dtype)
            CL.gather_rows(m, rows, src, dst, self._ck.launch)
            D[key], D[key + "~"] = dst, src

    def add_particles(self, *args, **kwargs):
        if not self._device_mode():
            self.pull()
            out = super().add_particles(*args, **kwargs)
            self._host_changed()
            return out
        # on the device: the host appends (ids, masses, the new rows), the device gets
        # the new rows; its other rows stay where they are
        from numba import cuda

        CL, D = self._cl, self._dev
        self._pull_order()
        self._old_rows()
        n0 = int(self.state.n)
        out = super().add_particles(*args, **kwargs)
        n1 = int(self.state.n)
        ident = None
        for key, host in self._capacity_arrays() + [("old_row", None)]:
            if key == "old_row":
                host = np.empty(self.state.capacity, dtype=np.int64)
            dev = D[key]
            if dev.shape[0] != host.shape[0]:  # the host grew its capacity: grow too
                if ident is None:
                    ident = self._work("identity", (n0,), np.int64)
                    CL.iota[self._ck.launch(n0)](n0, ident)
                grown = cuda.device_array(host.shape, dtype=dev.dtype)
                CL.gather_rows(n0, ident, dev, grown, self._ck.launch)
                D[key] = dev = grown
            if key == "old_row":
                dev[n0:n1].copy_to_device(np.full(n1 - n0, -1, dtype=np.int64))
            else:
                dev[n0:n1].copy_to_device(np.ascontiguousarray(host[n0:n1]))
        self._where = "device"
        return out

    def remove_particles(self, mask_or_ids) -> int:
        if not self._device_mode():
            self.pull()
            out = super().remove_particles(mask_or_ids)
            self._host_changed()
            return out
        from numba import cuda

        self._pull_order()
        rows = self._rows(mask_or_ids)
        if rows.size == 0:
            return 0
        drop = np.zeros(self.state.n, dtype=np.bool_)
        drop[rows] = True
        keep = np.flatnonzero(~drop)
        self._old_rows()
        if keep.size:
            self._gather_all(int(keep.size), cuda.to_device(keep.astype(np.int64)))
        out = super().remove_particles(drop)  # the host's rows, compacted the same way
        self._where = "device"
        return out

    def freeze(self, mask_or_ids, frozen: bool = True) -> None:
        if not self._device_mode():
            self.pull()
            super().freeze(mask_or_ids, frozen)
            self._host_changed()
            return
        from numba import cuda

        self._pull_order()
        rows = self._rows(mask_or_ids)
        mask = np.zeros(self.state.n, dtype=np.bool_)
        mask[rows] = True
        super().freeze(mask, frozen)
        n = int(self.state.n)
        self._dev["_frozen"][:n].copy_to_device(self.state._frozen[:n].copy())
        if frozen and rows.size:
            m = int(rows.size)
            P, _, _, _ = self._groups()
            self._cl.zero_dynamics[self._ck.launch(m)](m, cuda.to_device(rows.astype(np.int64)),
                                                        P)  # fmt: skip
        self._where = "device"

    def rebuild(self) -> None:
        self.pull()
        super().rebuild()
        self._host_changed()

    def overlaps(self, position, radius):
        self.pull()
        return super().overlaps(position, radius)

    def contacts(self):
        self.pull()
        return super().contacts()

    def contact_forces(self):
        self.pull()
        return super().contact_forces()

    def energy(self) -> dict:
        self.pull()
        return super().energy()

    def checkpoint_arrays(self):
        self.pull()
        return super().checkpoint_arrays()

    def memory_bytes(self) -> int:
        """Bytes held on the host (the CPU engine's arrays) plus on the device."""
        return int(super().memory_bytes()) + self.device_bytes()

    def device_bytes(self) -> int:
        """Bytes of the arrays held on the device."""
        return int(sum(int(a.nbytes) for a in self._dev.values()))

    # ------------------------------------------------------------------------------------
    # time stepping
    def _groups(self):
        """The device arrays as the kernels' argument groups (P, L, W, C)."""
        D = self._dev
        cp = self._contact_params()
        P = tuple(D[k] for k in _STATE_DYNAMIC + _STATE_STATIC)  # pos .. frozen
        L = tuple(D[k] for k in ("_pair_a", "_pair_b", "_slot_a", "_slot_b", "_hist",
                                  "_sbuf", "_pflag", "_seg_start", "_pos0", "_disp2"))
        W = tuple(D[k] for k in ("_whist", "_wmask", "wpoint", "wnormal", "wvel", "wlo",
                                  "whi", "wmu", "moving"))
        C = (float(cp.kfac), float(cp.gfac), float(cp.kfac_w), float(cp.gfac_w),
             float(cp.kt_ratio), float(cp.gt_ratio), float(cp.mu))
        return P, L, W, C

    def _launch_block(self, steps: int, resume: bool, flags) -> None:
        """Launch ``steps`` whole steps (the first without its drift if ``resume``)."""
        CK = self._ck
        n = int(self.state.n)
        npairs = int(self.npairs)
        dt = float(self.dt)
        half = 0.5 * self._skin()
        half2 = float(half * half)
        g = tuple(float(v) for v in self.gravity)
        nw, moving = self._wall_dev
        P, L, W, C = self._groups()
        bp = CK.launch(n)
        bk = CK.launch(npairs)
        drift = CK.kick_drift[bp]
        walls = CK.move_walls[1, 1]
        pairs = CK.pair_forces[bk]
        gather_drift = CK.gather_kick_drift[bp]
        if not resume:
            drift(0, n, dt, half2, P, L, flags)
        for j in range(steps):
            if moving:
                walls(j, nw, dt, W, flags)
            if npairs:
                pairs(j, npairs, dt, P, L, C, flags)
            if j + 1 < steps:  # this step's gather and the next step's drift, fused
                gather_drift(j, n, nw, dt, g, half2, P, L, W, C, flags)
            else:
                CK.gather_kick[bp](j, n, nw, dt, g, P, L, W, C, flags)

    def _host_rebuild(self) -> None:
        """Rebuild the lists on the host (state brought back first) and send them over."""
        self.pull()
        with self._threads_for(self.state.n):
            Simulation._rebuild(self)
        self.push()

    def _work(self, name, shape, dtype):
        """A device workspace array ``name`` of at least ``shape[0]`` rows."""
        from numba import cuda

        dev = self._dev.get(name)
        if dev is None or dev.shape[0] < shape[0] or dev.shape[1:] != tuple(shape[1:]) \
                or dev.dtype != np.dtype(dtype):
            rows = max(int(shape[0]), 1)
            dev = cuda.device_array((rows,) + tuple(shape[1:]), dtype=dtype)
            self._dev[name] = dev
        return dev

    def _device_bins(self, grid) -> None:
        """Bin the live particles into the grid's cells on the device (stable order)."""
        CL, launch, D = self._cl, self._ck.launch, self._dev
        n = int(self.state.n)
        lo, dims, inv = grid
        ncell = int(np.prod(dims))
        count = self._work("cell_count", (ncell,), np.int64)
        start = self._work("cell_start", (ncell + 1,), np.int64)
        cursor = self._work("cell_cursor", (ncell,), np.int64)
        items = self._work("cell_items", (n,), np.int64)
        cell_of = self._work("cell_of", (n,), np.int64)
        sums = self._work("scan_sums", (max(ncell, n) // CL.SCAN_CHUNK + 2,), np.int64)
        CL.fill_value[launch(ncell)](ncell, count, 0)
        CL.fill_value[launch(ncell)](ncell, cursor, 0)
        lo_t = tuple(float(v) for v in lo)
        dims_t = tuple(int(v) for v in dims)
        CL.bin_cells[launch(n)](n, D["_position"], lo_t, float(inv), dims_t, cell_of, count)
        CL.exclusive_scan(ncell, count, start, sums, launch)
        CL.fill_cells[launch(n)](n, cell_of, start, cursor, items)
        CL.sort_cells[launch(ncell)](ncell, start, items)

    def _device_resort(self):
        """Re-sort the rows by cell on the device (the CPU engine's stable order); returns
        perm (new row i = old row perm[i])."""
        CL, launch, D = self._cl, self._ck.launch, self._dev
        n = int(self.state.n)
        perm = self._work("perm", (n,), np.int64)
        ident = self._work("identity", (n,), np.int64)
        CL.iota[launch(n)](n, ident)
        CL.gather_rows_1d[launch(n)](n, ident, D["cell_items"], perm)  # a copy
        for key in _STATE_DYNAMIC + _STATE_SORTED + ("_whist", "_wmask"):
            src = D[key]
            dst = self._work(key + "~", src.shape, src.dtype)
            CL.gather_rows(n, perm, src, dst, launch)
            D[key], D[key + "~"] = dst, src
        return perm

    def _device_rebuild(self) -> None:
        """Rebuild the cell and Verlet lists on the device (the lists Simulation.rebuild
        makes, with the history carried by pair key), without a host copy of the state."""
        from numba import cuda

        CL, launch, D = self._cl, self._ck.launch, self._dev
        st = self.state
        n = int(st.n)
        skin = self._skin()
        cell = 2.0 * float(st._radius[:n].max()) + skin
        lohi = cuda.to_device(np.array([np.inf] * 3 + [-np.inf] * 3))
        CL.bounds[launch(n)](n, D["_position"], lohi)
        b = lohi.copy_to_host()
        grid = self._grid_from_bounds(b[:3], b[3:], n, cell)
        self._device_bins(grid)
        edited = self._old_rows() if self._old_row_valid else None
        if self.n_builds % self.sort_every == 0:
            old_row = self._device_resort()  # new row i = row perm[i] before the sort
            self._device_bins(grid)
            self._order_stale = True
            if edited is not None:  # ... = row old_row[perm[i]] of the last build
                composed = self._work("old_row_composed", (n,), np.int64)
                CL.gather_rows_1d[launch(n)](n, old_row, D["old_row"], composed)
                old_row = composed
        elif edited is not None:
            old_row = edited
        else:
            old_row = self._work("identity", (n,), np.int64)
            CL.iota[launch(n)](n, old_row)
        pos, rad, ids, frozen = D["_position"], D["_radius"], D["_ids"], D["_frozen"]
        G = (D["cell_of"], D["cell_start"], D["cell_items"])
        dims = tuple(int(v) for v in grid[1])
        counts = self._work("pair_counts", (n,), np.int64)
        CL.count_pairs[launch(n)](n, pos, rad, ids, frozen, G, dims, skin, counts)
        first = self._work("_first_start~", (n + 1,), np.int64)
        CL.exclusive_scan(n, counts, first, D["scan_sums"], launch)
        npairs = int(first[n : n + 1].copy_to_host()[0])
        if npairs > D["_pair_a"].shape[0]:  # overflow: re-allocate with headroom
            cap = int(1.3 * npairs) + 64
            for key in ("_pair_a", "_pair_b", "_slot_a", "_slot_b", "_pflag", "_sbuf"):
                old = D[key]
                D[key] = cuda.device_array((2 * cap if key == "_sbuf" else cap,)
                                           + old.shape[1:], dtype=old.dtype)  # fmt: skip
        cap = int(D["_pair_a"].shape[0])
        key_new = self._work("_pair_key~", (cap,), np.int64)
        hist_new = self._work("_hist~", (cap, 4), np.float64)
        CL.fill_pairs[launch(n)](n, pos, rad, ids, frozen, G, dims, skin, first,
                                 (D["_pair_a"], D["_pair_b"], key_new))  # fmt: skip
        rev_count = self._work("rev_count", (n,), np.int64)
        rev_start = self._work("rev_start", (n + 1,), np.int64)
        cursor = self._work("rev_cursor", (n,), np.int64)
        rev_pairs = self._work("rev_pairs", (cap,), np.int64)
        seg = self._work("_seg_start", (n + 1,), np.int64)
        CL.fill_value[launch(n)](n, rev_count, 0)
        CL.fill_value[launch(n)](n, cursor, 0)
        CL.count_reverse[launch(npairs)](npairs, D["_pair_b"], rev_count)
        CL.exclusive_scan(n, rev_count, rev_start, D["scan_sums"], launch)
        CL.fill_reverse[launch(npairs)](npairs, D["_pair_b"], rev_start, cursor, rev_pairs)
        CL.contact_slots[launch(n)](n, D["_pair_a"], ids, rev_start, rev_pairs, first,
                                    (seg, D["_slot_a"], D["_slot_b"]))  # fmt: skip
        CL.carry_history[launch(npairs)](npairs, D["_pair_a"], key_new, hist_new, old_row,
                                         D["_first_start"], D["_pair_key"], D["_hist"])
        for key, new in (("_pair_key", key_new), ("_hist", hist_new), ("_first_start", first)):
            D[key], D[key + "~"] = new, D[key]
        CL.zero_rows[launch(2 * npairs)](2 * npairs, D["_sbuf"])
        CL.fill_value[launch(npairs)](npairs, D["_pflag"], 0)
        CL.copy_rows[launch(n)](n, pos, D["_pos0"])
        self.npairs = npairs
        self.n_builds += 1
        self.device_builds += 1
        self._old_row_valid = False
        self._dirty = False
        self._dev_lists = True
        self._where = "device"

    def _block_length(self) -> int:
        """Steps to launch before the host reads the flags: about 1.25x the smoothed steps
        between list rebuilds (launches after a flag return at once but still cost a
        launch each), between 8 and :attr:`block`."""
        return int(min(self.block, max(8, 1.25 * self._build_every + 1)))

    def _advance(self, n_steps: int) -> int:
        from numba import cuda

        if not self.lazy and self._where == "both":
            self._where = "host"  # the caller may have written into the state arrays
        done = 0
        resume = False
        flags = cuda.device_array(max(self.block, 1), dtype=np.int32)
        while done < n_steps and not self._stop:
            if self._dirty:
                if self._device_mode():
                    self._device_rebuild()
                else:
                    self._host_rebuild()
            elif self._where == "host":
                self.push()
            block = min(n_steps - done, self._block_length())
            for op in self.operations:
                nxt = op.trigger.next(self.step)
                if nxt is not None:
                    block = min(block, max(nxt - self.step, 1))
            if self.state.n == 0:
                k, need = block, False
            else:
                flags[:block].copy_to_device(np.zeros(block, dtype=np.int32))
                self._launch_block(block, resume, flags)
                fl = flags[:block].copy_to_host()
                hit = np.flatnonzero(fl)
                k = int(hit[0]) if hit.size else block
                need = bool(hit.size)
                self._where = "device"
            resume = need
            self._since_build += k
            if need:
                # steps between rebuilds, smoothed: the next blocks are sized to it
                self._build_every = 0.7 * self._build_every + 0.3 * self._since_build
                self._since_build = 0
                if self.device_lists:
                    self._device_rebuild()
                else:
                    self._host_rebuild()
            done += k
            self.step += k
            self.time = self._t0 + (self.step - self._s0) * self.dt
            if k and self.operations:
                due = [op for op in self.operations if op.trigger(self.step)]
                if due:
                    self.pull()
                    for op in due:
                        op.act(self)
                    self._host_changed()
        if not self.lazy:
            self.pull()
        return done

    def __repr__(self) -> str:
        return "Cuda" + super().__repr__()


__all__ = ["CudaSimulation", "cuda_available"]

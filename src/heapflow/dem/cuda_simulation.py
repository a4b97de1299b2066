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
_SIM_STATIC = ("_pair_a", "_pair_b", "_slot_a", "_slot_b", "_seg_start", "_pos0")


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
    rebuild flags (adapted to the measured steps between rebuilds)."""

    def __init__(self, *args, lazy: bool = False, block: int = 64, **kwargs):
        ok, why = cuda_available()
        if not ok:
            from ..errors import ConfigError

            raise ConfigError(f"engine cuda: {why}")
        from . import cuda_kernels as CK

        self._ck = CK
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
        for key in _STATE_DYNAMIC + _STATE_STATIC:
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

    def pull(self) -> None:
        """Bring the device's state and contact arrays back to the host (if newer)."""
        if self._where != "device":
            return
        st = self.state
        for key in _STATE_DYNAMIC:
            self._dev[key].copy_to_host(getattr(st, key))
        for key in _SIM_DYNAMIC:
            self._dev[key].copy_to_host(getattr(self, key))
        if self._wall_dev is not None and self._wall_dev[1]:
            wp = self._dev["wpoint"].copy_to_host()
            for i, w in enumerate(self.walls):
                if np.any(w.velocity != 0):
                    w.point = wp[i].copy()
        self._where = "both"

    def _host_changed(self) -> None:
        self._where = "host"

    # ------------------------------------------------------------------------------------
    # methods that read or change the host state: bring it back first
    def add_particles(self, *args, **kwargs):
        self.pull()
        out = super().add_particles(*args, **kwargs)
        self._host_changed()
        return out

    def remove_particles(self, mask_or_ids) -> int:
        self.pull()
        out = super().remove_particles(mask_or_ids)
        self._host_changed()
        return out

    def freeze(self, mask_or_ids, frozen: bool = True) -> None:
        self.pull()
        super().freeze(mask_or_ids, frozen)
        self._host_changed()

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
    def _launch_block(self, steps: int, resume: bool, flags) -> None:
        """Launch ``steps`` whole steps (the first without its drift if ``resume``)."""
        CK = self._ck
        D = self._dev
        st = self.state
        n = int(st.n)
        npairs = int(self.npairs)
        dt = float(self.dt)
        half = 0.5 * self._skin()
        half2 = float(half * half)
        gx, gy, gz = (float(v) for v in self.gravity)
        cp = self._contact_params()
        nw, moving = self._wall_dev
        bp = CK.launch(n)
        bk = CK.launch(npairs)
        pos, vel, om, acc, alp = (D[k] for k in _STATE_DYNAMIC)
        rad, mass, inertia, frozen = (D[k] for k in _STATE_STATIC)
        for j in range(steps):
            if not (j == 0 and resume):
                CK.kick_drift[bp](j, n, dt, half2, pos, vel, om, acc, alp, frozen,
                                     D["_pos0"], D["_disp2"], flags)  # fmt: skip
            if moving:
                CK.move_walls[1, 1](j, nw, dt, D["wpoint"], D["wvel"], D["moving"], flags)
            if npairs:
                CK.pair_forces[bk](
                    j, npairs, dt, D["_pair_a"], D["_pair_b"], D["_slot_a"], D["_slot_b"],
                    D["_hist"], D["_sbuf"], D["_pflag"], pos, vel, om, acc, alp, rad, mass,
                    cp.kfac, cp.gfac, cp.kt_ratio, cp.gt_ratio, cp.mu, flags,
                )  # fmt: skip
            CK.gather_kick[bp](
                j, n, dt, gx, gy, gz, pos, vel, om, acc, alp, rad, mass, inertia, frozen,
                D["_sbuf"], D["_seg_start"], nw, D["_whist"], D["_wmask"], D["wpoint"],
                D["wnormal"], D["wvel"], D["wlo"], D["whi"], D["wmu"], cp.kfac_w, cp.gfac_w,
                cp.kt_ratio, cp.gt_ratio, flags,
            )  # fmt: skip

    def _host_rebuild(self) -> None:
        """Rebuild the lists on the host (state brought back first) and send them over."""
        self.pull()
        with self._threads_for(self.state.n):
            Simulation._rebuild(self)
        self.push()

    def _advance(self, n_steps: int) -> int:
        from numba import cuda

        if not self.lazy and self._where == "both":
            self._where = "host"  # the caller may have written into the state arrays
        done = 0
        resume = False
        flags = cuda.device_array(max(self.block, 1), dtype=np.int32)
        while done < n_steps and not self._stop:
            if self._dirty:
                self._host_rebuild()
            elif self._where == "host":
                self.push()
            block = min(n_steps - done, self.block)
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
            if need:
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

"""numba-cuda kernels that rebuild the cell and Verlet lists on the device: the same lists
as :func:`heapflow.dem.simulation.Simulation.rebuild` builds on the CPU, without bringing
the state back to the host.

- **Cells**: each particle's cell, cell counts by atomic increments (a count does not
  depend on the order of the increments), an exclusive prefix sum, a scatter with atomic
  cursors, then each cell's items sorted by row: the stable counting sort of the CPU
  engine, so the cell order (and the re-sort that follows it) is deterministic.
- **Prefix sums** without ``syncthreads``: chunk sums in parallel, one thread scans the
  chunk sums, the chunks are written in parallel (:func:`exclusive_scan`).
- **Verlet list**: the CPU's half list, pairs (p, q) with ids[q] > ids[p] within
  r_p + r_q + skin, not both frozen, each particle's partners sorted by id; the contact
  buffer's slots laid out in the canonical order (pairs where p is second, by the first's
  id, then pairs where p is first).
- **History**: each new pair finds its old history by a binary search of its key in the
  old list's segment of the same particle (rows mapped through the re-sort), so no global
  sort is needed and a pair's history survives any number of rebuilds and re-sorts.

Each kernel is one thread per particle, pair or cell; the atomics only count or claim
slots, never sum floating-point numbers, so the lists (and the trajectory) are the same
on every run.
"""

from __future__ import annotations

from numba import cuda

#: Items each thread of the prefix sum adds up serially.
SCAN_CHUNK = 256


# ---------------------------------------------------------------------------------------
# small helpers


@cuda.jit
def fill_value(m, arr, value):
    """arr[:m] = value (1-D)."""
    i = cuda.grid(1)
    if i < m:
        arr[i] = value


@cuda.jit
def zero_rows(m, arr):
    """arr[:m, :] = 0 (2-D)."""
    i = cuda.grid(1)
    if i < m:
        for c in range(arr.shape[1]):
            arr[i, c] = 0


@cuda.jit
def copy_rows(m, src, dst):
    """dst[:m, :] = src[:m, :] (2-D)."""
    i = cuda.grid(1)
    if i < m:
        for c in range(src.shape[1]):
            dst[i, c] = src[i, c]


@cuda.jit
def bounds(n, pos, lohi):
    """lohi[0:3] = min over the n rows of pos, lohi[3:6] = max (lohi preset to +-inf;
    min and max do not depend on the order of the atomic updates)."""
    p = cuda.grid(1)
    if p < n:
        for c in range(3):
            cuda.atomic.min(lohi, c, pos[p, c])
            cuda.atomic.max(lohi, 3 + c, pos[p, c])


# ---------------------------------------------------------------------------------------
# exclusive prefix sum (int64), out[m] = total


@cuda.jit
def _scan_chunks(m, vals, sums):
    t = cuda.grid(1)
    start = t * SCAN_CHUNK
    if start >= m:
        return
    s = vals[start] - vals[start]
    for i in range(start, min(start + SCAN_CHUNK, m)):
        s += vals[i]
    sums[t] = s


@cuda.jit
def _scan_sums(nchunks, sums):
    if cuda.grid(1) != 0:
        return
    acc = sums[0] - sums[0]
    for t in range(nchunks):
        v = sums[t]
        sums[t] = acc
        acc += v
    sums[nchunks] = acc


@cuda.jit
def _scan_write(m, vals, sums, out):
    t = cuda.grid(1)
    start = t * SCAN_CHUNK
    if start >= m:
        if t == 0:
            out[0] = 0
        return
    acc = sums[t]
    stop = min(start + SCAN_CHUNK, m)
    for i in range(start, stop):
        out[i] = acc
        acc += vals[i]
    if stop == m:
        out[m] = acc


def exclusive_scan(m: int, vals, out, sums, launch) -> None:
    """out[:m+1] = exclusive prefix sums of vals[:m] (int64 device arrays), out[m] the
    total. ``sums``: int64 workspace of at least m // SCAN_CHUNK + 2 entries; ``launch``:
    n -> (blocks, threads)."""
    nchunks = max(1, (m + SCAN_CHUNK - 1) // SCAN_CHUNK)
    _scan_chunks[launch(nchunks)](m, vals, sums)
    _scan_sums[1, 1](nchunks, sums)
    _scan_write[launch(nchunks)](m, vals, sums, out)


# ---------------------------------------------------------------------------------------
# cells


@cuda.jit
def bin_cells(n, pos, lo, inv_cell, dims, cell_of, cell_count):
    """cell_of[p] = p's cell (clamped to the grid, as heapflow.dem.kernels.bin_particles);
    cell_count[c] += 1 for each particle in c (cell_count zeroed first)."""
    p = cuda.grid(1)
    if p >= n:
        return
    nx, ny, nz = dims
    ix = int((pos[p, 0] - lo[0]) * inv_cell)
    iy = int((pos[p, 1] - lo[1]) * inv_cell)
    iz = int((pos[p, 2] - lo[2]) * inv_cell)
    ix = min(max(ix, 0), nx - 1)
    iy = min(max(iy, 0), ny - 1)
    iz = min(max(iz, 0), nz - 1)
    c = (iz * ny + iy) * nx + ix
    cell_of[p] = c
    cuda.atomic.add(cell_count, c, 1)


@cuda.jit
def fill_cells(n, cell_of, cell_start, cursor, cell_items):
    """Scatter the particles into their cells' ranges (order within a cell arbitrary until
    :func:`sort_cells`); cursor (ncell) zeroed first."""
    p = cuda.grid(1)
    if p >= n:
        return
    c = cell_of[p]
    k = cuda.atomic.add(cursor, c, 1)
    cell_items[cell_start[c] + k] = p


@cuda.jit
def sort_cells(ncell, cell_start, cell_items):
    """Sort each cell's items by row (insertion sort; cells hold a few particles)."""
    c = cuda.grid(1)
    if c >= ncell:
        return
    s0 = cell_start[c]
    for i in range(s0 + 1, cell_start[c + 1]):
        q = cell_items[i]
        j = i - 1
        while j >= s0 and cell_items[j] > q:
            cell_items[j + 1] = cell_items[j]
            j -= 1
        cell_items[j + 1] = q


@cuda.jit
def iota(m, arr):
    """arr[i] = i for i < m."""
    i = cuda.grid(1)
    if i < m:
        arr[i] = i


@cuda.jit
def gather_rows_1d(n, perm, src, dst):
    """dst[i] = src[perm[i]] for i < n."""
    i = cuda.grid(1)
    if i < n:
        dst[i] = src[perm[i]]


@cuda.jit
def gather_rows_2d(n, perm, src, dst):
    """dst[i, :] = src[perm[i], :] for i < n."""
    i = cuda.grid(1)
    if i < n:
        r = perm[i]
        for c in range(src.shape[1]):
            dst[i, c] = src[r, c]


@cuda.jit
def gather_rows_3d(n, perm, src, dst):
    """dst[i, :, :] = src[perm[i], :, :] for i < n."""
    i = cuda.grid(1)
    if i < n:
        r = perm[i]
        for a in range(src.shape[1]):
            for b in range(src.shape[2]):
                dst[i, a, b] = src[r, a, b]


def gather_rows(n, perm, src, dst, launch) -> None:
    """dst[i] = src[perm[i]] for i < n, whatever src's rank (1-3); ``launch``: n ->
    (blocks, threads)."""
    kern = {1: gather_rows_1d, 2: gather_rows_2d, 3: gather_rows_3d}[src.ndim]
    kern[launch(n)](n, perm, src, dst)


# ---------------------------------------------------------------------------------------
# Verlet list


@cuda.jit(device=True, inline="always")
def _visit(p, pos, radius, ids, frozen, G, dims, skin, out, start, write):
    """Count (and, if ``write``, store from out[start]) p's half-list partners."""
    cell_of, cell_start, cell_items = G
    nx, ny, nz = dims
    c = cell_of[p]
    ix = c % nx
    iy = (c // nx) % ny
    iz = c // (nx * ny)
    idp = ids[p]
    fp = frozen[p]
    rp = radius[p]
    cnt = 0
    for jz in range(max(iz - 1, 0), min(iz + 2, nz)):
        for jy in range(max(iy - 1, 0), min(iy + 2, ny)):
            for jx in range(max(ix - 1, 0), min(ix + 2, nx)):
                cc = (jz * ny + jy) * nx + jx
                for s in range(cell_start[cc], cell_start[cc + 1]):
                    q = cell_items[s]
                    if ids[q] <= idp:
                        continue
                    if fp and frozen[q]:
                        continue
                    dx = pos[p, 0] - pos[q, 0]
                    dy = pos[p, 1] - pos[q, 1]
                    dz = pos[p, 2] - pos[q, 2]
                    cut = rp + radius[q] + skin
                    if dx * dx + dy * dy + dz * dz < cut * cut:
                        if write:
                            out[start + cnt] = q
                        cnt += 1
    return cnt


@cuda.jit
def count_pairs(n, pos, radius, ids, frozen, G, dims, skin, counts):
    """counts[p] = p's number of half-list partners."""
    p = cuda.grid(1)
    if p < n:
        counts[p] = _visit(p, pos, radius, ids, frozen, G, dims, skin, counts, 0, False)


@cuda.jit
def fill_pairs(n, pos, radius, ids, frozen, G, dims, skin, first_start, lists):
    """p's partners into pair_b[first_start[p]:first_start[p+1]], sorted by id, with
    pair_a = p and pair_key = ids[p] 2^32 + ids[q]; lists = (pair_a, pair_b, pair_key)."""
    p = cuda.grid(1)
    if p >= n:
        return
    pair_a, pair_b, pair_key = lists
    s0 = first_start[p]
    cnt = _visit(p, pos, radius, ids, frozen, G, dims, skin, pair_b, s0, True)
    for i in range(s0 + 1, s0 + cnt):
        q = pair_b[i]
        iq = ids[q]
        j = i - 1
        while j >= s0 and ids[pair_b[j]] > iq:
            pair_b[j + 1] = pair_b[j]
            j -= 1
        pair_b[j + 1] = q
    idp = ids[p]
    for i in range(s0, s0 + cnt):
        pair_a[i] = p
        pair_key[i] = (idp << 32) | ids[pair_b[i]]


@cuda.jit
def count_reverse(npairs, pair_b, rev_count):
    """rev_count[b] = number of pairs in which b is second (rev_count zeroed first)."""
    k = cuda.grid(1)
    if k < npairs:
        cuda.atomic.add(rev_count, pair_b[k], 1)


@cuda.jit
def fill_reverse(npairs, pair_b, rev_start, cursor, rev_pairs):
    """Each pair k into its second particle's range of rev_pairs (order fixed later)."""
    k = cuda.grid(1)
    if k < npairs:
        b = pair_b[k]
        i = cuda.atomic.add(cursor, b, 1)
        rev_pairs[rev_start[b] + i] = k


@cuda.jit
def contact_slots(n, pair_a, ids, rev_start, rev_pairs, first_start, slots):
    """The contact buffer's layout (heapflow.dem.kernels.contact_slots): p's rows
    [seg_start[p], seg_start[p+1]) hold first its pairs as second, by the first's id,
    then its pairs as first (already by partner id). slots = (seg_start, slot_a,
    slot_b)."""
    p = cuda.grid(1)
    if p >= n:
        return
    seg_start, slot_a, slot_b = slots
    r0 = rev_start[p]
    r1 = rev_start[p + 1]
    for i in range(r0 + 1, r1):
        k = rev_pairs[i]
        ik = ids[pair_a[k]]
        j = i - 1
        while j >= r0 and ids[pair_a[rev_pairs[j]]] > ik:
            rev_pairs[j + 1] = rev_pairs[j]
            j -= 1
        rev_pairs[j + 1] = k
    base = r0 + first_start[p]
    seg_start[p] = base
    if p == n - 1:
        seg_start[n] = rev_start[n] + first_start[n]
    for i in range(r0, r1):
        slot_b[rev_pairs[i]] = base + (i - r0)
    nrev = r1 - r0
    f0 = first_start[p]
    for k in range(f0, first_start[p + 1]):
        slot_a[k] = base + nrev + (k - f0)


@cuda.jit
def carry_history(npairs, pair_a, pair_key, hist, old_row, old_first_start, old_key,
                  old_hist):
    """hist[k] = the old history of the pair with the same key, found in the old list's
    segment of row old_row[pair_a[k]] (keys sorted there by partner id), else 0 (also
    where old_row is -1)."""
    k = cuda.grid(1)
    if k >= npairs:
        return
    key = pair_key[k]
    r = old_row[pair_a[k]]  # -1: a particle added since the old list (no history)
    lo = old_first_start[r] if r >= 0 else 0
    hi = old_first_start[r + 1] if r >= 0 else 0
    while lo < hi:
        mid = (lo + hi) // 2
        if old_key[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    found = r >= 0 and lo < old_first_start[r + 1] and old_key[lo] == key
    for c in range(hist.shape[1]):
        hist[k, c] = old_hist[lo, c] if found else 0.0


@cuda.jit
def zero_dynamics(m, rows, P):
    """Velocity, spin and accelerations of the particles rows[:m] set to zero (freezing);
    P = (position, velocity, angular_velocity, acceleration, angular_acceleration, ...)."""
    i = cuda.grid(1)
    if i < m:
        p = rows[i]
        for c in range(3):
            P[1][p, c] = 0.0
            P[2][p, c] = 0.0
            P[3][p, c] = 0.0
            P[4][p, c] = 0.0


@cuda.jit
def in_box(n, pos, lo, hi, mask):
    """mask[p] = 1 where p's centre lies in the box [lo, hi] (bounds included), else 0."""
    p = cuda.grid(1)
    if p < n:
        inside = 1
        for c in range(3):
            if pos[p, c] < lo[c] or pos[p, c] > hi[c]:
                inside = 0
        mask[p] = inside


@cuda.jit
def compact(n, mask, start, rows):
    """rows[start[p]] = p for every p with mask[p] (start: exclusive prefix sums)."""
    p = cuda.grid(1)
    if p < n and mask[p]:
        rows[start[p]] = p

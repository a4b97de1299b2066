"""LAMMPS ``fix ave/chunk`` output files (spatial bins of ``compute chunk/atom bin/2d``).

LAMMPS writes, after three comment lines (``# Chunk-averaged data for fix ID and group
NAME``, ``# Timestep Number-of-chunks Total-count``, ``# Chunk Coord1 Coord2 Ncount
value1 ...``; the first two can be retitled with ``title1``/``title2``), one block every
``Nfreq`` steps: a line ``timestep nchunk total-count`` (older LAMMPS: without the count)
and one line per chunk ``chunk coord1 coord2 ncount value1 ...`` (an ``OrigID`` column
after the chunk id with ``compress yes``). Coord1 and Coord2 are the bin centres in the
two binned directions (``units box``: lengths), Ncount the mean number of atoms per
sample. What the values mean depends on two settings the file does not record (LAMMPS
manual, ``fix ave/chunk``; checked with the LAMMPS 2025 wheel on atoms crossing bins):

* ``norm all`` (default): an atom value (vx) is the sum over every atom of every sample of
  the block divided by the summed count (the atoms' mean); ``norm none``: the per-sample
  sum averaged over the samples (divide by Ncount for the mean); ``norm sample``: the
  mean over the samples of each sample's mean, an empty sample counting as 0 (biased
  where a bin is sometimes empty). ``density/mass`` and ``density/number`` are in every
  norm the per-sample mass (number) over the bin volume averaged over the samples; the
  bin volume of ``bin/2d`` is the two bin widths times the box length in the third
  direction.
* ``ave one`` (default): each block on its own; ``ave running``: the mean of every block
  so far; ``ave window M``: the mean of the last M blocks. :func:`read_ave_chunk` undoes
  the running and window means (block k of a running mean R: k R_k - (k - 1) R_(k-1)),
  which is exact up to the file's print precision (``%g``: 6 digits, the error grows
  like k x 1e-6).

A block cut off by the end of the file (a crashed run) is left out and reported
(:attr:`ChunkFile.damaged`); anything else malformed is one DataFileError line naming the
file and line.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DataFileError
from .dump import open_text

NORMS = ("all", "sample", "none")

#: kg per mass unit of the LAMMPS unit styles with a physical mass (metal and real count
#: grams per mole, which is no mass of a grain).
MASS_UNITS = {"si": 1.0, "cgs": 1e-3, "micro": 1e-15, "nano": 1e-21}


@dataclass
class ChunkFile:
    """The blocks of one ``fix ave/chunk`` file, every chunk on one (coord1, coord2) grid.

    ``timesteps (nb,)``; ``coord1 (n1,)``, ``coord2 (n2,)`` the sorted bin centres;
    ``ncount (nb, n1, n2)`` the mean atoms per sample; ``values[name] (nb, n1, n2)`` per
    value column, per block (running and window means undone); ``header`` the first
    comment line; ``damaged``: one sentence per block left out."""

    path: Path
    columns: list[str]
    timesteps: np.ndarray
    coord1: np.ndarray
    coord2: np.ndarray
    ncount: np.ndarray
    values: dict[str, np.ndarray]
    header: str = ""
    ave: str = "one"
    norm: str = "all"
    damaged: list[str] = field(default_factory=list)

    def mean_value(self, name: str) -> np.ndarray:
        """The atoms' mean of value ``name`` per block and bin (NaN in empty bins), by the
        file's ``norm``."""
        v = self.values[name]
        with np.errstate(invalid="ignore", divide="ignore"):
            if self.norm == "none":
                v = v / self.ncount
            return np.where(self.ncount > 0, v, np.nan)


def parse_ave(text: str) -> tuple[str, int]:
    """``--chunk-ave``: ``one``, ``running`` or ``window:M`` (also ``window M``) -> (kind,
    M); a bad value is one line."""
    t = str(text).strip().lower().replace(" ", ":")
    if t in ("one", "running"):
        return t, 0
    if t.startswith("window:"):
        try:
            m = int(t.split(":", 1)[1])
        except ValueError:
            m = 0
        if m >= 1:
            return "window", m
    raise DataFileError(f"--chunk-ave: one, running or window:M (M >= 1), got {text!r}")


def _undo_average(a: np.ndarray, kind: str, m: int) -> np.ndarray:
    """Per-block values from running (kind "running") or window-M means along axis 0."""
    if kind == "one":
        return a
    k = np.arange(1, a.shape[0] + 1, dtype=float).reshape((-1,) + (1,) * (a.ndim - 1))
    if kind == "running":
        s = a * k
    else:
        s = a * np.minimum(k, m)
    out = np.empty_like(a)
    for i in range(a.shape[0]):
        out[i] = s[i] - (s[i - 1] if i else 0.0)
        if kind == "window" and i >= m:
            out[i] += out[i - m]
    return out


def _grid_index(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sorted unique centres of one coordinate (printed to ~6 digits) and each chunk's
    index among them."""
    scale = max(float(np.max(np.abs(c))), 1e-300)
    key = np.round(c / scale, 9)
    uniq, inv = np.unique(key, return_inverse=True)
    centres = np.array([float(np.mean(c[inv == j])) for j in range(uniq.size)])
    return centres, inv


def _columns(path: Path, comments: list[str]) -> tuple[list[str], str]:
    """The column names (the comment line naming ``Ncount``) and the title line."""
    for line in reversed(comments):
        words = line.lstrip("#").split()
        if "Ncount" in words:
            return words, comments[0] if comments else ""
    raise DataFileError(f"{path}: not a LAMMPS fix ave/chunk file: no '# Chunk ... Ncount "
                        "...' header line among its first comment lines")


def read_ave_chunk(path: str | Path, ave: str = "one", norm: str = "all") -> ChunkFile:
    """Read a ``fix ave/chunk`` file of ``compute chunk/atom bin/2d`` bins.

    ``ave``: how the fix averaged over blocks (``one``, ``running``, ``window:M``; the
    file does not say); ``norm``: its ``norm`` setting (``all``, ``sample``, ``none``).
    Needs the Coord1 and Coord2 columns (bin/2d); a file of another chunk style, a
    block whose chunks differ from the first block's, or a value that is not a number is
    a DataFileError naming the file and line."""
    path = Path(path)
    kind, m = parse_ave(ave)
    if norm not in NORMS:
        raise DataFileError(f"--chunk-norm: one of {', '.join(NORMS)}, got {norm!r}")
    if not path.is_file():
        raise DataFileError(f"{path}: fix ave/chunk file not found")
    with open_text(path) as fh:
        lines = fh.read().splitlines()
    comments = []
    k = 0
    while k < len(lines) and (lines[k].startswith("#") or not lines[k].strip()):
        if lines[k].strip():
            comments.append(lines[k].strip())
        k += 1
    cols, title = _columns(path, comments)
    if "Coord1" not in cols or "Coord2" not in cols or "Coord3" in cols:
        raise DataFileError(f"{path}: the chunks are not bins of bin/2d (columns: "
                            f"{' '.join(cols)}); heapflow reads compute chunk/atom bin/2d "
                            "in x and z")
    ncol = len(cols)
    steps, blocks, damaged = [], [], []
    while k < len(lines):
        head = lines[k].split()
        if not head or head[0].startswith("#"):  # a resumed run appends its header again
            k += 1
            continue
        if len(head) not in (2, 3):
            raise DataFileError(f"{path}: line {k + 1}: expected a block header 'timestep "
                                f"nchunk [total-count]', got {lines[k].strip()[:60]!r}")
        try:
            step, nchunk = int(head[0]), int(head[1])
        except ValueError:
            raise DataFileError(f"{path}: line {k + 1}: block header: expected integers, "
                                f"got {lines[k].strip()[:60]!r}") from None
        rows = lines[k + 1:k + 1 + nchunk]
        cut = len(rows) < nchunk or (rows and len(rows[-1].split()) != ncol)
        if cut and k + 1 + nchunk >= len(lines):
            damaged.append(f"{path}: line {k + 1}: the block of timestep {step} is cut off "
                           f"by the end of the file ({len(rows)} of {nchunk} chunk lines)")
            break
        try:
            data = np.array(" ".join(rows).split(), dtype=float)
            if data.size != nchunk * ncol:
                raise ValueError
        except ValueError:
            for j, row in enumerate(rows):
                try:
                    if len(np.array(row.split(), dtype=float)) != ncol:
                        raise ValueError
                except ValueError:
                    raise DataFileError(f"{path}: line {k + 2 + j}: expected {ncol} numbers "
                                        f"({' '.join(cols)}), got {row.strip()[:60]!r}") \
                        from None
            raise
        while steps and steps[-1] >= step:  # written again after a restart: the later
            damaged.append(f"{path}: line {k + 1}: the block of timestep {steps[-1]} was "
                           "written again (a resumed run); the later copy is used")
            steps.pop()
            blocks.pop()
        steps.append(step)
        blocks.append(data.reshape(nchunk, ncol))
        k += 1 + nchunk
    if not blocks:
        raise DataFileError(f"{path}: no whole block of chunk data")
    first = blocks[0]
    for s, b in zip(steps, blocks, strict=True):
        if b.shape != first.shape or not np.array_equal(b[:, 0], first[:, 0]):
            raise DataFileError(f"{path}: the block of timestep {s} has other chunks than "
                                "the first block (use compute chunk/atom ... units box with "
                                "a fixed box)")
    j1, j2, jn = cols.index("Coord1"), cols.index("Coord2"), cols.index("Ncount")
    c1, i1 = _grid_index(first[:, j1])
    c2, i2 = _grid_index(first[:, j2])
    if c1.size * c2.size != first.shape[0] or len(set(zip(i1, i2, strict=True))) != \
            first.shape[0]:
        raise DataFileError(f"{path}: the chunks do not fill a grid of Coord1 x Coord2 "
                            f"({c1.size} x {c2.size} centres for {first.shape[0]} chunks)")
    stack = np.stack(blocks)
    grid = np.zeros((stack.shape[0], c1.size, c2.size, ncol))
    grid[:, i1, i2, :] = stack
    grid = _undo_average(grid, kind, m)
    names = [c for c in cols[jn + 1:]]
    values = {c: grid[..., jn + 1 + a] for a, c in enumerate(names)}
    return ChunkFile(path, cols, np.array(steps, dtype=np.int64), c1, c2, grid[..., jn],
                     values, title, "one" if kind == "one" else f"{kind}" +
                     (f":{m}" if kind == "window" else ""), norm, damaged)

"""LAMMPS text dump files (``dump custom``), read frame by frame.

A frame looks like::

    ITEM: TIMESTEP
    1000
    ITEM: NUMBER OF ATOMS
    3
    ITEM: BOX BOUNDS ff ff ff
    0.0 0.69
    0.0 0.012
    0.0 0.5
    ITEM: ATOMS id type x y z vx vy vz radius
    1 1 0.1 0.006 0.02 0.0 0.0 0.0 0.001
    ...

Optional ``ITEM: TIME`` (``dump_modify time yes``) and ``ITEM: UNITS`` blocks before the
timestep are understood. Coordinates may be written as ``x``, ``xu`` (unwrapped) or ``xs``,
``xsu`` (scaled by the box; converted to lengths with the frame's box bounds). A
``diameter`` column is accepted in place of ``radius``. Files ending in ``.gz`` are read
through gzip.

Tilted (triclinic) boxes are read as LAMMPS writes them (LAMMPS manual, "Triclinic
(non-orthogonal) simulation boxes" and the ``dump`` command): ``ITEM: BOX BOUNDS xy xz yz
...`` with the *bounding* box and one tilt factor per line (``xlo_bound xhi_bound xy``,
``ylo_bound yhi_bound xz``, ``zlo_bound zhi_bound yz``), and the general form ``ITEM: BOX
BOUNDS abc origin ...`` (``ax ay az xorigin`` per edge vector). The edge vectors of a
restricted box are a = (xhi - xlo, 0, 0), b = (xy, yhi - ylo, 0), c = (xz, yz, zhi - zlo)
from the origin (xlo, ylo, zlo), where xlo = xlo_bound - min(0, xy, xz, xy + xz), xhi =
xhi_bound - max(0, xy, xz, xy + xz), ylo = ylo_bound - min(0, yz), yhi = yhi_bound -
max(0, yz); scaled coordinates are fractions of the edge vectors, r = origin + xs a + ys b
+ zs c (so all three of xs ys zs are needed), and unscaled x y z are Cartesian already.

The reader streams: :func:`iter_dump` holds one frame in memory at a time. A malformed file
raises :class:`heapflow.errors.DataFileError` with one line naming the file, the line
number and what is wrong (missing columns, a truncated frame, a value that is not a
number). Values are returned in the units they were written in (``DumpFrame.units`` and
``FrameHeader.units`` carry the ``ITEM: UNITS`` style when there is one); the analysis
converts them to SI (:data:`UNIT_STYLES`). heapflow's LAMMPS backend writes ``units si``.

:func:`write_dump` writes the same format; :func:`export_dump` writes a run's snapshots
for OVITO and LAMMPS ``read_dump``: every boundary fixed (``ff ff ff``: the heap has walls
on all sides, so OVITO must not wrap x or y) and atom ids >= 1 (``read_dump`` refuses id 0;
heapflow's own engine numbers particles from 0, so its ids are written as id + 1, and a
side file ``<dump>.json`` says so).
"""

from __future__ import annotations

import dataclasses
import gzip
import io
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DataFileError
from .atomic import atomic_path

#: LAMMPS unit styles heapflow converts from: (length in m, time in s) of one unit.
#: Velocities are length / time. ``lj`` has no fixed scale and is refused.
UNIT_STYLES = {"si": (1.0, 1.0), "cgs": (1e-2, 1.0), "micro": (1e-6, 1e-6),
               "nano": (1e-9, 1e-9), "metal": (1e-10, 1e-12), "real": (1e-10, 1e-15)}


def unit_scales(style: str, source: str = "--units") -> tuple[float, float]:
    """(m per length unit, s per time unit) of a LAMMPS unit style, or a one-line
    DataFileError naming ``source`` (the option, or the dump file and line)."""
    key = str(style).strip().lower()
    if key in UNIT_STYLES:
        return UNIT_STYLES[key]
    if key == "lj":
        raise DataFileError(f"{source}: units lj have no physical scale; write the dump in "
                            "physical units (units si or cgs) to analyse it")
    raise DataFileError(f"{source}: unknown LAMMPS unit style {style!r} (known: "
                        f"{', '.join(UNIT_STYLES)})")


#: Columns needed for the fields analysis (after aliases are resolved); ``id`` and
#: ``type`` are read when present and not needed.
FIELD_COLUMNS = ("x", "y", "z", "vx", "radius")

_ALIASES = {
    "xu": "x", "yu": "y", "zu": "z",
}
_SCALED = {"xs": 0, "ys": 1, "zs": 2, "xsu": 0, "ysu": 1, "zsu": 2}
_SCALED_NAME = {0: "x", 1: "y", 2: "z"}


@dataclass
class DumpFrame:
    """One frame of a dump: the timestep, optional time, the box and the per-atom columns.

    ``columns`` maps canonical names (``id``, ``type``, ``x``, ``y``, ``z``, ``vx``, ...,
    ``radius``) to arrays of length ``n``; ``id`` and ``type`` are int64, the rest float64.
    ``box`` is ``(3, 2)``: lo and hi bounds in x, y, z.
    """

    timestep: int
    n: int
    box: np.ndarray
    columns: dict[str, np.ndarray] = field(default_factory=dict)
    time: float | None = None
    units: str | None = None  # ITEM: UNITS of the frame (or of an earlier one of its file)
    #: a tilted box: rows a, b, c (its edge vectors) and its origin; None for an
    #: orthogonal box (then ``box`` is the box, else its bounding box)
    cell: np.ndarray | None = None
    origin: np.ndarray | None = None

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __contains__(self, name: str) -> bool:
        return name in self.columns

    @property
    def position(self) -> np.ndarray:
        """Positions (n, 3), in the dump's length unit (m for ``units si``)."""
        return np.column_stack([self.columns["x"], self.columns["y"], self.columns["z"]])

    @property
    def velocity(self) -> np.ndarray:
        """Velocities (n, 3); missing ``vy``/``vz`` are zero."""
        zero = np.zeros(self.n)
        return np.column_stack(
            [self.columns.get(k, zero) for k in ("vx", "vy", "vz")]
        )


def open_text(path: Path):
    """A text handle (ASCII, undecodable bytes replaced) on ``path``; ``.gz`` is unzipped."""
    if path.suffix == ".gz":
        return io.TextIOWrapper(gzip.open(path, "rb"), encoding="ascii", errors="replace")
    return open(path, encoding="ascii", errors="replace")


class _Damage(Exception):
    """A frame that is not whole (cut by a crash, or garbled): its message, the line where
    it shows and its timestep when the header was readable."""

    def __init__(self, message: str, line: int, timestep: int | None = None):
        super().__init__(message)
        self.line = line
        self.timestep = timestep


#: The lines a frame can start with.
_FRAME_STARTS = ("ITEM: TIMESTEP", "ITEM: TIME", "ITEM: UNITS")


class _LineReader:
    """Lines of a text file with 1-based line numbers, for error messages. Lines can be
    pushed back (the start of the next frame found where atoms were expected), and a line
    on which a frame header begins after other text (a restarted run appending to a cut
    line) is split there, its rest returned next under the same line number."""

    def __init__(self, fh, path: Path):
        self.fh = fh
        self.path = path
        self.lineno = 0
        self.back: list[tuple[str, int]] = []  # (line, 1, or 0 for the rest of a line)
        self.glued = False  # the last line returned was cut where a frame header began
        self.from_rest = False  # the last line returned was the rest of a glued line
        self.dead = False  # the stream could not be read on (a cut gzip file)

    def _readline(self) -> str:
        try:
            return self.fh.readline()
        except (OSError, EOFError) as exc:  # gzip: truncated stream
            self.dead = True
            raise _Damage(f"{self.path}: unreadable after line {self.lineno} ({exc})",
                          self.lineno) from None

    def next(self) -> str | None:
        self.glued = self.from_rest = False
        if self.back:
            line, inc = self.back.pop()
        else:
            line, inc = self._readline(), 1
            if not line:
                return None
        self.lineno += inc
        if not inc:
            self.from_rest = True
            return line
        k = line.find("ITEM:", 1)
        if k > 0:
            self.back.append((line[k:], 0))
            line, self.glued = line[:k], True
        return line

    def push(self, line: str) -> None:
        inc = 0 if self.from_rest else 1
        self.back.append((line, inc))
        self.lineno -= inc

    def take(self, n: int) -> list[str]:
        """Up to ``n`` lines at once (fewer at the end of the file), as they are: the fast
        path of the atom lines; :meth:`unread` gives them back for a line-by-line look."""
        if self.back:
            out = []
            for _ in range(n):
                line = self.next()
                if line is None:
                    break
                out.append(line)
            return out
        readline = self.fh.readline
        try:
            out = [readline() for _ in range(n)]
        except (OSError, EOFError):
            return self._readline() and []  # raises the _Damage of a cut stream
        if out and not out[-1]:
            out = [line for line in out if line]
        self.lineno += len(out)
        return out

    def unread(self, lines: list[str]) -> None:
        self.back.extend((line, 1) for line in reversed(lines))
        self.lineno -= len(lines)

    def need(self, what: str) -> str:
        """The next line, which must be ``what`` (a header or its value): the end of the
        file, a cut line or the start of the next frame instead is a _Damage (the next
        frame's start is pushed back, so that it is read)."""
        line = self.next()
        if line is None:
            raise _Damage(
                f"{self.path}: truncated: file ends after line {self.lineno} (expected {what})",
                self.lineno)
        if self.glued:
            raise self.damage(f"expected {what}, got a cut line {line.strip()[:40]!r}")
        if line.startswith(_FRAME_STARTS):
            self.push(line)
            raise _Damage(f"{self.path}: line {self.lineno + 1}: expected {what}, got the "
                          "start of the next frame", self.lineno + 1)
        return line

    def error(self, msg: str) -> DataFileError:
        return DataFileError(f"{self.path}: line {self.lineno}: {msg}")

    def damage(self, msg: str, timestep: int | None = None) -> _Damage:
        return _Damage(f"{self.path}: line {self.lineno}: {msg}", self.lineno, timestep)


def _parse_int(rd: _LineReader, text: str, what: str) -> int:
    try:
        return int(text.split()[0])
    except (ValueError, IndexError):
        raise rd.damage(f"{what}: expected an integer, got {text.strip()!r}") from None


def _atom_lines(rd: _LineReader, ncol: int, n: int, timestep: int,
                count: bool = True) -> list[str]:
    """The ``n`` atom lines of a frame, each with ``ncol`` values, or a _Damage (the file
    ends, the next frame starts, or a line is cut; a next frame glued to a cut line is
    pushed back so that it is read). ``count=False`` (the header scan) counts the values
    of the last line only, which finds a file cut inside a line, not a line cut in the
    middle of a frame with nothing glued to it (reading the frame does)."""
    lines = rd.take(n)
    text = "".join(lines)
    if len(lines) == n and "ITEM:" not in text and (
            len(text.split()) == n * ncol if count else
            (not lines or len(lines[-1].split()) == ncol)):
        return lines
    rd.unread(lines)  # something is wrong: find what and where, line by line
    lines = []
    for _ in range(n):
        line = rd.next()
        if line is None:
            raise _Damage(f"{rd.path}: truncated: timestep {timestep} declares {n} atoms but "
                          f"the file ends after {len(lines)}", rd.lineno, timestep)
        if line.startswith("ITEM:"):
            rd.push(line)
            raise _Damage(f"{rd.path}: line {rd.lineno + 1}: timestep {timestep} declares "
                          f"{n} atoms but only {len(lines)} follow", rd.lineno + 1, timestep)
        if len(line.split()) != ncol or rd.glued:
            if not line.endswith("\n") and not rd.glued:  # the file ends inside this line
                raise _Damage(f"{rd.path}: truncated: timestep {timestep} declares {n} atoms "
                              f"but the file ends after {len(lines)} and a cut line at line "
                              f"{rd.lineno}", rd.lineno, timestep)
            raise rd.damage(f"expected {ncol} values, got {len(line.split())} (a cut line)",
                            timestep)
        lines.append(line)
    return lines  # pragma: no cover - the fast path takes whole frames


def _parse_atoms(rd: _LineReader, names: list[str], lines: list[str]) -> np.ndarray:
    n, ncol = len(lines), len(names)
    try:
        data = np.array(" ".join(lines).split(), dtype=np.float64)
    except ValueError:
        for k, line in enumerate(lines):
            try:
                np.array(line.split(), dtype=np.float64)
            except ValueError:
                lineno = rd.lineno - n + k + 1
                raise DataFileError(
                    f"{rd.path}: line {lineno}: not a number in {line.strip()!r}"
                ) from None
        raise
    return data.reshape(n, ncol)


@dataclass
class _Box:
    bounds: np.ndarray  # (3, 2): the box, or the bounding box of a tilted one
    cell: np.ndarray | None = None  # rows a, b, c of a tilted box
    origin: np.ndarray | None = None


def _read_box(rd: _LineReader, header: str) -> _Box:
    """The three lines after ``ITEM: BOX BOUNDS ...`` (``header``): orthogonal,
    restricted triclinic (``xy xz yz``) or general triclinic (``abc origin``)."""
    words = header.split()[3:]
    kind = ("general" if words[:2] == ["abc", "origin"] else
            "tilted" if words[:3] == ["xy", "xz", "yz"] else "orthogonal")
    need = {"orthogonal": 2, "tilted": 3, "general": 4}[kind]
    rows = np.zeros((3, need))
    for k in range(3):
        text = rd.need("box bounds")
        try:
            vals = [float(v) for v in text.split()]
            if len(vals) < need:
                raise ValueError
            rows[k] = vals[:need]
        except ValueError:
            what = {"orthogonal": "lo hi", "tilted": "lo_bound hi_bound tilt",
                    "general": "the edge vector and the origin (4 numbers)"}[kind]
            raise rd.error(f"box bounds ({kind} box): expected {what}, got "
                           f"{text.strip()!r}") from None
    if kind == "orthogonal":
        return _Box(rows[:, :2].copy())
    if kind == "tilted":
        xy, xz, yz = rows[0, 2], rows[1, 2], rows[2, 2]
        xlo = rows[0, 0] - min(0.0, xy, xz, xy + xz)
        xhi = rows[0, 1] - max(0.0, xy, xz, xy + xz)
        ylo = rows[1, 0] - min(0.0, yz)
        yhi = rows[1, 1] - max(0.0, yz)
        zlo, zhi = rows[2, 0], rows[2, 1]
        cell = np.array([[xhi - xlo, 0.0, 0.0], [xy, yhi - ylo, 0.0], [xz, yz, zhi - zlo]])
        return _Box(rows[:, :2].copy(), cell, np.array([xlo, ylo, zlo]))
    cell, origin = rows[:, :3].copy(), rows[:, 3].copy()
    corners = origin + np.array([[i, j, k] for i in (0, 1) for j in (0, 1)
                                 for k in (0, 1)], float) @ cell
    return _Box(np.column_stack([corners.min(axis=0), corners.max(axis=0)]), cell, origin)


def _canonical_columns(names: list[str], data: np.ndarray, box: _Box,
                       where: str = "") -> dict:
    cols: dict[str, np.ndarray] = {}
    scaled = [n for n in names if n in _SCALED]
    if box.cell is not None and scaled:
        axes = {_SCALED[n]: j for j, n in enumerate(names) if n in _SCALED}
        if sorted(axes) != [0, 1, 2]:
            raise DataFileError(f"{where}scaled coordinates in a tilted box need all of xs "
                                f"ys zs (found: {' '.join(names)})")
        s = np.column_stack([data[:, axes[k]] for k in range(3)])
        xyz = box.origin + s @ box.cell  # r = origin + xs a + ys b + zs c
        for k in range(3):
            cols[_SCALED_NAME[k]] = xyz[:, k].copy()
    bounds = box.bounds
    for j, name in enumerate(names):
        v = data[:, j]
        if name in _SCALED:
            if box.cell is None:
                k = _SCALED[name]
                cols[_SCALED_NAME[k]] = bounds[k, 0] + v * (bounds[k, 1] - bounds[k, 0])
        elif name in _ALIASES:
            cols.setdefault(_ALIASES[name], v.copy())
        elif name in ("id", "type", "mol"):
            cols[name] = v.astype(np.int64)
        elif name == "diameter":
            cols.setdefault("radius", 0.5 * v)
        else:
            cols[name] = v.copy()
    return cols


@dataclass(frozen=True)
class DamagedFrame:
    """A frame of a dump that is not whole and was left out: its file, the line where the
    damage shows, what is wrong, its timestep and ``ITEM: TIME`` when they were readable,
    how many whole frames of its file come before it (``after``) and whether anything
    whole follows it in its file (``last``: nothing does, as for a crashed run's last
    frame)."""

    path: Path
    line: int
    what: str
    timestep: int | None
    time: float | None
    after: int
    last: bool = False


def _resync(rd: _LineReader) -> None:
    """Skip to the start of the next frame (a line with ``ITEM: TIMESTEP``, ``ITEM: TIME``
    or ``ITEM: UNITS``, from where it starts in its line)."""
    while not rd.dead:
        line = rd.next()
        if line is None:
            return
        if line.startswith(_FRAME_STARTS):
            rd.push(line)
            return


def _walk(path: Path, required: tuple[str, ...], parse: bool,
          damaged: list[DamagedFrame] | None):
    """The whole frames of a dump as tuples (timestep, time, units, n, box, names, lines
    or None, data or None, header line). A frame that is not whole raises
    DataFileError when ``damaged`` is None, else is appended to it and skipped (the
    reading goes on at the next frame's header)."""
    if not path.is_file():
        raise DataFileError(f"{path}: dump file not found")
    found: list[DamagedFrame] = []
    index = 0
    with open_text(path) as fh:
        rd = _LineReader(fh, path)
        time = units = None
        while not rd.dead:
            try:
                line = rd.next()
                if line is None:
                    break
                if not line.strip():
                    continue
                if not line.startswith("ITEM:"):
                    raise rd.damage(f"expected an 'ITEM:' header, got {line.strip()[:60]!r}")
                item = line[5:].strip()
                if item.startswith("TIME") and not item.startswith("TIMESTEP"):
                    text = rd.need("the time value")
                    try:
                        time = float(text.split()[0])
                    except (ValueError, IndexError):
                        raise rd.damage(f"TIME: expected a number, got {text.strip()!r}") \
                            from None
                    continue
                if item.startswith("UNITS"):
                    text = rd.need("the units name").strip()
                    unit_scales(text, f"{path}: line {rd.lineno}")  # a style heapflow knows
                    units = text.lower()
                    continue
                if not item.startswith("TIMESTEP"):
                    raise rd.damage(f"expected 'ITEM: TIMESTEP', got 'ITEM: {item[:40]}'")
                frame = _frame_body(rd, required, parse)
            except _Damage as exc:
                if damaged is None:
                    raise DataFileError(str(exc)) from None
                what = re.sub(r"^line \d+: ", "", str(exc).removeprefix(f"{path}: "))
                found.append(DamagedFrame(path, exc.line, what, exc.timestep, time, index))
                time = None
                _resync(rd)
                continue
            yield (frame[0], time, units, *frame[1:])
            index += 1
            time = None
    if damaged is not None:
        damaged.extend(dataclasses.replace(d, last=d.after == index) for d in found)


def _frame_body(rd: _LineReader, required: tuple[str, ...], parse: bool):
    """One frame after its ``ITEM: TIMESTEP`` line: (timestep, n, box, names, lines,
    data, header line); _Damage when it is not whole."""
    timestep = _parse_int(rd, rd.need("the timestep"), "TIMESTEP")
    try:
        return _frame_rest(rd, required, parse, timestep)
    except _Damage as exc:
        exc.timestep = timestep
        raise


def _frame_rest(rd: _LineReader, required: tuple[str, ...], parse: bool, timestep: int):
    hdr = rd.need("'ITEM: NUMBER OF ATOMS'")
    if not hdr.startswith("ITEM: NUMBER OF ATOMS"):
        raise rd.damage(f"expected 'ITEM: NUMBER OF ATOMS', got {hdr.strip()[:60]!r}", timestep)
    n = _parse_int(rd, rd.need("the number of atoms"), "NUMBER OF ATOMS")
    if n < 0:
        raise rd.damage(f"negative number of atoms {n}", timestep)
    hdr = rd.need("'ITEM: BOX BOUNDS'")
    if not hdr.startswith("ITEM: BOX BOUNDS"):
        raise rd.damage(f"expected 'ITEM: BOX BOUNDS', got {hdr.strip()[:60]!r}", timestep)
    try:
        box = _read_box(rd, hdr)
    except DataFileError as exc:
        raise _Damage(str(exc), rd.lineno, timestep) from None
    hdr = rd.need("'ITEM: ATOMS ...'")
    if not hdr.startswith("ITEM: ATOMS") or not hdr.endswith("\n") or rd.glued:
        raise rd.damage(f"expected a whole 'ITEM: ATOMS <columns>' line, got "
                        f"{hdr.strip()[:60]!r}", timestep)
    names = hdr.split()[2:]
    if not names:
        raise rd.error("'ITEM: ATOMS' names no columns")
    header_line = rd.lineno
    missing = [c for c in required if c not in _canonical_names(names)]
    if missing:
        raise DataFileError(f"{rd.path}: line {header_line}: timestep {timestep}: missing "
                            f"column(s) {', '.join(missing)} (found: {' '.join(names)})")
    lines = _atom_lines(rd, len(names), n, timestep, count=parse)
    data = _parse_atoms(rd, names, lines) if parse else None
    return timestep, n, box, names, data, header_line


def iter_dump(
    path: str | Path, required: Iterable[str] = FIELD_COLUMNS,
    damaged: list[DamagedFrame] | None = None,
) -> Iterator[DumpFrame]:
    """Yield the frames of a LAMMPS text dump one at a time.

    ``required`` are canonical column names every frame must have (aliases such as ``xu``,
    ``xs`` and ``diameter`` count); a frame without them raises DataFileError naming the
    missing columns and the columns found. A frame that is not whole (the file ends inside
    it, the next frame starts before its atoms are all there, a line is cut) raises
    DataFileError, or, with a list ``damaged``, is appended to it as a
    :class:`DamagedFrame` and skipped. Values that are not numbers are always an error.
    """
    path = Path(path)
    nframes = 0
    for timestep, time, units, n, box, names, data, header_line in _walk(
            path, tuple(required), True, damaged):
        cols = _canonical_columns(names, data, box, f"{path}: line {header_line}: ")
        nframes += 1
        yield DumpFrame(timestep=timestep, n=n, box=box.bounds, columns=cols, time=time,
                        units=units, cell=box.cell, origin=box.origin)
    if nframes == 0 and not damaged:
        raise DataFileError(f"{path}: no frames (empty or not a LAMMPS dump)")


def read_dump(path: str | Path, required: Iterable[str] = FIELD_COLUMNS) -> list[DumpFrame]:
    """All frames of a dump in a list (use :func:`iter_dump` for large files)."""
    return list(iter_dump(path, required))


@dataclass(frozen=True)
class FrameHeader:
    """Where one frame of a dump lies: its file, its place in the file (0-based), its
    timestep, its ``ITEM: TIME`` (None when absent) and its number of atoms."""

    path: Path
    index: int
    timestep: int
    time: float | None
    n: int
    units: str | None = None  # the frame's ITEM: UNITS, when it has one


def dump_kind(path: str | Path) -> str | None:
    """``"atoms"`` for a LAMMPS atom dump (first non-blank line ``ITEM: TIMESTEP``, ``ITEM:
    TIME`` or ``ITEM: UNITS``, then ``ITEM: NUMBER OF ATOMS``), ``"local"`` for a ``dump
    local`` file (``ITEM: NUMBER OF ENTRIES``: contacts, :mod:`heapflow.io.local_dump`),
    None for anything else, whatever the name; ``.gz`` files are unzipped. Unreadable
    files are neither."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        with open_text(path) as fh:
            lines = [fh.readline() for _ in range(12)]
    except (OSError, EOFError, UnicodeError):
        return None
    body = [ln for ln in lines if ln.strip()]
    if not body or not body[0].startswith(("ITEM: TIMESTEP", "ITEM: TIME", "ITEM: UNITS")):
        return None
    if any(ln.startswith("ITEM: NUMBER OF ENTRIES") for ln in body):
        return "local"
    return "atoms"


def looks_like_dump(path: str | Path) -> bool:
    """Whether ``path`` is a LAMMPS atom dump (:func:`dump_kind`), whatever its name."""
    return dump_kind(path) == "atoms"


def _canonical_names(names: list[str]) -> set[str]:
    """The canonical column names that ``names`` (an ``ITEM: ATOMS`` header) provide."""
    out = set()
    for name in names:
        if name in _SCALED:
            out.add(_SCALED_NAME[_SCALED[name]])
        else:
            out.add({"diameter": "radius"}.get(name, _ALIASES.get(name, name)))
    return out


def scan_dump(path: str | Path, required: Iterable[str] = FIELD_COLUMNS,
              damaged: list[DamagedFrame] | None = None) -> list[FrameHeader]:
    """The frame headers of a dump (timestep, optional time, atom count), read without
    parsing the atoms (their lines are counted and their values counted per line). A
    header that is not a number, or an ``ITEM: ATOMS`` header without the ``required``
    columns (aliases count, as for :func:`iter_dump`), is a DataFileError naming the file
    and line; a frame that is not whole is one too, or, with a list ``damaged``, is
    recorded there and left out (as :func:`iter_dump` leaves it out)."""
    path = Path(path)
    out = [FrameHeader(path, k, ts, time, n, units) for k, (ts, time, units, n, *_) in
           enumerate(_walk(path, tuple(required), False, damaged))]
    if not out and not damaged:
        raise DataFileError(f"{path}: no frames (empty or not a LAMMPS dump)")
    return out


_BOUNDARY_FLAGS = ("pp", "ff", "fs", "fm", "ss", "sm", "ms", "mm", "sf", "mf")


def _fmt(v: np.ndarray, integer: bool) -> list[str]:
    if integer:
        return [str(int(a)) for a in v]
    return [repr(float(a)) for a in v]


def write_dump(
    path: str | Path,
    frames: Iterable[dict],
    columns: tuple[str, ...] = ("id", "type", "x", "y", "z", "vx", "vy", "vz", "radius"),
    boundary: str = "ff ff ff",
    units: str | None = None,
) -> Path:
    """Write frames as a LAMMPS ``dump custom`` text file, atomically.

    Each frame is a dict with ``timestep`` (int), ``box`` ((3, 2) lo/hi), optional ``time``
    (s) and one array per column in ``columns`` (``type`` defaults to 1). Values are
    written with full float precision, so reading the file back is exact. ``boundary``:
    the BOX BOUNDS flags (LAMMPS ``boundary`` style per axis: ``ff`` fixed, ``pp``
    periodic; default every wall fixed). ``units``: an ``ITEM: UNITS`` line (a LAMMPS style
    name) before each frame; the values are written as given.
    """
    flags = boundary.split()
    if len(flags) != 3 or any(f not in _BOUNDARY_FLAGS for f in flags):
        raise ValueError(f"boundary: {boundary!r} is not three of {' '.join(_BOUNDARY_FLAGS)}")
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="ascii") as fh:
            for fr in frames:
                n = len(fr["x"])
                if units is not None:
                    fh.write(f"ITEM: UNITS\n{units}\n")
                if fr.get("time") is not None:
                    fh.write(f"ITEM: TIME\n{float(fr['time'])!r}\n")
                fh.write(f"ITEM: TIMESTEP\n{int(fr['timestep'])}\n")
                fh.write(f"ITEM: NUMBER OF ATOMS\n{n}\n")
                fh.write(f"ITEM: BOX BOUNDS {' '.join(flags)}\n")
                for lo, hi in np.asarray(fr["box"], dtype=float):
                    fh.write(f"{float(lo)!r} {float(hi)!r}\n")
                fh.write("ITEM: ATOMS " + " ".join(columns) + "\n")
                cols = []
                for c in columns:
                    if c == "type" and c not in fr:
                        cols.append(["1"] * n)
                    else:
                        cols.append(_fmt(np.asarray(fr[c]), c in ("id", "type")))
                fh.write("".join(" ".join(row) + "\n" for row in zip(*cols, strict=True)))
    return path


# --- export of a run's snapshots --------------------------------------------------------

#: Particle types of the exports: free, frozen (static-bed skipping), static (removed).
TYPE_FREE, TYPE_FROZEN, TYPE_STATIC = 1, 2, 3
TYPE_NAMES = {TYPE_FREE: "free", TYPE_FROZEN: "frozen", TYPE_STATIC: "static"}


def particle_types(snap) -> np.ndarray:
    """Type per particle of a :class:`heapflow.io.runstore.Snapshot`: 1 free, 2 frozen,
    3 static (int32)."""
    return np.where(snap.static, TYPE_STATIC,
                    np.where(snap.frozen, TYPE_FROZEN, TYPE_FREE)).astype(np.int32)


def export_dump(path: str | Path, snapshots: Iterable, box: np.ndarray,
                prov: dict | None = None) -> Path:
    """Write ``snapshots`` (:class:`heapflow.io.runstore.Snapshot`, in time order) as one
    dump (columns id type x y z vx vy vz radius; ``ff ff ff`` bounds ``box``) and the side
    file ``<path>.json`` (the id offset, the types, the provenance). Ids are written as
    id + 1 when the first frame holds id 0 (heapflow's engine counts from 0, LAMMPS from
    1; ids only grow, so one offset serves every frame). Returns ``path``."""
    import json

    from ..provenance import provenance, to_json
    from .atomic import atomic_write_text

    path = Path(path)
    box = np.asarray(box, dtype=float)
    offset: list[int] = []

    def frames():
        for snap in snapshots:
            if not offset:
                offset.append(1 if snap.ids.size and int(snap.ids.min()) == 0 else 0)
            v = snap.velocity
            yield {"timestep": snap.step, "time": snap.time, "box": box,
                   "id": snap.ids + offset[0], "type": particle_types(snap),
                   "x": snap.position[:, 0], "y": snap.position[:, 1],
                   "z": snap.position[:, 2], "vx": v[:, 0], "vy": v[:, 1], "vz": v[:, 2],
                   "radius": snap.radius}

    write_dump(path, frames())
    k = offset[0] if offset else 0
    note = {
        "format": "LAMMPS dump custom (text), units si, every boundary fixed (ff ff ff)",
        "id_offset": k,
        "ids": ("dump id = heapflow id + 1 (LAMMPS read_dump needs ids >= 1)" if k
                else "dump id = heapflow id"),
        "types": {str(t): name for t, name in TYPE_NAMES.items()},
        "provenance": json.loads(to_json(provenance() if prov is None else prov)),
    }
    atomic_write_text(path.with_name(path.name + ".json"), json.dumps(note, indent=2) + "\n")
    return path

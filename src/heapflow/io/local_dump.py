"""LAMMPS ``dump local`` files of pair contacts: the contact list with forces.

A LAMMPS user records the contact forces of a granular run with a per-pair compute and a
per-pair property compute written side by side (both loop over the same neighbour list,
so their rows belong to the same pairs, in the same order)::

    compute pid all property/local patom1 patom2
    compute pf  all pair/local fx fy fz p1 p2 p3
    dump contacts all local 20000 pairs.*.dump index c_pid[1] c_pid[2] c_pf[*]

A frame then reads::

    ITEM: TIMESTEP
    20000
    ITEM: NUMBER OF ENTRIES
    2
    ITEM: BOX BOUNDS ff ff ff
    0 0.2
    0 0.012
    0 0.3
    ITEM: ENTRIES index c_pid[1] c_pid[2] c_pf[1] c_pf[2] c_pf[3] c_pf[4] c_pf[5] c_pf[6]
    1 12 57 -0.0726 -0.0115 0 -1.6e-05 9.9e-05 3.2e-06
    ...

What the columns mean (measured on LAMMPS 22 Jul 2025, ``pair_style granular`` and
``gran/hooke/history``): ``fx fy fz`` of ``compute pair/local`` are the *normal* force on
the pair's first atom (``patom1``) from its second, and for the granular styles ``p1 p2
p3`` are the *tangential* force on the first atom; the per-atom force LAMMPS integrates is
their sum over the atom's contacts (checked to 6 digits against ``dump custom ... fx fy
fz`` with damping off). The compute re-evaluates each pair at the dump step with the
velocities after the step, while the integrator used the half-step velocities: the
damping part of a force differs from the one LAMMPS integrated by ~gamma_n m_eff a dt/2,
nothing for a bed at rest. ``pair/local`` also lists neighbour pairs that do not touch,
with zero force: they are dropped here.

LAMMPS's column names (``c_ID[N]``) do not say what a column holds, so the roles are given
(``--contact-columns``, comma-separated, one per ENTRIES column after ``index``): ``id1``,
``id2`` (atom ids), ``fx fy fz`` (normal force on id1), ``ftx fty ftz`` (tangential force
on id1; optional), ``skip``. Without them, 5 columns are read as ``id1,id2,fx,fy,fz`` and 8
as ``id1,id2,fx,fy,fz,ftx,fty,ftz`` (the commands above); any other count is refused with
one line asking for the roles.

Frames come out in SI (``ITEM: UNITS``, else the style given): ``ids_a < ids_b`` and the
force (N) on a from b (the sign flipped where id1 > id2), sorted by (ids_a, ids_b), as
:meth:`heapflow.engines.numba.NumbaEngine.contacts` gives them. A cut last frame (a crashed
run) ends the file's record with a note in ``damaged``; a malformed frame in the middle is
a one-line :class:`~heapflow.errors.DataFileError` naming the file and line.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataFileError
from .dump import open_text, unit_scales

#: Roles a contact column may have.
CONTACT_ROLES = ("id1", "id2", "fx", "fy", "fz", "ftx", "fty", "ftz", "skip")
#: Default roles by the number of columns (after a leading ``index``).
DEFAULT_ROLES = {5: ("id1", "id2", "fx", "fy", "fz"),
                 8: ("id1", "id2", "fx", "fy", "fz", "ftx", "fty", "ftz")}
#: kg per mass unit of a LAMMPS unit style (the force unit is mass length / time^2; metal
#: and real have their own force units, given directly in N below).
_MASS = {"si": 1.0, "cgs": 1e-3, "micro": 1e-15, "nano": 1e-21}
_FORCE = {"metal": 1.602176634e-9, "real": 6.947695e-11}  # eV/Angstrom, kcal/mol/Angstrom


def force_scale(style: str, source: str = "--units") -> float:
    """N per force unit of a LAMMPS unit style (one-line error for an unknown one)."""
    key = str(style).strip().lower()
    length, time = unit_scales(key, source)
    if key in _FORCE:
        return _FORCE[key]
    return _MASS[key] * length / time**2


def parse_roles(spec: str | Sequence[str] | None, source: str = "--contact-columns"):
    """The column roles from ``"id1,id2,fx,fy,fz"`` (or a sequence; None stays None)."""
    if spec is None:
        return None
    roles = [r.strip().lower() for r in (spec.split(",") if isinstance(spec, str) else spec)]
    bad = [r for r in roles if r not in CONTACT_ROLES]
    if bad:
        raise DataFileError(f"{source}: unknown column role {bad[0]!r} (roles: "
                            f"{', '.join(CONTACT_ROLES)})")
    for need in ("id1", "id2", "fx", "fy", "fz"):
        if roles.count(need) != 1:
            raise DataFileError(f"{source}: needs the role {need!r} exactly once, got "
                                f"{','.join(roles)}")
    for r in ("ftx", "fty", "ftz"):
        if roles.count(r) > 1:
            raise DataFileError(f"{source}: role {r!r} given twice")
    if 0 < sum(r in roles for r in ("ftx", "fty", "ftz")) < 3:
        raise DataFileError(f"{source}: give all of ftx, fty, ftz or none")
    return tuple(roles)


@dataclass
class ContactFrame:
    """The contacts of one dump step, in SI: ``ids_a < ids_b``, ``force (P,3)`` N on a
    from b (normal + tangential), sorted by (ids_a, ids_b)."""

    timestep: int
    time: float | None  # s (ITEM: TIME), None without it
    ids_a: np.ndarray
    ids_b: np.ndarray
    force: np.ndarray
    has_tangential: bool
    n_rows: int  # entries in the file (non-touching ones included)

    def as_contacts(self) -> dict:
        return {"ids_a": self.ids_a, "ids_b": self.ids_b, "force": self.force}


def _roles_for(names: list[str], roles, path: Path, line: int) -> tuple[list[str], tuple]:
    cols = list(names)
    if cols and cols[0] == "index":
        cols = cols[1:]
        lead = ["skip"]
    else:
        lead = []
    if roles is None:
        if len(cols) not in DEFAULT_ROLES:
            raise DataFileError(
                f"{path}:{line}: {len(cols)} contact columns ({' '.join(cols)}); say what "
                "they hold with --contact-columns (e.g. 'id1,id2,fx,fy,fz,ftx,fty,ftz')")
        roles = DEFAULT_ROLES[len(cols)]
    elif len(roles) != len(cols):
        raise DataFileError(f"{path}:{line}: {len(cols)} contact columns "
                            f"({' '.join(cols)}) for {len(roles)} roles in "
                            "--contact-columns")
    return cols, tuple(lead) + tuple(roles)


def canonical_contacts(rows: np.ndarray, roles: tuple, fscale: float, timestep: int = 0,
                       time: float | None = None) -> ContactFrame:
    """Rows of contact columns (``roles``, forces times ``fscale`` in N) as a
    :class:`ContactFrame`: touching pairs only, ids_a < ids_b, the force on a, sorted."""
    col = {r: i for i, r in enumerate(roles) if r != "skip"}
    i1 = rows[:, col["id1"]].astype(np.int64)
    i2 = rows[:, col["id2"]].astype(np.int64)
    f = rows[:, [col["fx"], col["fy"], col["fz"]]]
    tang = "ftx" in col
    if tang:
        f = f + rows[:, [col["ftx"], col["fty"], col["ftz"]]]
    f = f * fscale
    touching = np.any(f != 0.0, axis=1)  # pair/local lists near pairs with zero force
    i1, i2, f = i1[touching], i2[touching], f[touching]
    swap = i1 > i2
    a = np.where(swap, i2, i1)
    b = np.where(swap, i1, i2)
    f = np.where(swap[:, None], -f, f)
    order = np.lexsort((b, a))
    a, b, f = a[order], b[order], f[order]
    if a.size > 1:  # a pair listed twice (e.g. by two ranks): keep its first row
        first = np.ones(a.size, bool)
        first[1:] = (a[1:] != a[:-1]) | (b[1:] != b[:-1])
        a, b, f = a[first], b[first], f[first]
    return ContactFrame(timestep, time, a, b, f, tang, int(rows.shape[0]))


def iter_pair_local(path: str | Path, roles=None, units: str | None = None,
                    damaged: list | None = None) -> Iterator[ContactFrame]:
    """The frames of one ``dump local`` contact file (see the module docstring), streamed.
    ``roles``: the column roles (:func:`parse_roles`), default by column count;
    ``units``: the unit style of a file without ``ITEM: UNITS`` (default si); a cut last
    frame is noted in ``damaged`` (a list) and ends the file."""
    path = Path(path)
    if not path.is_file():
        raise DataFileError(f"{path}: contact dump not found")
    roles = parse_roles(roles)
    file_units = None
    with open_text(path) as fh:
        lines = iter(fh)
        lineno = 0
        pending: str | None = None
        time = None

        def nxt():
            nonlocal lineno
            lineno += 1
            return next(lines)

        while True:
            try:
                text = pending if pending is not None else nxt()
            except StopIteration:
                return
            pending = None
            head = text.strip()
            if not head:
                continue
            if head.startswith("ITEM: UNITS"):
                file_units = nxt().strip().lower()
                continue
            if head.startswith("ITEM: TIME") and not head.startswith("ITEM: TIMESTEP"):
                time = float(nxt())
                continue
            if head != "ITEM: TIMESTEP":
                raise DataFileError(f"{path}:{lineno}: expected 'ITEM: TIMESTEP', got "
                                    f"{head[:40]!r} (is this a dump local file?)")
            start = lineno
            try:
                timestep = int(nxt())
                item = nxt().strip()
                if item != "ITEM: NUMBER OF ENTRIES":
                    raise DataFileError(f"{path}:{lineno}: expected 'ITEM: NUMBER OF "
                                        f"ENTRIES', got {item[:40]!r} (a dump custom file? "
                                        "give the contact dump, written by dump local)")
                n = int(nxt())
                item = nxt().strip()
                if item.startswith("ITEM: BOX BOUNDS"):
                    for _ in range(3):
                        nxt()
                    item = nxt().strip()
                if not item.startswith("ITEM: ENTRIES"):
                    raise DataFileError(f"{path}:{lineno}: expected 'ITEM: ENTRIES', got "
                                        f"{item[:40]!r}")
                names = item.split()[2:]
                cols, full = _roles_for(names, roles, path, lineno)
                body = [nxt() for _ in range(n)]
            except StopIteration:
                if damaged is not None:
                    damaged.append(f"{path}:{start}: timestep frame cut short (the file "
                                   "ends inside it); the record ends before it")
                    return
                raise DataFileError(f"{path}:{start}: the last frame is cut short") from None
            except ValueError as exc:
                raise DataFileError(f"{path}:{lineno}: not a number ({exc})") from None
            if n:
                try:
                    rows = np.loadtxt(body, ndmin=2)
                except ValueError as exc:
                    raise DataFileError(f"{path}:{start}: a contact row is not numbers "
                                        f"({exc})") from None
                if rows.shape[1] != len(full):
                    raise DataFileError(f"{path}:{start}: rows have {rows.shape[1]} values "
                                        f"for {len(full)} ENTRIES columns")
            else:
                rows = np.zeros((0, len(full)))
            style = file_units or units or "si"
            if file_units and units and units.lower() != file_units:
                raise DataFileError(f"--units {units}: {path} says ITEM: UNITS {file_units}; "
                                    "leave --units out")
            t = None if time is None else time * unit_scales(style, f"{path}")[1]
            yield canonical_contacts(rows, full, force_scale(style, f"{path}"), timestep, t)
            time = None
            try:
                pending = nxt()
            except StopIteration:
                return


def contacts_in(folder: Path) -> list[Path]:
    """The ``dump local`` files directly in ``folder`` (by content, any name), sorted."""
    from .dump import dump_kind

    if not Path(folder).is_dir():
        return []
    return sorted(p for p in Path(folder).iterdir() if dump_kind(p) == "local")


def contact_files(spec) -> list[Path]:
    """The contact dump files of ``--contacts``: files, folders (the ``dump local`` files
    in them, by content) or globs, in name order; an empty match is an error."""
    import glob

    out: list[Path] = []
    for item in ([spec] if isinstance(spec, str | Path) else list(spec)):
        p = Path(item)
        if p.is_dir():
            found = contacts_in(p)
        elif any(c in str(item) for c in "*?["):
            found = sorted(Path(m) for m in glob.glob(str(item)))
        else:
            found = [p]
        if not found:
            raise DataFileError(f"--contacts {item}: no contact dump files there")
        out += found
    for p in out:
        if not p.is_file():
            raise DataFileError(f"--contacts {p}: file not found")
    return out


def iter_contact_frames(paths: Sequence[Path], roles=None, units: str | None = None,
                        damaged: list | None = None) -> Iterator[ContactFrame]:
    """The frames of several contact files, in file order (each file's in its own)."""
    for p in paths:
        yield from iter_pair_local(p, roles, units, damaged)

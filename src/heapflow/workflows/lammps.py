"""``heapflow lammps-check``."""

from __future__ import annotations

# --- heapflow lammps-check -----------------------------------------------------------


def lammps_check() -> dict:
    """The LAMMPS installation (version, GRANULAR, MPI, the lmp and mpirun executables)
    and the contact mapping on one binary collision: two d = 2 mm spheres (classes
    1.8-2.2 mm) at 2500 kg/m^3, t_c = 1e-4 s, e = 0.8, dt = t_c/40; the measured
    ``collision`` {e, t_c (s)} should equal the configured ones."""
    from ..backends.lammps_checks import collide
    from ..backends.lammps_contact import contact_coefficients
    from ..backends.lammps_env import check_lammps, find_executable
    from ..dem.material import default_timestep

    info = check_lammps()
    t_c = 1e-4
    co = contact_coefficients(1.8e-3, 2.2e-3, 2500.0, t_c, 0.8)
    res = collide(co, 2e-3, 2e-3, 0.5, default_timestep(t_c), 2500.0)
    return dict(info, lmp=find_executable("lmp"), mpirun=find_executable("mpirun"),
                collision=res)

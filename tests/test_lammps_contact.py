"""The LAMMPS contact mapping reproduces our contact law: e and t_c of binary and wall
collisions, and the documented t_c spread inside a size class.

LAMMPS is required here (CI installs lammps[mpi]): a missing module is a failure.
"""

import math

import numpy as np
import pytest

from heapflow.backends.lammps_checks import collide
from heapflow.backends.lammps_contact import (
    contact_coefficients,
    contact_spread,
    size_classes,
    sphere_mass,
)
from heapflow.backends.lammps_env import LammpsError, check_lammps, lammps_class

RHO, TC, E = 2500.0, 1e-4, 0.8
D_MIN, D_MAX = 1.8e-3, 2.2e-3


def test_lammps_is_installed_with_granular_and_mpi():
    info = check_lammps()
    assert info["granular"] is True
    assert info["mpi"] is True


@pytest.fixture(scope="module")
def coeffs():
    return contact_coefficients(D_MIN, D_MAX, RHO, TC, E)


def _class_diameters(co):
    """Diameters whose mass is the class's representative mass."""
    return (co.classes.mass / (RHO * math.pi / 6)) ** (1 / 3)


def test_stiffness_is_effective_mass_times_the_collision_factor(coeffs):
    m = coeffs.classes.mass
    factor = (math.pi**2 + math.log(E) ** 2) / TC**2
    assert coeffs.k_pair[0, 4] == pytest.approx(m[0] * m[4] / (m[0] + m[4]) * factor)
    assert coeffs.k_wall[2] == pytest.approx(m[2] * factor)
    line = coeffs.pair_coeff_lines()[0]
    assert "coeff_restitution" in line and "linear_history" in line


@pytest.mark.parametrize("pair", ["equal", "unequal", "wall"])
def test_collision_restitution_and_duration(coeffs, pair):
    d = _class_diameters(coeffs)
    d1, d2 = {"equal": (d[2], d[2]), "unequal": (d[0], d[4]), "wall": (d[1], None)}[pair]
    fine = collide(coeffs, d1, d2, 0.5, TC / 200, RHO)
    assert fine["e"] == pytest.approx(E, rel=2e-3)
    assert fine["t_c"] == pytest.approx(TC, rel=2e-3)
    coarse = collide(coeffs, d1, d2, 0.5, TC / 40, RHO)
    assert coarse["e"] == pytest.approx(E, rel=1.2e-2)
    assert coarse["t_c"] == pytest.approx(TC, rel=1e-2)
    # the error shrinks with the time step
    assert abs(fine["e"] - E) < abs(coarse["e"] - E)


def test_contact_time_inside_a_class_follows_the_mass_spread(coeffs):
    """A pair at the lower edge of class 1 uses the class's k with its own (smaller)
    m_eff: t_c / t_c0 = sqrt(m_eff / m_eff_class), e unchanged."""
    res = collide(coeffs, D_MIN, D_MIN, 0.5, TC / 200, RHO)
    m = float(sphere_mass(D_MIN, RHO))
    ratio = math.sqrt(m / coeffs.classes.mass[0])
    assert res["t_c"] / TC == pytest.approx(ratio, rel=2e-3)
    assert res["e"] == pytest.approx(E, rel=3e-3)
    spread = contact_spread(D_MIN, D_MAX, RHO, TC, E, n_classes=5)
    assert spread["tc_pair"][0] == pytest.approx(ratio, rel=1e-3)


def test_more_classes_narrow_the_spread_and_one_global_style_spreads_e():
    widths = []
    for n in (1, 2, 5, 10):
        sp = contact_spread(D_MIN, D_MAX, RHO, TC, E, n_classes=n)
        assert sp["e_pair"] == (1.0, 1.0)
        widths.append(sp["tc_pair"][1] - sp["tc_pair"][0])
    assert all(a > b for a, b in zip(widths, widths[1:], strict=False))
    # one class: t_c ~ sqrt(m_eff): from (0.9^3/2) to (1.1^3/2) of the mean pair's mass
    one = contact_spread(D_MIN, D_MAX, RHO, TC, E, n_classes=1)
    m_mean = size_classes(D_MIN, D_MAX, RHO, 1).mass[0]
    lo = math.sqrt(sphere_mass(D_MIN, RHO) / m_mean)
    assert one["tc_pair"][0] == pytest.approx(lo, rel=1e-3)
    classic = contact_spread(D_MIN, D_MAX, RHO, TC, E, scheme="gran/hooke/history")
    assert classic["e_pair"][0] < 0.98 and classic["e_pair"][1] > 1.02
    assert classic["tc_wall"][0] > 1.1  # one global k_n: wall contacts last longer


def test_missing_module_is_a_clear_error(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "lammps", None)
    with pytest.raises(LammpsError, match="not installed.*pip install"):
        lammps_class()


def test_classes_cover_the_range():
    cl = size_classes(D_MIN, D_MAX, RHO, 5)
    d = np.linspace(D_MIN, D_MAX, 101)
    c = cl.classify(d)
    assert c.min() == 0 and c.max() == 4
    assert np.all(np.diff(c) >= 0)


def test_missing_granular_package_is_a_clear_error(monkeypatch):
    from heapflow.backends import lammps_env

    real = lammps_class()

    class NoGranular(real):
        def has_package(self, name):
            return False if name == "GRANULAR" else super().has_package(name)

    monkeypatch.setattr(lammps_env, "lammps_class", lambda: NoGranular)
    with pytest.raises(LammpsError, match="no GRANULAR package"):
        lammps_env.new_lammps()

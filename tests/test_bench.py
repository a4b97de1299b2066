"""`heapflow bench engine`: the JSON contract and the LAMMPS parameter mapping."""

import json
import math

from heapflow.bench import lammps_parameters
from heapflow.cli import main
from heapflow.dem import Material


def test_bench_engine_json(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    rc = main(["bench", "engine", "--n", "150", "--steps", "20", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(out) == {"ours", "lammps", "ratio", "n"}
    assert out["n"] == 150 and out["ours"] > 0
    assert out["lammps"] is None and out["ratio"] is None


def test_bench_engine_rejects_bad_options(capsys):
    assert main(["bench", "engine", "--steps", "0"]) == 2
    assert "steps" in capsys.readouterr().err


def test_lammps_parameters_reproduce_tc_and_e_for_mean_pairs():
    p = lammps_parameters()
    m = 2500.0 * math.pi / 6 * (2e-3) ** 3
    mat = Material()
    assert p["kn"] == mat.normal_stiffness(m / 2)
    assert p["kt"] / p["kn"] == mat.stiffness_ratio
    # LAMMPS multiplies gamma_n by m_eff: the same damping per unit mass as ours
    assert p["gamma_n"] == Material.damping_per_mass(mat.collision_time, mat.restitution)

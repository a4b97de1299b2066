"""`heapflow bench engine`: the JSON contract and the LAMMPS parameter mapping."""

import json
import math

import pytest

from heapflow.bench import lammps_parameters
from heapflow.cli import main
from heapflow.dem import Material


def test_bench_engine_json(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    rc = main(["bench", "engine", "--n", "150", "--steps", "20", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(out) == {"ours", "lammps", "ratio", "n", "steps", "state_digest"}
    assert out["n"] == 150 and out["ours"] > 0 and out["steps"] == 20
    assert out["lammps"] is None and out["ratio"] is None
    # the digest of the final state names the run: the same run gives the same digest, a
    # run one step longer another
    assert len(out["state_digest"]) == 16 and int(out["state_digest"], 16) >= 0
    digests = []
    for steps in ("20", "21"):
        assert main(["bench", "engine", "--n", "150", "--steps", steps, "--json"]) == 0
        digests.append(json.loads(capsys.readouterr().out.strip().splitlines()[-1])["state_digest"])
    assert digests[0] == out["state_digest"] != digests[1]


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


def test_phase_breakdown_runs_the_engine_s_own_trajectory():
    """The clocked kernel-by-kernel steps are the engine's steps: the same bits as
    sim.run, with every phase accounted for."""
    import numpy as np

    from heapflow.bench import PHASES, _our_sim, make_scene, profiled_steps

    scene = make_scene(150, prep_steps=300)
    a = _our_sim(scene)
    b = _our_sim(scene)
    a.run(130)
    b.run(30)
    t = profiled_steps(b, 100)
    for name in ("position", "velocity", "angular_velocity"):
        ra, rb = np.argsort(a.state.ids), np.argsort(b.state.ids)
        assert np.array_equal(getattr(a.state, name)[ra], getattr(b.state, name)[rb]), name
    assert all(t[k] >= 0 for k in PHASES)
    assert t["pair"] > 0 and t["gather"] > 0 and t["integrate"] > 0
    assert sum(t[k] for k in PHASES) == pytest.approx(t["total"], rel=1e-9)


def test_lammps_timing_table_is_read():
    from heapflow.bench import lammps_breakdown

    log = """Loop time of 0.5 on 1 procs for 100 steps with 2000 atoms

MPI task timing breakdown:
Section |  min time  |  avg time  |  max time  |%varavg| %total
---------------------------------------------------------------
Pair    | 0.3        | 0.31       | 0.32       |   0.0 | 62.00
Neigh   | 0.05       | 0.05       | 0.05       |   0.0 | 10.00
Comm    | 0.01       | 0.01       | 0.01       |   0.0 |  2.00
Output  | 0.001      | 0.001      | 0.001      |   0.0 |  0.20
Modify  | 0.12       | 0.12       | 0.12       |   0.0 | 24.00
Other   |            | 0.009      |            |       |  1.80

Nlocal:           2000 ave        2000 max        2000 min
"""
    ph = lammps_breakdown(log)
    assert ph == {
        "Pair": 0.31,
        "Neigh": 0.05,
        "Comm": 0.01,
        "Output": 0.001,
        "Modify": 0.12,
        "Other": 0.009,
    }
    assert lammps_breakdown("no table here") == {}

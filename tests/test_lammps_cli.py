"""``heapflow lammps-deck`` and ``heapflow simulate --engine lammps`` on the command line."""

import pytest

from heapflow.cli import main
from test_lammps_heap import SMALL


@pytest.fixture()
def cfg(tmp_path):
    p = tmp_path / "small.toml"
    p.write_text(SMALL)
    return p


def test_lammps_deck_writes_a_runnable_deck(cfg, tmp_path, capsys):
    out = tmp_path / "deck"
    assert main(["lammps-deck", str(cfg), "-o", str(out), "--restart-every", "10 ms"]) == 0
    for name in ("in.heap", "in.feed", "in.resume", "heap.data", "config.toml", "README.txt"):
        assert (out / name).is_file(), name
    feed = (out / "in.feed").read_text()
    assert feed.count("write_restart") >= 4  # every 10 ms of 0.1 s, and the end
    assert "lmp -in in.heap" in capsys.readouterr().out
    # an existing deck folder is refused with a one-line error
    assert main(["lammps-deck", str(cfg), "-o", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err


def test_bad_option_values_are_one_line_errors(cfg, tmp_path, capsys):
    assert main(["lammps-deck", str(cfg), "-o", str(tmp_path / "d"), "--restart-every",
                 "3 m"]) == 2
    assert "--restart-every" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()
    assert main(["simulate", str(cfg), "-o", str(tmp_path / "r"), "--engine", "gpu"]) == 2
    assert "--engine" in capsys.readouterr().err


def test_simulate_with_lammps_refuses_an_existing_run_directory(cfg, tmp_path, capsys):
    run = tmp_path / "r"
    run.mkdir()
    (run / "run.h5").write_text("x")
    assert main(["simulate", str(cfg), "-o", str(run), "--engine", "lammps"]) == 2
    assert "--resume" in capsys.readouterr().err

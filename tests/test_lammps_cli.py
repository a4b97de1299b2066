"""``heapflow lammps-deck`` and ``heapflow simulate --engine lammps`` on the command line."""

import re
import shlex
import subprocess
import sys
import textwrap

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


# --- MPI: --launcher and the ranks' collectives -----------------------------------------

SHORT = SMALL.replace("duration = 0.04", "duration = 0.02").replace(
    "steady_window = 0.04", "steady_window = 0.02")


def _fake_launcher(tmp_path):
    """A launcher like ``srun -n N``: it records its arguments, then execs mpirun."""
    from heapflow.backends.lammps_env import mpirun_command

    record = tmp_path / "launcher_args.txt"
    script = tmp_path / "fake-srun"
    script.write_text(textwrap.dedent(f"""\
        #!/bin/sh
        printf '%s\\n' "$@" > {shlex.quote(str(record))}
        [ "$1" = "-n" ] || exit 7
        n=$2
        shift 2
        exec {shlex.quote(mpirun_command(1)[0])} -np "$n" "$@"
        """))
    script.chmod(0o755)
    return script, record


@pytest.mark.slow
def test_simulate_starts_the_ranks_with_the_launcher_template(tmp_path, capsys):
    from heapflow.io.runstore import open_run

    script, record = _fake_launcher(tmp_path)
    cfg = tmp_path / "short.toml"
    cfg.write_text(SHORT)
    run = tmp_path / "r"
    assert main(["simulate", str(cfg), "-o", str(run), "--engine", "lammps", "--np", "2",
                 "--quiet", "--launcher", f"{script} -n {{np}}"]) == 0, capsys.readouterr()
    args = record.read_text().splitlines()
    assert args[:2] == ["-n", "2"]
    assert args[2] == sys.executable and "heapflow.backends.lammps_worker" in args
    with open_run(run) as r:
        assert r.attrs["lammps_ranks"] == 2 and r.n_snapshots > 0


@pytest.mark.parametrize("template, pattern", [
    ("{mpirun} -np {nodes}", "unknown placeholder {nodes}"),
    ("no-such-launcher -n {np}", "'no-such-launcher' not found"),
    ("srun 'unclosed", "No closing quotation"),
])
def test_bad_launcher_is_a_one_line_error_before_anything_is_written(cfg, tmp_path, capsys,
                                                                    template, pattern):
    run = tmp_path / "r"
    assert main(["simulate", str(cfg), "-o", str(run), "--engine", "lammps", "--np", "2",
                 "--launcher", template]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--launcher" in err and pattern in err
    assert not run.exists()


def test_launcher_is_only_for_lammps(cfg, tmp_path, capsys):
    assert main(["simulate", str(cfg), "-o", str(tmp_path / "r"), "--launcher",
                 "srun -n {np}"]) == 2
    assert "--launcher: only with --engine lammps" in capsys.readouterr().err


def test_launcher_template_words():
    from heapflow.backends.lammps_env import launcher_command, mpirun_command

    mpirun = mpirun_command(1)[0]
    assert launcher_command(3) == [mpirun, "-np", "3"]
    assert launcher_command(4, "{mpirun} -n {np} -bind-to core") == [
        mpirun, "-n", "4", "-bind-to", "core"]


WORLD = """
import sys
if sys.argv[1] == "ctypes":
    sys.modules["mpi4py"] = None  # as if mpi4py were not installed
from heapflow.backends.lammps_world import World as _World
from heapflow.backends.lammps_env import new_lammps
lmp = new_lammps()
w = _World(lmp)
import os
# one write per rank (a pipe takes it whole), so the ranks' lines cannot interleave
os.write(1, f"@@ {w.backend} {w.size} {w.max(2.5 * w.rank + 1.0)}\\n".encode())
lmp.close()
"""


@pytest.mark.parametrize("backend", ["mpi4py", "ctypes"])
def test_two_ranks_agree_on_the_maximum(tmp_path, backend):
    """The collective maximum of the LAMMPS driver on 2 ranks: through mpi4py (LAMMPS's
    communicator), and through the ctypes fallback when mpi4py is not importable."""
    if backend == "mpi4py":
        pytest.importorskip("mpi4py", reason="mpi4py not installed (pip install mpi4py)")
    from heapflow.backends.lammps_env import mpirun_command

    script = tmp_path / "world.py"
    script.write_text(WORLD)
    out = subprocess.run([*mpirun_command(2), sys.executable, str(script), backend],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    # the ranks share one stdout
    records = re.findall(r"@@ (\w+) (\d+) ([\d.]+)", out.stdout)
    assert records == [(backend, "2", "3.5")] * 2, out.stdout

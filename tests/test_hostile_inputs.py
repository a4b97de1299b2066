"""Hostile but realistic inputs (issue 28, items 3 and 7): run directories crafted to make
a run write outside itself, and inputs that used to end in a traceback. Each must end in
one line on stderr, the documented exit status, and nothing written where it should not
be (docs/reliability.md, "Crafted run directories" and the fault table)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import pytest
import tomli_w

from conftest import tiny_heap_config
from heapflow.cli import main
from heapflow.errors import ConfigError, DataFileError
from heapflow.heap import run_heap
from heapflow.io.runlog import append_log
from test_reliability import DURATION, interrupted_run
from test_scene_pin import pin_config

ROOT = Path(__file__).resolve().parents[1]


def one_line_error(capsys, rc: int, expected_rc: int = 2) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == expected_rc, err[-2000:]
    assert len(lines) == 1 and lines[0].startswith("heapflow: error: "), err[-2000:]
    return lines[0]


def write_config(tmp_path, cfg, name="c.toml") -> Path:
    path = tmp_path / name
    path.write_text(tomli_w.dumps(cfg))
    return path


# --- item 7: one line, not a traceback ----------------------------------------------------

@pytest.mark.parametrize("section,key", [("geometry", "width"), ("run", "duration")])
def test_an_infinite_quantity_is_one_line_naming_the_key(tmp_path, capsys, section, key):
    cfg = tiny_heap_config()
    cfg[section][key] = float("inf")
    rc = main(["simulate", str(write_config(tmp_path, cfg)), "-o", str(tmp_path / "r"),
               "--quiet"])
    line = one_line_error(capsys, rc)
    assert f"{section}.{key}: must be a finite" in line
    assert not (tmp_path / "r").exists()


def test_a_huge_seed_is_one_line_and_writes_nothing(tmp_path, capsys):
    cfg = tiny_heap_config(run={"seed": 10**30})
    rc = main(["simulate", str(write_config(tmp_path, cfg)), "-o", str(tmp_path / "r"),
               "--quiet"])
    assert "run.seed" in one_line_error(capsys, rc)
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("command", ["simulate", "model"])
def test_a_deeply_nested_toml_is_one_line(tmp_path, capsys, command):
    path = tmp_path / "nested.toml"
    path.write_text(tomli_w.dumps(tiny_heap_config()) + "\n[extra]\nx = "
                    + "[" * 5000 + "]" * 5000 + "\n")
    args = [command, str(path), "-o", str(tmp_path / ("r" if command == "simulate"
                                                     else "m.nc"))]
    line = one_line_error(capsys, main(args))
    assert "nested too deeply" in line and str(path) in line


@pytest.mark.parametrize("where", ["/proc/heapflow_run", "/sys/heapflow_run", "FILE/run"])
def test_a_run_directory_that_cannot_be_made_is_one_line(tmp_path, capsys, where):
    (tmp_path / "FILE").write_text("a file, not a folder")
    out = where.replace("FILE", str(tmp_path / "FILE"))
    rc = main(["simulate", str(write_config(tmp_path, tiny_heap_config())), "-o", out,
               "--quiet"])
    assert "cannot create or use the run directory" in one_line_error(capsys, rc)


def test_a_read_only_place_is_one_line(tmp_path, capsys):
    if os.geteuid() == 0:
        pytest.skip("root writes into read-only folders")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        rc = main(["simulate", str(write_config(tmp_path, tiny_heap_config())), "-o",
                   str(ro / "run"), "--quiet"])
        assert "cannot create or use the run directory" in one_line_error(capsys, rc)
    finally:
        ro.chmod(0o700)


@pytest.fixture(scope="module")
def model_config(tmp_path_factory):
    return ROOT / "examples" / "fig3.toml"


@pytest.mark.parametrize("bad", ["/proc/out.nc", "FOLDER", "FILE/out.nc"])
def test_analyze_and_model_outputs_that_cannot_be_written_are_one_line(tmp_path, capsys,
                                                                      model_config, bad):
    (tmp_path / "FILE").write_text("a file")
    (tmp_path / "FOLDER").mkdir()
    out = bad.replace("FILE", str(tmp_path / "FILE")).replace("FOLDER", str(tmp_path
                                                                            / "FOLDER"))
    shipped = Path(__import__("heapflow").__file__).parent / "data" / "heap_medium"
    for args in (["analyze", str(shipped), "-o", out, "--quiet"],
                 ["model", str(model_config), "-o", out]):
        rc = main(args)
        err = capsys.readouterr().err
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert rc in (1, 2) and len(lines) == 1, err[-2000:]
        assert "cannot write the output here" in lines[0] or "is a folder" in lines[0] \
            or "expected a .nc file name" in lines[0]


def test_model_with_a_bad_plot_path_leaves_no_netcdf_behind(tmp_path, capsys, model_config):
    nc = tmp_path / "m.nc"
    rc = main(["model", str(model_config), "-o", str(nc), "--plot", "/proc/x.png"])
    assert "cannot write the output here" in one_line_error(capsys, rc, 1)
    assert not nc.exists() and not list(tmp_path.iterdir())


# --- item 3: crafted run directories ------------------------------------------------------

def run_with_a_symlinked_lock(tmp_path, monkeypatch) -> tuple[Path, Path]:
    """An interrupted run whose .lock is a symbolic link to ``victim.txt`` ("precious")."""
    out = interrupted_run(tmp_path, monkeypatch)
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    (out / ".lock").unlink(missing_ok=True)
    (out / ".lock").symlink_to(victim)
    return out, victim


def test_a_lock_that_is_a_symlink_is_refused_and_its_target_untouched(tmp_path, monkeypatch):
    out, victim = run_with_a_symlinked_lock(tmp_path, monkeypatch)
    with pytest.raises(ConfigError, match="symbolic link") as e:
        run_heap(pin_config(DURATION), out, progress=False, resume=True)
    assert "\n" not in str(e.value)
    assert victim.read_text() == "precious\n"


def test_a_log_that_is_a_symlink_is_not_written_through(tmp_path, monkeypatch):
    """log.txt pointing at a file the user can write (a .pth file runs code at start-up),
    and a .lock whose host field carries newlines: nothing reaches the target."""
    out = interrupted_run(tmp_path, monkeypatch)
    victim = tmp_path / "site.pth"
    victim.write_text("")
    (out / "log.txt").unlink()
    (out / "log.txt").symlink_to(victim)
    (out / ".lock").write_text(json.dumps({"pid": 999999999, "host": "x\nimport os; "
                                           "os.system('echo pwned')\n", "started": "now"}))
    with pytest.raises(ConfigError, match="log.txt: cannot write the run's log.*symbolic"):
        run_heap(pin_config(DURATION), out, progress=False, resume=True)
    assert victim.read_text() == ""


def test_log_lines_are_single_escaped_lines(tmp_path):
    append_log(tmp_path, "a\nb\r\x1b[31mc")
    text = (tmp_path / "log.txt").read_text()
    assert text.count("\n") == 1 and "a\\nb\\r\\x1b[31mc" in text


def test_an_external_link_in_run_h5_is_refused_before_any_write(tmp_path, monkeypatch):
    from heapflow.io.store import RunStoreWriter

    out = interrupted_run(tmp_path, monkeypatch)
    victim = tmp_path / "victim.h5"
    with h5py.File(victim, "w") as v:
        v["data"] = list(range(100))
    before = victim.read_bytes()
    with h5py.File(out / "run.h5", "a") as f:
        f["elsewhere"] = h5py.ExternalLink(str(victim), "/data")
    # the writer refuses to open such a file for writing at all
    with pytest.raises(DataFileError, match="external link /elsewhere") as e:
        RunStoreWriter(out / "run.h5").set_attrs(note="x")
    assert "\n" not in str(e.value)
    # a resume rewrites run.h5 from what the checkpoint counts: the link is not carried
    run_heap(pin_config(DURATION), out, progress=False, resume=True)
    assert victim.read_bytes() == before
    with h5py.File(out / "run.h5", "r") as f:
        assert "elsewhere" not in f


def test_a_run_h5_that_is_a_symlink_is_never_written_through(tmp_path, monkeypatch):
    from heapflow.io.store import RunStoreWriter

    out = interrupted_run(tmp_path, monkeypatch)
    elsewhere = tmp_path / "elsewhere.h5"
    (out / "run.h5").rename(elsewhere)
    before = elsewhere.read_bytes()
    (out / "run.h5").symlink_to(elsewhere)
    with pytest.raises(DataFileError, match="symbolic link"):
        RunStoreWriter(out / "run.h5").set_attrs(note="x")
    run_heap(pin_config(DURATION), out, progress=False, resume=True)
    assert elsewhere.read_bytes() == before
    assert not (out / "run.h5").is_symlink()


def test_a_lammps_checkpoint_naming_a_path_outside_is_refused(tmp_path):
    from heapflow.backends.lammps import inside_checkpoint_dir

    ck = tmp_path / "checkpoint"
    ck.mkdir()
    assert inside_checkpoint_dir(ck, "restart.1.bin") == ck / "restart.1.bin"
    for name in ("/etc/passwd", "../../etc/passwd", "..", "sub/restart.bin"):
        with pytest.raises(DataFileError, match="not a file of this folder"):
            inside_checkpoint_dir(ck, name)
    (ck / "link.bin").symlink_to("/etc/passwd")
    with pytest.raises(DataFileError, match="not a file of this folder"):
        inside_checkpoint_dir(ck, "link.bin")


def test_the_command_line_reports_a_crafted_directory_in_one_line(tmp_path, monkeypatch):
    out, victim = run_with_a_symlinked_lock(tmp_path, monkeypatch)
    config = write_config(tmp_path, pin_config(DURATION))
    res = subprocess.run([sys.executable, "-m", "heapflow.cli", "simulate", str(config),
                          "-o", str(out), "--resume", "--quiet"], capture_output=True,
                         text=True, timeout=300, cwd=ROOT)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2 and len(lines) == 1 and "symbolic link" in lines[0]
    assert victim.read_text() == "precious\n"


# --- item 6: the memory of the built heap, before building it -----------------------------

def test_a_heap_too_large_for_the_memory_is_refused_before_building(tmp_path, capsys):
    from heapflow.heap.config import load_heap_config
    from heapflow.heap.run import check_memory, estimated_particles

    cfg = tiny_heap_config()
    cfg["geometry"]["width"] = "4.9 m"  # inside the plausible range: 1e7 particles
    path = write_config(tmp_path, cfg)
    built, end = estimated_particles(load_heap_config(path))
    assert 5e6 < built <= end < 2e7
    with pytest.raises(ConfigError, match=r"needs about 2\d\.\d GB of memory .* more than "
                                          r"80 % of the 16 GB"):
        check_memory(load_heap_config(path), available=16e9)
    check_memory(load_heap_config(path), available=64e9)  # a larger machine may
    rc = main(["simulate", str(path), "-o", str(tmp_path / "r"), "--quiet"])
    if rc != 0:  # this machine has less than ~27 GB available
        assert "GB of memory" in one_line_error(capsys, rc)
        assert not (tmp_path / "r" / "run.h5").exists()


def test_the_memory_estimate_covers_the_paper_case_as_measured():
    import heapflow.heap.run as hr
    from heapflow.heap.config import load_heap_config

    cfg = load_heap_config(ROOT / "examples" / "heap_paper.toml")
    built, _ = hr.estimated_particles(cfg)
    # the run built 193 035 particles and had peaked at 797 MB resident 0.2 s into q1
    # (2026-12-24; the earlier run, a lattice filled higher, 216 807 and 817 MB)
    assert cfg.preparation.compaction == "none"
    assert built == pytest.approx(193_035, rel=0.05)
    assert hr.MEMORY_BASE_BYTES + hr.MEMORY_PER_PARTICLE_BYTES * built > 797e6
    random = cfg.model_copy(update={"preparation": cfg.preparation.model_copy(
        update={"compaction": "random", "angle": 27.9})})
    built, _ = hr.estimated_particles(random)
    assert built == pytest.approx(216_807, rel=0.05)
    assert hr.MEMORY_BASE_BYTES + hr.MEMORY_PER_PARTICLE_BYTES * built > 817e6


# --- item 9: messages that say what happened -----------------------------------------------

def test_too_little_disk_before_a_new_run_does_not_mention_resume(tmp_path, monkeypatch):
    import shutil
    from collections import namedtuple

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(10**9, 10**9 - 1000, 1000))
    with pytest.raises(DataFileError, match="free space, then run the command again") as e:
        run_heap(pin_config(DURATION), tmp_path / "r", progress=False)
    assert "--resume" not in str(e.value)


def test_a_shorter_duration_on_resume_is_named(tmp_path, monkeypatch):
    out = interrupted_run(tmp_path, monkeypatch)
    with pytest.raises(ConfigError, match=r"run.duration = 0.02 s is shorter than the "
                                          r"run's 0.03 s"):
        run_heap(pin_config(0.02), out, progress=False, resume=True)


def test_a_table_feed_without_its_file_names_the_file(tmp_path, capsys):
    cfg = tiny_heap_config()
    cfg["feed"]["kind"] = "table"  # the step feed's q1, q2, t_change left in place
    rc = main(["simulate", str(write_config(tmp_path, cfg)), "--dry-run"])
    line = one_line_error(capsys, rc)
    assert "feed.file: missing required key for kind = 'table'" in line
    assert "q1" in line and "not keys of this kind" in line


def test_an_interrupt_during_preparation_says_where_not_nan(tmp_path, monkeypatch):
    import signal

    from heapflow.heap.run import RunInterrupted
    from test_reliability import inject_at

    inject_at(monkeypatch, 200, lambda scene: os.kill(os.getpid(), signal.SIGINT))
    with pytest.raises(RunInterrupted) as e:
        run_heap(pin_config(DURATION), tmp_path / "r", progress=False)
    assert "nan" not in str(e.value) and "into the preparation (relax)" in str(e.value)
    log = (tmp_path / "r" / "log.txt").read_text()
    assert "t = nan" not in log


def test_a_config_without_geometry_says_the_paper_case_is_used(tmp_path):
    from heapflow.workflows import default_sections_note

    path = tmp_path / "empty.toml"
    path.write_text("")
    (line,) = default_sections_note(path)
    assert "sets no [geometry] or [feed]" in line and "0.69 m" in line
    assert default_sections_note(write_config(tmp_path, tiny_heap_config())) == []

"""Issue 18: every message and exit status a new user meets, one test each.

Exit statuses: 0 success, 1 a run or analysis that failed, 2 a usage or input error (and a
missing optional dependency), 130 interrupted. Messages: unknown keys named first with a
"did you mean", plausible-range warnings with units, --resume on a missing folder,
steady and surface errors that name the real cause, one line for a missing extra.
"""

import json
import shutil

import pytest
import tomli_w

from conftest import tiny_heap_config
from heapflow.cli import main
from heapflow.workflows import packaged_config, shipped_run

FIG3 = ["--q1", "11 cm^2/s", "--q2", "35 cm^2/s", "--alpha-1", "27.9", "--alpha-w", "29.7",
        "--flux-slope-a", "0.028", "--times", "1"]


def _err_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("heapflow: error: ") and "\n" not in err, err
    return err


# --- exit statuses ---------------------------------------------------------------------


def test_exit_0_on_success_and_the_statuses_are_in_the_help(capsys):
    assert main(["model", *FIG3, "--width", "0.69 m"]) == 0
    capsys.readouterr()
    assert main(["--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for part in ("0 success", "1 a run or analysis that failed", "2 a usage or input error",
                 "130 interrupted"):
        assert part in text, part
    for cmd in ("simulate", "demo"):
        assert main([cmd, "--help"]) == 0
        assert "130 interrupted" in " ".join(capsys.readouterr().out.split()), cmd


def test_exit_1_when_an_analysis_fails(capsys):
    # the shipped run over a 1 s window is not steady (one third 20 % off): status 1
    assert main(["steady", str(shipped_run()), "--window", "1 s"]) == 1
    assert "NOT steady" in capsys.readouterr().out


def test_exit_1_when_a_run_fails(monkeypatch, tmp_path, capsys):
    from heapflow import workflows

    def failing(*a, **k):
        raise workflows.RunFailed("live DEM check: inserted 0.5 of the scheduled volume")

    monkeypatch.setattr(workflows.demo, "run_quick_demo", failing)
    assert main(["demo", "--quick", "-o", str(tmp_path / "q")]) == 1
    assert "inserted 0.5" in _err_line(capsys)


def test_exit_2_on_usage_and_input_errors(tmp_path, capsys):
    assert main(["model", "--no-such-option"]) == 2
    assert "no-such-option" in capsys.readouterr().err
    assert main(["simulate", str(tmp_path / "missing.toml"), "-o", str(tmp_path / "r")]) == 2
    assert "config file not found" in _err_line(capsys)


def test_exit_130_when_interrupted(monkeypatch, tmp_path, capsys):
    from heapflow import workflows
    from heapflow.heap import RunInterrupted

    def interrupted(*a, **k):
        raise RunInterrupted(f"interrupted by SIGINT; checkpoint written, continue with "
                             f"heapflow simulate CONFIG -o {tmp_path} --resume")

    monkeypatch.setattr(workflows, "simulate", interrupted)
    conf = packaged_config("live_check.toml")
    assert main(["simulate", str(conf), "-o", str(tmp_path / "r")]) == 130
    assert "--resume" in _err_line(capsys)

    def ctrl_c(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(workflows, "simulate", ctrl_c)
    assert main(["simulate", str(conf), "-o", str(tmp_path / "r")]) == 130


# --- messages --------------------------------------------------------------------------


def test_a_mistyped_key_is_named_first_with_did_you_mean(tmp_path, capsys):
    cfg = tiny_heap_config()
    cfg["feed"] = {k: v for k, v in cfg["feed"].items() if k != "q1"} | {"q_1": 11e-4}
    conf = tmp_path / "typo.toml"
    conf.write_bytes(tomli_w.dumps(cfg).encode())
    assert main(["simulate", str(conf), "-o", str(tmp_path / "r")]) == 2
    err = _err_line(capsys)
    # the unknown key comes first, not the "missing" q1 it was meant to be
    assert "feed.q_1: unknown key (did you mean 'q1'?)" in err
    assert err.index("q_1") < (err.index("missing") if "missing" in err else len(err))
    assert not (tmp_path / "r").exists()
    cfg = tiny_heap_config(run={"thread": 2})
    conf.write_bytes(tomli_w.dumps(cfg).encode())
    assert main(["simulate", str(conf), "-o", str(tmp_path / "r")]) == 2
    assert "run.thread: unknown key (did you mean 'threads'?)" in _err_line(capsys)


def test_an_implausible_width_is_a_warning_with_its_unit(capsys):
    assert main(["model", *FIG3, "--width", "69"]) == 0
    err = capsys.readouterr().err
    assert "heapflow: warning: --width = 69 m is above the plausible range" in err
    assert "metres" in err and '"69 cm"' in err
    assert main(["model", *FIG3, "--width", "69 cm"]) == 0
    assert "warning" not in capsys.readouterr().err


@pytest.mark.parametrize("over,text", [
    ({"geometry": {"width": 69.0}}, "geometry.width = 69 m is above"),
    ({"geometry": {"width": 0.015, "feed_zone_width": 0.005}},
     "geometry.width = 0.015 m is below"),
    ({"particles": {"diameter": 0.06}}, "particles.diameter = 0.06 m is above"),
])
def test_implausible_heap_values_are_warned_about(over, text):
    from heapflow.heap.config import HeapRunConfig, heap_config_warnings

    cfg = HeapRunConfig.model_validate(tiny_heap_config(**over))
    lines = heap_config_warnings(cfg)
    assert any(text in ln for ln in lines), lines
    assert heap_config_warnings(HeapRunConfig.model_validate(tiny_heap_config())) == []


def test_an_implausible_feed_rate_is_warned_about_in_square_metres_per_second():
    from heapflow.heap.config import plausibility_warnings

    (line,) = plausibility_warnings(flux=("--q1", 0.11))
    assert "0.11 m^2/s is above" in line and "square metres per second" in line
    assert plausibility_warnings(flux=("--q1", 11e-4)) == []


def test_resume_on_a_missing_folder_is_an_error(tmp_path, capsys):
    conf = packaged_config("live_check.toml")
    missing = tmp_path / "nothing_here"
    assert main(["simulate", str(conf), "-o", str(missing), "--resume"]) == 2
    err = _err_line(capsys)
    assert "--resume" in err and "does not exist" in err
    assert main(["demo", str(conf), "-o", str(missing), "--resume"]) == 2
    assert "does not exist" in _err_line(capsys)
    assert not missing.exists()


def test_steady_names_the_real_cause(tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(shipped_run(), run)
    # an explicit window too short for three 0.05 s samples: the error names --window
    assert main(["steady", str(run), "--window", "0.1 s"]) == 2
    err = _err_line(capsys)
    assert "--window 0.1 s" in err and "sampling.window = 0.05 s" in err
    assert "recorded for 1.975 s" in err
    # no --window: the error names the run's own setting, not an option never given
    text = (run / "config.toml").read_text().replace("steady_window = 1.0",
                                                     "steady_window = 0.1")
    (run / "config.toml").write_text(text)
    assert main(["steady", str(run)]) == 2
    err = _err_line(capsys)
    assert "preparation.steady_window = 0.1 s (no --window given)" in err


def test_surface_on_a_fields_file_or_a_run_names_the_cause(tmp_path, capsys):
    nc = tmp_path / "fields.nc"
    nc.write_bytes(b"CDF\x01")
    assert main(["surface", str(nc), "-o", str(tmp_path / "s.nc")]) == 2
    err = _err_line(capsys)
    assert "a netCDF fields file, not a video" in err and "heapflow fit" in err
    assert main(["surface", str(shipped_run()), "-o", str(tmp_path / "s.nc")]) == 2
    assert "a heapflow run, not a video" in _err_line(capsys)
    assert not (tmp_path / "s.nc").exists()


def test_a_missing_optional_dependency_is_one_line_naming_the_extra(monkeypatch, tmp_path,
                                                                    capsys):
    import sys

    from heapflow.video import pipeline

    def render(*a, **k):
        import imageio  # noqa: F401  (blocked below: as if the video extra were missing)

    monkeypatch.setitem(sys.modules, "imageio", None)
    monkeypatch.setattr(pipeline, "render_movie", render)
    assert main(["render", str(shipped_run()), "-o", str(tmp_path / "m.mp4")]) == 2
    err = _err_line(capsys)
    assert "'imageio'" in err and 'pip install "heapflow[video]"' in err


def test_an_unrelated_missing_module_is_not_disguised(monkeypatch, tmp_path):
    from heapflow.video import pipeline

    def render(*a, **k):
        raise ModuleNotFoundError("No module named 'nonexistent_xyz'", name="nonexistent_xyz")

    monkeypatch.setattr(pipeline, "render_movie", render)
    with pytest.raises(ModuleNotFoundError):
        main(["render", str(shipped_run()), "-o", str(tmp_path / "m.mp4")])


# --- CLI conventions -------------------------------------------------------------------


def _all_help(capsys) -> dict:
    from heapflow.cli import COMMAND_MODULES  # noqa: F401  (the commands are registered)

    out = {}
    for cmd in (["demo"], ["model"], ["analyze"], ["fit"], ["figures"], ["surface"],
                ["render"], ["simulate"], ["export"], ["steady"], ["lammps-deck"],
                ["lammps-check"], ["bench", "engine"]):
        assert main([*cmd, "--help"]) == 0
        out[" ".join(cmd)] = capsys.readouterr().out
    return out


def test_help_has_no_bool_markers_and_one_spelling(capsys):
    helps = _all_help(capsys)
    for cmd, text in helps.items():
        assert "<bool>" not in text, cmd
        assert "--progress" not in text, cmd  # --quiet everywhere
    model = helps["model"]
    for new in ("--alpha-1", "--alpha-w", "--flux-slope-a", "--flux-slope-b"):
        assert new in model
    for old in ("--alpha1 ", "--A ", "--B "):
        assert old not in model


def test_threads_mean_the_same_in_demo_and_simulate(capsys):
    from heapflow.commands import THREADS_HELP

    helps = _all_help(capsys)
    words = THREADS_HELP.split()[:4]
    for cmd in ("demo", "simulate"):
        assert " ".join(words) in " ".join(helps[cmd].replace("│", " ").split()), cmd


def test_old_spellings_still_work(capsys):
    new = ["--q1", "11 cm^2/s", "--q2", "35 cm^2/s", "--width", "0.69 m", "--alpha-1",
           "27.9", "--alpha-w", "29.7", "--flux-slope-a", "0.028", "--flux-slope-b", "-0.015",
           "--times", "1", "--json"]
    old = [a.replace("--alpha-1", "--alpha1").replace("--flux-slope-a", "--A")
           .replace("--flux-slope-b", "--B") for a in new]
    assert main(["model", *new]) == 0
    a = json.loads(capsys.readouterr().out)
    assert main(["model", *old]) == 0
    assert json.loads(capsys.readouterr().out) == a
    assert main(["model", *new, "--alpha1", "30"]) == 2  # both spellings, two values
    assert "--alpha-1" in _err_line(capsys)


def test_json_outputs_carry_units_on_stdout_and_text_on_stderr(tmp_path, capsys):
    assert main(["model", *FIG3, "--width", "0.69 m", "--json"]) == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert out["C"]["unit"] == "m^2/s" and out["C"]["value"] > 0
    assert "C = " in cap.err
    assert main(["steady", str(shipped_run()), "--window", "2 s", "--json"]) == 0
    cap = capsys.readouterr()
    rec = json.loads(cap.out)
    assert rec["v_mean"]["unit"] == "m/s" and rec["window"] == {"value": 2.0, "unit": "s"}
    assert "steady-state check" in cap.err
    nc = tmp_path / "f.nc"
    assert main(["analyze", str(shipped_run()), "-o", str(nc), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["fit", str(nc), "--json"]) == 0
    fit = json.loads(capsys.readouterr().out)
    for key, unit in (("A", "m^2/s"), ("C", "m^2/s"), ("a_1", "deg"), ("q1", "m^2/s"),
                      ("width", "m"), ("exponent", "1")):
        assert fit[key]["unit"] == unit and isinstance(fit[key]["value"], float), key


def test_the_fit_table_fits_80_columns_and_flags_meaningless_values(tmp_path, capsys):
    from heapflow.analysis.fits import fit_all
    from heapflow.analysis.pipeline import analyze_run
    from heapflow.report.tables import fit_json, fit_table

    nc = tmp_path / "f.nc"
    assert main(["analyze", str(shipped_run()), "-o", str(nc), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["fit", str(nc)]) == 0
    text = capsys.readouterr().out
    assert max(len(line) for line in text.splitlines()) <= 80
    assert "!" not in text  # nothing meaningless in the real 30 cm run
    fit = fit_all(analyze_run(shipped_run()))
    fit["C_eq2"]["value"] = -0.11  # what a 10 cm heap gave (alpha_w < alpha_1)
    fit["C"]["value"] = float("nan")
    fit["C"]["method"] = "only 0 times with the front inside the heap"
    table = fit_table(fit)
    assert max(len(line) for line in table.splitlines()) <= 80
    row = next(line for line in table.splitlines() if line.startswith("C, Eq. 2"))
    assert row.rstrip().endswith("!2")
    flat = " ".join(table.split())
    assert "!2 C, Eq. 2: meaningless: Eq. 2 needs alpha_w > alpha_1" in flat
    assert "!1 C: not measured: only 0 times with the front inside the heap" in flat
    assert "meaningless" in fit_json(fit)["C_eq2"]["flag"]


def test_simulate_warns_about_an_implausible_config_before_it_starts(tmp_path, capsys,
                                                                     monkeypatch):
    from heapflow import workflows

    monkeypatch.setattr(workflows.plans, "calibrate", lambda threads=None, n=2000: 1e7)
    conf = tmp_path / "w69.toml"
    conf.write_bytes(tomli_w.dumps(tiny_heap_config(geometry={"width": 69.0})).encode())
    assert main(["simulate", str(conf), "--dry-run"]) == 0
    cap = capsys.readouterr()
    assert "heapflow: warning: geometry.width = 69 m is above the plausible range" in cap.err
    assert "plan of w69.toml" in cap.out


def test_steady_prints_within_80_columns(capsys):
    assert main(["steady", str(shipped_run()), "--window", "2 s"]) == 0
    out = capsys.readouterr().out
    assert "rise velocity per third" in out and ": ok" in out
    assert max(len(line) for line in out.splitlines()) <= 80

"""What a user without a GPU (or without numba-cuda) sees from the CUDA engine: one line
naming the reason and the fix, exit status 2, nothing written."""

import os
import subprocess
import sys

import pytest


def test_missing_numba_cuda_names_the_extra(monkeypatch):
    import builtins

    from heapflow.dem import cuda_simulation

    real_import = builtins.__import__

    def no_cuda(name, globals=None, locals=None, fromlist=(), level=0):
        if name == "numba" and fromlist and "cuda" in fromlist:
            raise ImportError("No module named 'numba.cuda'")
        return real_import(name, globals, locals, fromlist, level)

    monkeypatch.setattr(builtins, "__import__", no_cuda)
    ok, why = cuda_simulation.cuda_available()
    assert not ok and 'pip install "heapflow[cuda]"' in why


@pytest.mark.skipif(sys.platform != "linux", reason="the check below assumes no GPU driver")
def test_engine_cuda_without_a_gpu_is_a_one_line_usage_error(tmp_path):
    """With the simulator off and no driver, `simulate --engine cuda` and `bench engine
    --engine cuda` say so in one line, exit 2 and write no run directory."""
    env = dict(os.environ, NUMBA_ENABLE_CUDASIM="0")
    probe = subprocess.run([sys.executable, "-c", "from numba import cuda; "
                            "print(cuda.is_available())"], env=env, capture_output=True,
                           text=True)  # fmt: skip
    if probe.stdout.strip() == "True":
        pytest.skip("this machine has a CUDA GPU")
    import tomli_w

    from conftest import tiny_heap_config

    cfg = tmp_path / "c.toml"
    cfg.write_text(tomli_w.dumps(tiny_heap_config()))
    run = tmp_path / "run"
    for args in (["simulate", str(cfg), "--engine", "cuda", "-o", str(run), "--quiet"],
                 ["bench", "engine", "--engine", "cuda", "--n", "100", "--steps", "5"]):
        r = subprocess.run([sys.executable, "-m", "heapflow.cli", *args], env=env,
                           capture_output=True, text=True)  # fmt: skip
        assert r.returncode == 2, (args, r.stdout, r.stderr)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and "--engine cuda" in lines[0] and "GPU" in lines[0], lines
        assert "Traceback" not in r.stderr
    assert not run.exists()

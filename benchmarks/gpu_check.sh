#!/usr/bin/env bash
# The GPU engine's check on one CUDA GPU, in one go (about 8 minutes at most): the engine
# tests on the real device, the CPU-vs-GPU comparison, the throughput table against N, and
# a short developed-flow window of the paper-scale heap (W = 0.69 m) with wall seconds per
# simulated second. Everything it prints also goes to $OUT (default: ./gpu_check_out).
#
#   bash benchmarks/gpu_check.sh            # after: pip install -e ".[dev,cuda]" "numba-cuda[cu12]"
#
# Each part has its own time limit, so a slow part cannot take the others' time.
set -uo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-gpu_check_out}
mkdir -p "$OUT"
export NUMBA_ENABLE_CUDASIM=0 MPLBACKEND=Agg
exec > >(tee "$OUT/gpu_check.log") 2>&1

echo "== device"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
python3 - <<'EOF' || { echo "no usable CUDA device: stopping"; exit 1; }
from heapflow.dem.cuda_simulation import cuda_available
ok, why = cuda_available()
print("cuda available:", ok, why)
raise SystemExit(0 if ok else 1)
EOF

echo "== 1. engine tests on the GPU (both engines' validation set, CPU-vs-GPU comparisons)"
timeout 150 python3 -m pytest -q -p no:cacheprovider -m "slow or not slow" -k "cuda" \
  tests/test_cuda_engine.py tests/test_dem_collisions.py tests/test_dem_oblique.py \
  tests/test_dem_incline.py tests/test_dem_conservation.py tests/test_dem_api.py \
  --deselect tests/test_cuda_engine.py::test_heap_run_on_cuda_is_read_by_analyze
echo "tests rc=$?"

echo "== 2. throughput against N (particle-steps/s, bytes per particle; CPU comparison at 1e4)"
timeout 60 heapflow bench engine --engine cuda --n 10000 --steps 400 --compare cpu --threads 16 \
  --json | tee "$OUT/bench_1e4.json"
for n in 100000 1000000 4000000; do
  timeout 75 heapflow bench engine --engine cuda --n "$n" --steps 400 --prep-steps 2000 --json \
    | tee "$OUT/bench_$n.json" || echo "n=$n: did not finish in its time limit (or out of memory)"
done

echo "== 3. paper-scale heap (W = 0.69 m): build, relax, 0.25 s at q1, 0.1 s after the change"
python3 - "$OUT" <<'EOF'
import sys, tomllib, tomli_w
with open("examples/heap_paper.toml", "rb") as f:
    cfg = tomllib.load(f)
cfg["preparation"]["duration"] = "0.25 s"
cfg["preparation"]["steady_window"] = "0.1 s"
cfg["run"]["duration"] = "0.1 s"
cfg["run"]["checkpoint_interval"] = "100 min"
cfg["sampling"]["snapshot_interval"] = "0.35 s"
with open(f"{sys.argv[1]}/paper_short.toml", "w") as f:
    f.write(tomli_w.dumps(cfg))
EOF
start=$(date +%s)
timeout 200 heapflow simulate "$OUT/paper_short.toml" --engine cuda -o "$OUT/paper" --overwrite \
  --quiet
echo "simulate rc=$? wall $(( $(date +%s) - start )) s"
python3 - "$OUT/paper/log.txt" <<'EOF'
# wall seconds per simulated second from the log's time stamps: the q1 stage (from its start
# to the checkpoint at t = 0) and the run after the change (to "done")
import re, sys
from datetime import datetime
lines = open(sys.argv[1]).read().splitlines()
def stamp(pat):
    for ln in lines:
        if re.search(pat, ln):
            return datetime.strptime(ln[:19], "%Y-%m-%d %H:%M:%S"), ln
    return None, None
t_q1, l_q1 = stamp(r"q1 stage: feeding")
t_0, _ = stamp(r"stage main, t = 0 s")
t_end, l_end = stamp(r"^.{21}done at t = ")
print(l_q1)
print(l_end)
if t_q1 and t_0:
    print(f"q1 stage: {(t_0 - t_q1).total_seconds() / 0.25:.0f} wall s per simulated s")
if t_0 and t_end:
    print(f"after the change: {(t_end - t_0).total_seconds() / 0.1:.0f} wall s per simulated s")
EOF
echo "== done: results in $OUT"

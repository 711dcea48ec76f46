# Issue #8's 64-seed target read literally: the wall time of whole `mamp train` calls (compile, training with
# checkpoint selection, evaluation, plots) of the multi_condor preset, one seed against 64 seeds in one call,
# float16 layers, cuBLAS GEMMs. seed_scaling.py's ratio is the training steps' alone.
# About 8 min on an H200 (10 on an H100), so through bg.sh:
#   MODE=start NAME=e2e W=540 bash benchmarks/device/bg.sh bash benchmarks/device/end_to_end.sh, then MODE=wait.
# SEEDS= (default "1 64"), ITER= and PRESET= for a dry run on a CPU: SEEDS="1 2" PRESET=tiny ITER=100 OUT=/tmp/o.
# Prints one line per call; the runs' metrics.json and plots go to runs/bg/e2e/ (or $OUT/e2e without bg.sh).
source benchmarks/device/_setup.sh
dir=${MAMP_BENCH_OUT:+$(dirname $MAMP_BENCH_OUT)}
dir=${dir:-$OUT}/e2e && mkdir -p $dir
export XLA_FLAGS="--xla_gpu_enable_triton_gemm=false"
for s in ${SEEDS:-1 64}; do
  start=$(date +%s.%N)
  python3 -m mamp_jax.cli train --method multi_condor --preset ${PRESET:-condor} --seeds $s --no-progress \
    --set activation_dtype=float16 --out runs/e2e/s$s ${ITER:+--iterations $ITER} > $dir/s$s.log 2>&1 || tail -5 $dir/s$s.log
  wall=$(python3 -c "import time; print(round(time.time() - $start, 1))")
  mkdir -p $dir/s$s && cp -r runs/e2e/s$s/metrics.json runs/e2e/s$s/plots $dir/s$s/ 2>/dev/null
  python3 - $s $wall $dir/s$s/metrics.json <<'PY'
import json, sys
seeds, wall, path = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
run = json.load(open(path))["run"]
print(json.dumps({"seeds": seeds, "wall_seconds": wall, "train_seconds": round(run["train_seconds"], 1),
                  "eval_seconds": round(run["eval_seconds"], 1), "write_seconds": round(run.get("write_seconds", -1), 1),
                  "job_seconds": round(run.get("job_seconds", -1), 1), "iterations": run["iterations"]}))
PY
done
echo "== done at $(date -u +%T), $SECONDS s"

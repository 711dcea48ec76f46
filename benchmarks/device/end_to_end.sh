# Issue #8's 64-seed target read literally: the wall time of whole `mamp train` calls (start-up, compile,
# training with checkpoint selection, evaluation, files, figures) of the multi_condor preset, one seed against
# 64 seeds in one call, float16 layers, cuBLAS GEMMs (benchmarks/whole_call.py). seed_scaling.py's ratio is
# the training steps' alone.
# About 10 min on an H200 (11 on an H100), so through bg.sh:
#   MODE=start NAME=e2e W=540 bash benchmarks/device/bg.sh bash benchmarks/device/end_to_end.sh, then MODE=wait.
# SEEDS= (default 1,64), ITER= and PRESET= for a dry run on a CPU: SEEDS=1,2 PRESET=tiny ITER=100 OUT=/tmp/o.
# Rows: $MAMP_BENCH_OUT (bg.sh: runs/bg/e2e/bench); the run folders with their figures: runs/bg/e2e/runs (or
# $OUT/e2e without bg.sh).
source benchmarks/device/_setup.sh
dir=${MAMP_BENCH_OUT:+$(dirname $MAMP_BENCH_OUT)/runs}
dir=${dir:-$OUT/e2e}
export XLA_FLAGS="--xla_gpu_enable_triton_gemm=false"
(cd benchmarks && python3 whole_call.py --method multi_condor --preset ${PRESET:-condor} --seeds ${SEEDS:-1,64} \
  --set activation_dtype=float16 ${ITER:+--iterations $ITER} --keep $dir 2>&1 | python3 device/rows.py seeds \
  wall_seconds train_seconds first_chunk_seconds eval_seconds latent_check_seconds write_seconds other_seconds \
  cost_vs_one_seed)
# The runs' params and loss files are large (64 seeds: 140 + 52 MB); what comes back is their figures and metrics.
find $dir -name params.msgpack -delete -o -name losses.npz -delete
echo "== done at $(date -u +%T), $SECONDS s"

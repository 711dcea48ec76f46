# Issue #8 after session 45, as one background job through bg.sh (NAME=storage), sized for one session's
# 1 800 s of device time: (1) the condor step at 256 seeds with and without cuBLAS GEMMs
# (--xla_gpu_enable_triton_gemm=false) and Config.remat="bfloat16", one after another, plus one model's step
# with and without cuBLAS (it must keep its ~633 it/s before cuBLAS can be a GPU default), and the best
# 64-seed multi_condor setting with remat=bfloat16 (issue #8's <= 3x one seed); (2) the headline end to end:
# all 30 LASA shapes x K seeds (default 3) at the full condor preset in one call, on the fastest of the four
# condor settings of (1), which is also its accuracy check against TF32's 2.97 mm / 30 of 30 / 0.12 mm.
#   MAMP_BENCH_COMMIT=<hash> MODE=start NAME=storage W=540 bash benchmarks/device/bg.sh \
#     bash benchmarks/device/storage_then_headline.sh
# then MODE=wait NAME=storage W=560 bash benchmarks/device/bg.sh at once after each call (about 22 min).
# A dry run on a CPU: SIZE=tiny CHUNK=5 SHAPES=Sshape K=1 I=20 T=300 in front.
source benchmarks/device/_setup.sh
R=$PWD/runs/bg/storage
trap 'kill -TERM $child 2>/dev/null; wait $child; exit 143' TERM
G=--xla_gpu_enable_triton_gemm=false
for flags in "" "$G"; do
  seed_step "$flags" --method condor --seeds 256 --set defer_weight_grads=off
  seed_step "$flags" --method condor --seeds 256 --set defer_weight_grads=off remat=bfloat16
done
for flags in "" "$G"; do
  echo "== $(date -u +%T) XLA_FLAGS=$flags train_step.py (one model)"
  (cd benchmarks && XLA_FLAGS="$flags" timeout ${T:-110} python3 train_step.py --preset ${SIZE:-condor} \
    --repeats 2 ${CHUNK:+--chunk $CHUNK} 2>&1 | speed_summary)
done
seed_step "$G" --method multi_condor --seeds 1,64 --set activation_dtype=bfloat16 remat=bfloat16
# The fastest condor setting of the four above, from this job's rows.
read best_dtype best_remat best_gemm < <(python3 benchmarks/device/fastest.py "$MAMP_BENCH_OUT/results.jsonl")
flags=$([ "$best_gemm" = 1 ] && echo $G)
echo "== $(date -u +%T) headline: remat=$best_remat XLA_FLAGS=$flags, ${K:-3} seeds per shape"
XLA_FLAGS="$flags" fg python3 experiments/lasa_condor.py --shapes ${SHAPES:-all} --seeds ${K:-3} \
  ${I:+--iterations $I} --set remat=$best_remat --out $R/lasa_condor_remat_${best_remat}_gemm${best_gemm}_k${K:-3}
echo "== chain done at $(date -u +%T)"

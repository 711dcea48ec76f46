# Issue #8 after session 46: float16 layers (Config.activation_dtype "float16" / "float16_hidden", with the
# dynamic loss scale) on the bandwidth-bound many-model step, as one background job through bg.sh
# (NAME=fp16), sized for one session's 1 800 s of device time. float16 moves as few bytes as bfloat16 layers
# (+38 % in session 40), with TF32's 11 significant bits (bfloat16: 8): on the CPU its gradient is as close to
# float32's as TF32-rounded matmuls (benchmarks/gradient_error.py). (1) 256 condor seeds at TF32 (this
# machine's baseline), float16, float16 with cuBLAS GEMMs and float16_hidden with cuBLAS; 1 / 64
# multi_condor seeds with float16 and cuBLAS (issue #8's <= 3x one seed); (2) the headline end to end: all 30
# LASA shapes x K seeds (default 4) at the full condor preset in one call on the fastest float16 setting of
# (1), its accuracy against TF32's 2.97 mm / 30 of 30 / 0.12 mm (session 46, remat=bfloat16: 2.98 mm).
#   MAMP_BENCH_COMMIT=<hash> MODE=start NAME=fp16 W=540 bash benchmarks/device/bg.sh \
#     bash benchmarks/device/fp16_then_headline.sh
# then MODE=wait NAME=fp16 W=560 bash benchmarks/device/bg.sh at once after each call (about 20 min).
# A dry run on a CPU: SIZE=tiny CHUNK=5 SHAPES=Sshape K=1 I=20 T=300 in front.
source benchmarks/device/_setup.sh
R=$PWD/runs/bg/fp16
trap 'kill -TERM $child 2>/dev/null; wait $child; exit 143' TERM
G=--xla_gpu_enable_triton_gemm=false
seed_step "" --method condor --seeds 256 --set defer_weight_grads=off
seed_step "" --method condor --seeds 256 --set defer_weight_grads=off activation_dtype=float16
seed_step "$G" --method condor --seeds 256 --set defer_weight_grads=off activation_dtype=float16
seed_step "$G" --method condor --seeds 256 --set defer_weight_grads=off activation_dtype=float16_hidden
seed_step "$G" --method multi_condor --seeds 1,64 --set activation_dtype=float16
read best_dtype best_remat best_gemm < <(python3 benchmarks/device/fastest.py "$MAMP_BENCH_OUT/results.jsonl" float16)
flags=$([ "$best_gemm" = 1 ] && echo $G)
echo "== $(date -u +%T) headline: activation_dtype=$best_dtype XLA_FLAGS=$flags, ${K:-4} seeds per shape"
XLA_FLAGS="$flags" fg python3 experiments/lasa_condor.py --shapes ${SHAPES:-all} --seeds ${K:-4} \
  ${I:+--iterations $I} --set activation_dtype=$best_dtype --out $R/lasa_condor_${best_dtype}_gemm${best_gemm}_k${K:-4}
echo "== chain done at $(date -u +%T)"

# Issue #8 after session 47, the order for a session with less than the full 1 800 s: (1) the headline end to
# end first, on session 47's fastest 256-seed setting (float16 layers, cuBLAS GEMMs, run_groups 1): all 30
# LASA shapes x K seeds (default 5: 150 models; session 47's 120 gave 519 trained models per H100-hour, 498
# end to end); (2) then Config.run_groups 1 / 2 / 4 at 64 multi_condor seeds against 1 seed (issue #8's
# <= 3x), and 1 / 2 at 256 condor seeds, float16 layers and cuBLAS. One background job through bg.sh:
#   MAMP_BENCH_COMMIT=<hash> MODE=start NAME=hg W=540 bash benchmarks/device/bg.sh \
#     bash benchmarks/device/headline_then_groups.sh
# then MODE=wait NAME=hg W=560 bash benchmarks/device/bg.sh at once after each call (about 25 min).
# SKIP_HEADLINE=1: the A/B alone (about 8 min; ran in session 48: 365 s; groups_then_headline.sh runs it so);
# SKIP_AB=1: the headline alone; SET= more config overrides for it (e.g. SET=align_layers=1, the unaligned layers of sessions 47-50, also in its file name). A dry run on a CPU: SIZE=tiny CHUNK=5 SHAPES=Sshape K=1 I=20 in front.
source benchmarks/device/_setup.sh
R=$PWD/runs/bg/hg
trap 'kill -TERM $child 2>/dev/null; wait $child; exit 143' TERM
G=--xla_gpu_enable_triton_gemm=false
if [ -z "$SKIP_HEADLINE" ]; then
  echo "== $(date -u +%T) headline: activation_dtype=float16 $SET XLA_FLAGS=$G, ${K:-5} seeds per shape"
  XLA_FLAGS="$G" fg python3 experiments/lasa_condor.py --shapes ${SHAPES:-all} --seeds ${K:-5} \
    ${I:+--iterations $I} --set activation_dtype=float16 $SET --out $R/lasa_condor_float16_gemm1_k${K:-5}${SET:+_${SET//[= ]/_}}
fi
[ -n "$SKIP_AB" ] && { echo "== chain done at $(date -u +%T)"; exit 0; }
seed_step "$G" --method multi_condor --seeds 1,64 --set activation_dtype=float16
T=${T:-240} seed_step "$G" --method multi_condor --seeds 64 --set activation_dtype=float16 run_groups=2
T=${T:-300} seed_step "$G" --method multi_condor --seeds 64 --set activation_dtype=float16 run_groups=4
seed_step "$G" --method condor --seeds 256 --set defer_weight_grads=off activation_dtype=float16
T=${T:-240} seed_step "$G" --method condor --seeds 256 --set defer_weight_grads=off activation_dtype=float16 run_groups=2
echo "== chain done at $(date -u +%T)"

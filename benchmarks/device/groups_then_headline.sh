# Issue #8 after session 47: Config.run_groups (the vmapped runs split into groups traced side by side in one
# loop body, independent kernel chains that the CUDA graph's concurrent regions may overlap: session 47's
# profile found the 64-seed multi_condor step a chain of ~900 dependent kernels with 3.4 of its 9.9 ms in the
# gaps between them), as one background job through bg.sh (NAME=groups), sized for one session's 1 800 s.
# (1) float16 layers + cuBLAS GEMMs: 1 and 64 multi_condor seeds, 64 with run_groups 2 and 4 (issue #8's
# <= 3x one seed); 256 condor seeds with run_groups 1 and 2. (2) The headline end to end: all 30 LASA shapes
# x K seeds (default 5: 150 models) on the fastest 256-seed setting of (1) (session 47, 120 models: 519
# trained models per H100-hour, 498 end to end).
#   MAMP_BENCH_COMMIT=<hash> MODE=start NAME=groups W=540 bash benchmarks/device/bg.sh \
#     bash benchmarks/device/groups_then_headline.sh
# then MODE=wait NAME=groups W=560 bash benchmarks/device/bg.sh at once after each call (about 25 min).
# A dry run on a CPU: SIZE=tiny CHUNK=5 SHAPES=Sshape K=1 I=20 T=300 in front.
source benchmarks/device/_setup.sh
R=$PWD/runs/bg/groups
trap 'kill -TERM $child 2>/dev/null; wait $child; exit 143' TERM
G=--xla_gpu_enable_triton_gemm=false
SKIP_HEADLINE=1 fg bash benchmarks/device/headline_then_groups.sh  # the A/B (its rows to $MAMP_BENCH_OUT)
read best_dtype best_remat best_gemm best_groups < <(python3 benchmarks/device/fastest.py \
  "$MAMP_BENCH_OUT/results.jsonl" float16 groups)
flags=$([ "$best_gemm" = 1 ] && echo $G)
echo "== $(date -u +%T) headline: activation_dtype=$best_dtype run_groups=$best_groups XLA_FLAGS=$flags, ${K:-5} seeds per shape"
XLA_FLAGS="$flags" fg python3 experiments/lasa_condor.py --shapes ${SHAPES:-all} --seeds ${K:-5} \
  ${I:+--iterations $I} --set activation_dtype=$best_dtype run_groups=$best_groups \
  --out $R/lasa_condor_${best_dtype}_groups${best_groups}_gemm${best_gemm}_k${K:-5}
echo "== chain done at $(date -u +%T)"

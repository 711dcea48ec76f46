# Issue #8's 64-seed target: multi_condor at 1 and 64 seeds (float16 layers, align_layers=8, the default) under
# several XLA flag sets, one seed_scaling.py call each (about 35 s), to see which of XLA's GPU options moves the
# 64-seed cost_vs_one_seed. VARIANTS= picks and orders them (default: all, in the order below).
#   triton      XLA's own Triton GEMMs instead of cuBLAS
#   concurrent  cuBLAS; CUDA graphs with concurrent regions (mamp's default flags already set it, so this is
#               plain cuBLAS: session 53 ran it as the cuBLAS baseline)
#   nographs    cuBLAS; CUDA graphs off (every kernel launched from the host)
#   while_legacy cuBLAS (not cuBLASLt) and the whole scan as one CUDA graph
#   lhs         cuBLAS; the latency-hiding scheduler
# About 3 min:   MAMP_BENCH_COMMIT=<hash> bash benchmarks/device/xla_flags.sh
# Rows: $OUT/bench/results.jsonl. A dry run on a CPU: SIZE=tiny CHUNK=5 OUT=/tmp/o VARIANTS=nographs.
source benchmarks/device/_setup.sh
mkdir -p $OUT/bench && export MAMP_BENCH_OUT=$OUT/bench
G=--xla_gpu_enable_triton_gemm=false
ARGS="--method multi_condor --seeds 1,64 --set activation_dtype=float16 align_layers=8"
for variant in ${VARIANTS:-triton concurrent nographs while_legacy lhs}; do
  case $variant in
    triton) seed_step "" $ARGS ;;
    concurrent) seed_step "$G --xla_gpu_graph_enable_concurrent_region=true" $ARGS ;;
    nographs) seed_step "$G --xla_gpu_enable_command_buffer=" $ARGS ;;
    while_legacy) seed_step "$G $CB --xla_gpu_enable_cublaslt=false" $ARGS ;;
    lhs) seed_step "$G --xla_gpu_enable_latency_hiding_scheduler=true" $ARGS ;;
    *) echo "unknown variant $variant" && exit 2 ;;
  esac
done
echo "== done at $(date -u +%T), $SECONDS s"

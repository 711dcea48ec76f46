# Issue #8, after session 45: two levers on the bandwidth-bound many-model step, each A/B on one machine.
# (1) XLA's cuBLAS GEMMs (--xla_gpu_enable_triton_gemm=false: +16 % at 64 multi_condor seeds with bf16 layers
# in session 45) at TF32, the default precision, where it is not yet compared on one machine; (2)
# Config.remat="bfloat16" (every stored activation kept in bfloat16, forward pass float32: half the traffic
# between the passes). For each: 256 condor seeds (tape off) and 1 / 64 multi_condor seeds, with and without
# the option, one after another; rows go to benchmarks/results.jsonl (or MAMP_BENCH_OUT), copied to $OUT after
# each run. About 9 min; PARTS="gemm storage" to choose, T= seconds per run (default 110); SIZE=tiny CHUNK=5
# for a dry run of the script on a CPU.
#   MAMP_BENCH_COMMIT=<hash> bash benchmarks/device/storage_gemm.sh
source benchmarks/device/_setup.sh
cd benchmarks
G=--xla_gpu_enable_triton_gemm=false
run() {  # run "XLA flags" seed_scaling args...
  local flags=$1; shift
  echo "== XLA_FLAGS=$flags seed_scaling.py $*"
  XLA_FLAGS="$flags" timeout ${T:-110} python3 seed_scaling.py --size ${SIZE:-condor} ${CHUNK:+--chunk $CHUNK} "$@" \
    2>&1 | speed_summary
  cp ${MAMP_BENCH_OUT:-.}/{results.jsonl,RESULTS.md} $OUT/
}
for part in ${PARTS:-gemm storage}; do
  case $part in
    gemm)
      for flags in "" "$G"; do
        run "$flags" --method condor --seeds 256 --set defer_weight_grads=off
        run "$flags" --method multi_condor --seeds 1,64
      done ;;
    storage)
      for flags in "" "$G"; do
        run "$flags" --method condor --seeds 256 --set defer_weight_grads=off remat=bfloat16
        run "$flags" --method multi_condor --seeds 1,64 --set remat=bfloat16
      done
      # With bf16 layers most stored activations are bf16 already; this rounds the rest (LayerNorm statistics,
      # Euler states, the latent field's values), on the best 64-seed setting so far (4.34x one seed).
      run "$G" --method multi_condor --seeds 1,64 --set activation_dtype=bfloat16 remat=bfloat16 ;;
  esac
done 2>&1 | tee $OUT/storage_gemm.txt
echo "storage_gemm done at $SECONDS s"

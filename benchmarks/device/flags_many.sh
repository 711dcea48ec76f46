# Issue #8's 64-seed target (<= 3x one seed): XLA options on the many-model step, which is bound by memory
# traffic (session 38/40: each LayerNorm is a reduction, an rsqrt and a normalisation kernel, each reading
# the 64 x 250 x 300 activations again), where session 39 tried them on the latency-bound one-model step
# only. 64 multi_condor seeds with bfloat16 layers (the best measured: 5 727 model-it/s, 5.06x one seed),
# each option on top of mamp's GPU default (concurrent CUDA-graph regions), one after another on one
# machine; rows go to benchmarks/results.jsonl (copied to $OUT) with their xla_flags. An option this XLA
# does not know ends its run at once ("Unknown flag"), which the log shows. About 40 s a flag set.
#   bash benchmarks/device/flags_many.sh            (FLAG_SET="..." to run chosen sets, ONE=1: also 1 seed)
source benchmarks/device/_setup.sh
BL="--xla_gpu_experimental_enable_fusion_block_level_rewriter=true"
HP="--xla_gpu_experimental_enable_triton_heroless_priority_fusion=true"
sets=("" "$BL" "$HP" "$BL $HP" "--xla_gpu_experimental_enable_fusion_autotuner=true"
      "--xla_gpu_enable_triton_gemm=false" "--xla_gpu_enable_cudnn_layer_norm=true")
[ -z "$FLAG_SET" ] || sets=("$FLAG_SET")
cd benchmarks
for flags in "${sets[@]}"; do
  echo "== XLA_FLAGS=$flags"
  XLA_FLAGS="$flags" timeout 150 python3 seed_scaling.py --method multi_condor --seeds ${ONE:+1,}64 \
      --set activation_dtype=bfloat16 2>&1 | speed_summary
  cp ${MAMP_BENCH_OUT:-.}/{results.jsonl,RESULTS.md} $OUT/
done 2>&1 | tee $OUT/flags.txt
echo "flags done at $SECONDS s"

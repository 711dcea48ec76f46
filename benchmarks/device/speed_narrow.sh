# Issue #2: training speed of the condor preset (1 seed) with the 2-4-wide tapped layers as elementwise
# sums (--narrow 1, the default) and as matmuls (--narrow 0; NARROWS=1 skips them), each at the default precision
# (TF32) and at bfloat16, one after another on the same machine. SPEED_GPU=H100: only where the GPU's name contains that
# (issue #2's target is an H100's), so a call may chain it with other scripts whatever card it gets, e.g.
#   SPEED_GPU=H100 bash benchmarks/device/speed_narrow.sh; G=3,2 T=380 bash benchmarks/device/table1_long.sh
source benchmarks/device/_setup.sh
if [ -n "$SPEED_GPU" ] && ! nvidia-smi --query-gpu=name --format=csv,noheader | grep -q "$SPEED_GPU"; then
  echo "not a $SPEED_GPU: speed skipped"; exit 0
fi
for narrow in ${NARROWS:-1 0}; do
  for opts in "" "matmul_precision=bfloat16"; do
    python3 benchmarks/train_step.py --narrow $narrow --set $opts | tr -d '\n' | sed 's/  */ /g'; echo
  done
done 2>&1 | grep -E "iterations_per_second|Error" | tee $OUT/speed.txt
# Those ran with mamp's GPU XLA default (concurrent CUDA-graph regions, mamp_jax.xla_options, 633 against
# 408 it/s in session 39); this one without it, as XLA's own baseline. The options below then come on top
# of the default (MAMP_JAX_XLA_DEFAULTS=0 in front of the script: on top of XLA's own settings).
MAMP_JAX_XLA_DEFAULTS=0 python3 benchmarks/train_step.py | tr -d '\n' | sed 's/  */ /g' \
  | grep -oE '"model_iterations_per_second": [0-9.]+' | sed 's/^/without the GPU default: /' | tee -a $OUT/speed.txt
# Then XLA options that could merge the step's kernels (narrow layers, default precision), each alone:
# concurrent CUDA-graph regions over the whole scan (the imitation and stability passes are independent),
# Triton block-level fusions of LayerNorm, cuDNN GEMM fusions, the generic Triton GEMM emitter, cuDNN
# LayerNorm. A flag this XLA does not know ends its run at once ("Unknown flag"), which the log shows.
# FLAGS=0 skips this part (about 25 s a flag set).
CB="--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,WHILE,CONDITIONAL --xla_gpu_graph_min_graph_size=1"
# First, from the H100's optimized HLO of the 1-seed step (session 38: 747 kernels per iteration, every
# 250x300x300 matmul a Triton GEMM split 4 ways along K=300 padded to 304, its partial sums added by the
# next kernel, and each LayerNorm 3 kernels: reduce, rsqrt, normalise): split-K off, cuBLAS instead of
# Triton GEMMs, Triton block-level fusions of the LayerNorm rows (alone and with split-K off), Triton
# fusions first in XLA's priority fusion, and autotuning between the native and Triton fusion emitters.
# (jaxlib 0.10 knows these names; its xla_gpu_enable_split_k_autotuning is gone, force_split_k=1 replaces it.)
SK="--xla_gpu_experimental_force_split_k=1"
BL="--xla_gpu_experimental_enable_fusion_block_level_rewriter=true"
[ "${FLAGS:-1}" = 0 ] || for flags in "$SK" "--xla_gpu_enable_triton_gemm=false" "$BL" "$SK $BL" \
    "--xla_gpu_experimental_enable_triton_heroless_priority_fusion=true" \
    "--xla_gpu_experimental_enable_fusion_autotuner=true" \
    "$CB --xla_gpu_graph_enable_concurrent_region=true" "--xla_gpu_cudnn_gemm_fusion_level=2" \
    "--xla_gpu_unsupported_enable_generic_triton_emitter_for_gemms=true" "--xla_gpu_enable_cudnn_layer_norm=true"; do
  for seeds in ${FLAG_SEEDS:-1}; do  # FLAG_SEEDS="1 64": also the vmapped program (about 50 s a flag set)
    echo "== seeds $seeds XLA_FLAGS=$flags"
    XLA_FLAGS="$flags" timeout 100 python3 benchmarks/train_step.py --repeats 2 --seeds $seeds \
        --chunk $([ "$seeds" = 1 ] && echo 500 || echo 100) 2>&1 | tr -d '\n' | sed 's/  */ /g' \
      | grep -oE '"model_iterations_per_second": [0-9.]+|[A-Za-z]*(Error|rror|nknown)[^"]{0,160}' | head -2
  done
done 2>&1 | tee -a $OUT/speed.txt
cp benchmarks/results.jsonl $OUT/results.jsonl
echo "speed done at $SECONDS s"

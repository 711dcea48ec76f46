# Issue #8's 64 multi_condor seeds at <= 3x one seed: where the time of the 1- and 64-seed steps goes on the
# GPU (kernel profiles, benchmarks/profile_step.py), with float16 layers and cuBLAS GEMMs (session 47: 4.63x)
# and 64 seeds at TF32 for comparison. One call, about 4 min:
#   MAMP_BENCH_COMMIT=<hash> bash benchmarks/device/profile_mc.sh
# PROFILES= picks and orders them: fp16_s1 fp16_s64 tf32_s64 (the default) and fp16_s64_g2 (the 64 seeds as
# Config.run_groups=2, two kernel chains in one loop body).
# Rows: $OUT/bench/results.jsonl; the printed JSON: $OUT/profile_*.json. A dry run on a CPU: SIZE=tiny OUT=/tmp/o.
source benchmarks/device/_setup.sh
mkdir -p $OUT/bench && export MAMP_BENCH_OUT=$OUT/bench
G=--xla_gpu_enable_triton_gemm=false
for tag in ${PROFILES:-fp16_s1 fp16_s64 tf32_s64}; do
  case $tag in
    fp16_s1) prof $tag "$G" 1 --set activation_dtype=float16 ;;
    fp16_s64) prof $tag "$G" 64 --set activation_dtype=float16 ;;
    fp16_s64_g2) T=${T:-240} prof $tag "$G" 64 --set activation_dtype=float16 run_groups=2 ;;
    tf32_s64) prof $tag "" 64 ;;
    *) echo "unknown profile $tag" && exit 2 ;;
  esac
done
pack_profiles
echo "== done at $(date -u +%T), $SECONDS s"

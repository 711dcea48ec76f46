# Issue #8's 64-seed target: session 49's kernel profile of the 64-seed float16 step spent about a quarter of
# its kernel time (1.3 of 4.9 ms; session 47 on an H100: 1.3 of 6.5 ms, where TF32 had no such kernels) in
# `loop_pad_fusion` kernels, which XLA adds around float16 GEMMs whose dimensions are not multiples of 8 (the
# condor preset: width 300, 250 states per batch). Config.align_layers=8 pads once per network call instead.
# multi_condor at 1 and 64 seeds, float16 layers, cuBLAS: the preset; align_layers=8; the shapes made
# multiples of 8 by hand (hidden = latent_dim = 304, 256 states: no pads at all, an upper bound); then the
# 64-seed kernel profile with align_layers=8, and 256 condor seeds (the headline's batch) without and with it.
# "graphs": kernel profiles of the preset at 1 and 64 seeds with CUDA graphs on (profile_step.py --graphs):
# the idle gaps between kernels as the timed runs have them (sessions 47-49's profiles, graphs off, summed
# 6.5 ms of kernels in a 9.85 ms H100 step at 64 seeds, 2.4 ms in 2.1 ms at 1 seed).
# About 10 min:   MAMP_BENCH_COMMIT=<hash> bash benchmarks/device/pad_width.sh
# Config.align_layers is 8 by default since session 51, so the unaligned parts pass align_layers=1.
# Not in the default list: graphs_while, align_layers=8 with the whole scan in one CUDA graph; cublas_legacy,
# align_layers=8 with the GEMMs through cuBLAS rather than cuBLASLt; each with a --graphs profile at 64 seeds;
# fold_bias, align_layers=8 without and with Config.fold_bias (bias gradients from the GEMMs); lean, the
# defaults without and with Config.lean_norm_gelu (about 5 min; its "auto" default is on for up to 16 models
# per GPU, so the other parts' calls of 1-16 seeds take the lean backward pass); lean_small, lean off
# and on at 1, 4 and 16 multi_condor seeds and one condor seed (about 5 min).
# PARTS= picks and orders them (default: preset aligned graphs by_hand profile condor256; also aligned_triton:
# align_layers=8 with XLA's Triton GEMMs, which fuse the LayerNorm/GELU work into the GEMMs at TF32).
# Rows: $OUT/bench/results.jsonl. A dry run on a CPU: SIZE=tiny CHUNK=5 OUT=/tmp/o PARTS="preset aligned".
source benchmarks/device/_setup.sh
mkdir -p $OUT/bench && export MAMP_BENCH_OUT=$OUT/bench
G=--xla_gpu_enable_triton_gemm=false
F="activation_dtype=float16"
LEGACY="$G --xla_gpu_enable_cublaslt=false" WHILE="$G $CB"
for part in ${PARTS:-preset aligned graphs by_hand profile condor256}; do
  case $part in
    preset) seed_step "$G" --method multi_condor --seeds 1,64 --set $F align_layers=1 ;;
    aligned) T=${T:-150} seed_step "$G" --method multi_condor --seeds 1,64 --set $F align_layers=8 ;;
    aligned_triton) T=${T:-150} seed_step "" --method multi_condor --seeds 1,64 --set $F align_layers=8 ;;
    by_hand) T=${T:-150} seed_step "$G" --method multi_condor --seeds 1,64 --set $F align_layers=1 hidden=304 latent_dim=304 batch_size=256 ;;
    profile) prof aligned "$G" 64 --set $F align_layers=8 ;;
    graphs)
      prof graphs64 "$G" 64 --graphs --set $F align_layers=1
      prof graphs1 "$G" 1 --graphs --set $F align_layers=1 ;;
    cublas_legacy)  # GEMMs through cuBLAS instead of cuBLASLt (the preset's 257 __cublas$lt$matmul calls)
      seed_step "$LEGACY" --method multi_condor --seeds 1,64 --set $F align_layers=8
      prof graphs_legacy64 "$LEGACY" 64 --graphs --set $F align_layers=8 ;;
    graphs_while)  # the whole scan in one CUDA graph (WHILE, CONDITIONAL commands), aligned layers
      T=${T:-150} seed_step "$WHILE" --method multi_condor --seeds 1,64 --set $F align_layers=8
      prof graphs_while64 "$WHILE" 64 --graphs --set $F align_layers=8 ;;
    fold_bias)  # align_layers=8 without and with the biases folded into the kernels (Config.fold_bias), then
      # the folded step's profile at 64 seeds
      T=${T:-150} seed_step "$G" --method multi_condor --seeds 1,64 --set $F align_layers=8 fold_bias=false
      T=${T:-150} seed_step "$G" --method multi_condor --seeds 1,64 --set $F align_layers=8 fold_bias=true
      prof fold64 "$G" 64 --graphs --set $F align_layers=8 fold_bias=true ;;
    lean)  # align_layers=8 (biases folded) without and with Config.lean_norm_gelu (GELU(LayerNorm) with a
      # backward pass that keeps only its input), the lean step's profile at 64 seeds, and 256 condor seeds
      T=${T:-150} seed_step "$G" --method multi_condor --seeds 1,64 --set $F align_layers=8 lean_norm_gelu=off
      T=${T:-150} seed_step "$G" --method multi_condor --seeds 1,64 --set $F align_layers=8 lean_norm_gelu=on
      prof lean64 "$G" 64 --graphs --set $F align_layers=8 lean_norm_gelu=on
      seed_step "$G" --method condor --seeds 256 --set defer_weight_grads=off $F align_layers=8 lean_norm_gelu=on ;;
    lean_small)  # where "auto" should stop: 1, 4 and 16 multi_condor seeds and one condor seed, lean off / on
      T=${T:-150} seed_step "$G" --method multi_condor --seeds 1,4,16 --set $F lean_norm_gelu=off
      T=${T:-150} seed_step "$G" --method multi_condor --seeds 1,4,16 --set $F lean_norm_gelu=on
      seed_step "$G" --method condor --seeds 1 --set $F lean_norm_gelu=off
      seed_step "$G" --method condor --seeds 1 --set $F lean_norm_gelu=on ;;
    condor256)
      seed_step "$G" --method condor --seeds 256 --set defer_weight_grads=off $F align_layers=1
      seed_step "$G" --method condor --seeds 256 --set defer_weight_grads=off $F align_layers=8 ;;
    *) echo "unknown part $part" && exit 2 ;;
  esac
done
pack_profiles
echo "== done at $(date -u +%T), $SECONDS s"

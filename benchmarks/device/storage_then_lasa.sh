# Issue #8 after session 45, as one background job through bg.sh (NAME=storage): storage_gemm.sh (cuBLAS GEMMs
# at TF32 and Config.remat="bfloat16", each A/B), then the 30 LASA shapes at the full condor preset with
# remat=bfloat16 (its accuracy against TF32's 2.97 mm, 30 / 30, 0.12 mm), so that no device time is idle:
#   MODE=start NAME=storage W=540 bash benchmarks/device/bg.sh bash benchmarks/device/storage_then_lasa.sh
# then MODE=wait NAME=storage W=560 bash benchmarks/device/bg.sh at once after each call (about 14 min in all).
# A dry run on a CPU: SIZE=tiny CHUNK=5 SHAPES=Sshape I=20 in front (storage_gemm.sh's and lasa_condor.py's sizes).
R=$PWD/runs/bg/storage
trap 'kill -TERM $child 2>/dev/null; wait $child; exit 143' TERM
fg() { "$@" & child=$!; wait $child; }
mkdir -p $R/ab
echo "== storage_gemm at $(date -u +%T)"
OUT=$R/ab fg bash benchmarks/device/storage_gemm.sh
echo "== lasa remat=bfloat16 at $(date -u +%T)"
fg python3 experiments/lasa_condor.py --shapes ${SHAPES:-all} --seeds 1 ${I:+--iterations $I} --set remat=bfloat16 \
  --out $R/lasa_condor_bf16_stored
echo "== chain done at $(date -u +%T)"

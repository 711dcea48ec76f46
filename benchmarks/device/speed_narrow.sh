# Issue #2: training speed of the condor preset (1 seed) with the 2-4-wide tapped layers as elementwise
# sums (--narrow 1, the default) and as matmuls (--narrow 0), each at the default precision (TF32) and at
# bfloat16, one after another on the same machine. SPEED_GPU=H100: only where the GPU's name contains that
# (issue #2's target is an H100's), so a call may chain it with other scripts whatever card it gets, e.g.
#   SPEED_GPU=H100 bash benchmarks/device/speed_narrow.sh; G=3,2 T=380 bash benchmarks/device/table1_long.sh
source benchmarks/device/_setup.sh
if [ -n "$SPEED_GPU" ] && ! nvidia-smi --query-gpu=name --format=csv,noheader | grep -q "$SPEED_GPU"; then
  echo "not a $SPEED_GPU: speed skipped"; exit 0
fi
for narrow in 1 0; do
  for opts in "" "matmul_precision=bfloat16"; do
    python3 benchmarks/train_step.py --narrow $narrow --set $opts | tr -d '\n' | sed 's/  */ /g'; echo
  done
done 2>&1 | grep -E "iterations_per_second|Error" | tee $OUT/speed.txt
cp benchmarks/results.jsonl $OUT/results.jsonl
echo "speed done at $SECONDS s"

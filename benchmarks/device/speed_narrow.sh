# Issue #2: training speed of the condor preset (1 seed) with the 2-4-wide tapped layers as elementwise
# sums (--narrow 1, the default) and as matmuls (--narrow 0), each at the default precision (TF32) and at
# bfloat16, one after another on the same machine. Then (unless SKIP_TABLE=1) the multi_condor rows of
# Table 1 at I= iterations for groups G= (as table1_long.sh) under a T= second limit. SKIP_SPEED=1: table only;
# SPEED_GPU=H100: the speed part only where the GPU's name contains that (issue #2's target is an H100's).
source benchmarks/device/_setup.sh
[ -n "$SPEED_GPU" ] && ! nvidia-smi --query-gpu=name --format=csv,noheader | grep -q "$SPEED_GPU" && SKIP_SPEED=1
[ -z "$SKIP_SPEED" ] && for narrow in 1 0; do
  for opts in "" "matmul_precision=bfloat16"; do
    python3 benchmarks/train_step.py --narrow $narrow --set $opts | tr -d '\n' | sed 's/  */ /g'; echo
  done
done 2>&1 | grep -E "iterations_per_second|Error" | tee $OUT/speed.txt
[ -z "$SKIP_SPEED" ] && cp benchmarks/results.jsonl $OUT/results.jsonl && echo "speed done at $SECONDS s"
[ -n "$SKIP_TABLE" ] && exit 0
timeout -s TERM ${T:-400} python3 experiments/table1.py --goals ${G:-3,2} --seeds 5 --iterations ${I:-10000} \
  --lair .gl/lair --methods ${M:-multi_condor} --out $OUT/table1_${TAG:-long} 2>&1 | grep -v "it/s\]" | tail -30
echo "done at $SECONDS s"

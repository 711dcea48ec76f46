# Training speed of the condor preset with and without deferred weight gradients and the flat optimizer
# (the same machine, one after another), then the many-goal runs of Table 1 (G=3 adds the 3-goal group's M methods, default stable_node).
source benchmarks/device/_setup.sh
for opts in "defer_weight_grads=off" "defer_weight_grads=on" "defer_weight_grads=on flat_optimizer=true" \
            "defer_weight_grads=off flat_optimizer=true"; do
  python3 benchmarks/train_step.py --set $opts | tr -d '\n' | sed 's/  */ /g'; echo
done 2>&1 | grep -E "iterations_per_second|Error" | tee $OUT/speed.txt
cp benchmarks/results.jsonl $OUT/results.jsonl
echo "speed done at $SECONDS s"
[ -n "$SKIP_TABLE" ] && exit 0
timeout -s TERM ${T:-560} python3 experiments/table1.py --goals "${G:-}" --seeds 5 --iterations 5000 --lair .gl/lair \
  --methods ${M:-stable_node} --scaling ${SCALING:-5,8} --out $OUT/table1_g3b 2>&1 | grep -v "it/s\]" | tail -25
echo "done at $SECONDS s"

# Issue #8 for a session with one start's worth of device time: the whole Table 1 (as table1_bg.sh), then
# the remat / bfloat16 speed runs, as one job so that no device time is idle between them. Run through bg.sh:
#   MODE=start NAME=table1 W=540 bash benchmarks/device/bg.sh bash benchmarks/device/table1_then_speed.sh
# then MODE=wait NAME=table1 W=560 bash benchmarks/device/bg.sh at once after each call. Each speed run's
# results.jsonl and RESULTS.md are copied to runs/bg/table1/ as it ends, so a stopped job keeps what ended.
# SKIP_TABLE=1 runs the speed part alone.
R=$PWD/runs/bg/table1
# MODE=stop signals this script: pass it to the running child (table1.py then writes the part it finished).
trap 'kill -TERM $child 2>/dev/null; wait $child; exit 143' TERM
fg() { "$@" & child=$!; wait $child; }
[ -n "$SKIP_TABLE" ] || fg python3 experiments/table1.py --goals 2,3 --seeds 5 --iterations ${I:-10000} \
  --workers ${WORKERS:-4} --lair .gl/lair --out $R/table1_gpu_full
cd benchmarks
speed() { echo "== seed_scaling.py $*"; fg python3 seed_scaling.py "$@"; cp ${MAMP_BENCH_OUT:-.}/{results.jsonl,RESULTS.md} $R/; }
speed --method multi_condor --seeds 1,64 --set activation_dtype=bfloat16 remat=dots
speed --method multi_condor --seeds 1,64 --set remat=dots
speed --method condor --seeds 256 --set defer_weight_grads=off activation_dtype=bfloat16_hidden remat=dots
speed --method condor --seeds 256 --set defer_weight_grads=off activation_dtype=bfloat16_hidden
speed --method multi_condor --seeds 64 --set remat=step

# Issue #8 for a session with the full device budget: the whole Table 1 (as table1_bg.sh, 4 workers), then
# flags_many.sh (XLA fusion options on the 64-seed multi_condor step), then the 30 LASA shapes with
# activation_dtype=bfloat16_hidden, as one job so that no device time is idle between them. Run through bg.sh:
#   MODE=start NAME=chain W=540 bash benchmarks/device/bg.sh bash benchmarks/device/table1_flags_lasa.sh
# then MODE=wait NAME=chain W=560 bash benchmarks/device/bg.sh at once after each call. Each part writes under
# runs/bg/chain/ as it ends, so a stopped job keeps what ended. SKIP_TABLE=1 / SKIP_FLAGS=1 skip a part.
R=$PWD/runs/bg/chain
# MODE=stop signals this script: pass it to the running child (table1.py then writes the part it finished).
trap 'kill -TERM $child 2>/dev/null; wait $child; exit 143' TERM
fg() { "$@" & child=$!; wait $child; }
echo "== table1 at $(date -u +%T)"
[ -n "$SKIP_TABLE" ] || fg python3 experiments/table1.py --goals 2,3 --seeds 5 --iterations ${I:-10000} \
  --workers ${WORKERS:-4} --lair .gl/lair --out $R/table1_gpu_full
echo "== flags_many at $(date -u +%T)"
mkdir -p $R/flags
[ -n "$SKIP_FLAGS" ] || OUT=$R/flags fg bash benchmarks/device/flags_many.sh
echo "== lasa bfloat16_hidden at $(date -u +%T)"
fg python3 experiments/lasa_condor.py --shapes all --seeds 1 --set activation_dtype=bfloat16_hidden \
  --out $R/lasa_condor_bf16_hidden
echo "== chain done at $(date -u +%T)"

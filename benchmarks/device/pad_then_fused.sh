# pad_width.sh (about 8 min) and then fused_layer.sh (1-3 min) as one background job, so that one machine
# start serves both (a start has cost 90-180 s of device time, and several failed):
#   MAMP_BENCH_COMMIT=<hash> MODE=start NAME=pf W=560 bash benchmarks/device/bg.sh bash benchmarks/device/pad_then_fused.sh
# then MODE=wait NAME=pf W=560 bash benchmarks/device/bg.sh at once after the call. Both scripts' rows and
# files go to runs/bg/pf (bg.sh brings them back as files.tgz); PARTS= and BLOCKS= pass through.
export OUT=$PWD/runs/bg/${NAME:-pf}
trap 'kill -TERM $child 2>/dev/null; wait $child; exit 143' TERM
bash benchmarks/device/pad_width.sh & child=$!; wait $child
bash benchmarks/device/fused_layer.sh & child=$!; wait $child
echo "== chain done at $(date -u +%T)"

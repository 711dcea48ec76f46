# Issue #8's 64-seed target: is one Pallas kernel per hidden layer (Dense, LayerNorm, GELU; float16) faster
# than XLA's pair, forward and forward + backward, in a chain of 14 dependent layers at 1 / 32 / 64 seeds
# (benchmarks/fused_layer.py)? XLA's side with cuBLAS GEMMs, as the fastest training setting. One call,
# about 1 min:   MAMP_BENCH_COMMIT=<hash> bash benchmarks/device/fused_layer.sh
# Rows: $OUT/bench/results.jsonl; the printed JSON and any error: $OUT/fused_layer.{json,err}. It tries the
# block configurations in BLOCKS= (rows x K [x warps]; a configuration Triton cannot lower is reported as its
# _failure and the rest go on); ARGS= passes other arguments. A dry run on a CPU (Pallas' interpreter):
# OUT=/tmp/o BLOCKS=8x8 ARGS="--seeds 2 --rows 20 --width 24 --layers 2 --repeats 1".
source benchmarks/device/_setup.sh
mkdir -p $OUT/bench && export MAMP_BENCH_OUT=$OUT/bench
echo "== $(date -u +%T) fused_layer.py ${BLOCKS} ${ARGS}"
(cd benchmarks && XLA_FLAGS=--xla_gpu_enable_triton_gemm=false timeout ${T:-240} python3 fused_layer.py --blocks ${BLOCKS:-32x32,16x64,64x32,32x32x8} ${ARGS} \
  > $OUT/fused_layer.json 2> $OUT/fused_layer.err)
rc=$?
python3 -c "
import json, re, sys
text = open(sys.argv[1]).read()
for chunk in re.findall(r'^\{.*?^\}', text, re.S | re.M):
    row = json.loads(chunk)
    print({k: v for k, v in row.items() if k.endswith(('us_per_layer', 'speedup', 'best', 'error', 'failure'))})
" $OUT/fused_layer.json
[ $rc = 0 ] || tail -25 $OUT/fused_layer.err
echo "== done at $(date -u +%T), $SECONDS s, rc $rc"

# Issue #8's 64-seed target: session 49's kernel profile of the 64-seed float16 step spent about a quarter of
# its kernel time (1.3 of 4.9 ms) in `loop_pad_fusion` kernels, which XLA adds around float16 GEMMs whose
# dimensions are not multiples of 8 (the condor preset: width 300, 250 states per batch). Are they what costs,
# and does the seed ratio improve without them? multi_condor at 1 and 64 seeds, float16 layers, cuBLAS, three
# ways: the preset; hidden = latent_dim = 304; and also 256 states per batch. Then the 64-seed kernel profile
# at 304 / 256 (the pad kernels should be gone). One call, about 5 min:
#   MAMP_BENCH_COMMIT=<hash> bash benchmarks/device/pad_width.sh
# Rows: $OUT/bench/results.jsonl. A dry run on a CPU: SIZE=tiny CHUNK=5 OUT=/tmp/o (the widths still set).
source benchmarks/device/_setup.sh
mkdir -p $OUT/bench && export MAMP_BENCH_OUT=$OUT/bench
G=--xla_gpu_enable_triton_gemm=false
seed_step "$G" --method multi_condor --seeds 1,64 --set activation_dtype=float16
seed_step "$G" --method multi_condor --seeds 1,64 --set activation_dtype=float16 hidden=304 latent_dim=304
seed_step "$G" --method multi_condor --seeds 1,64 --set activation_dtype=float16 hidden=304 latent_dim=304 batch_size=256
echo "== $(date -u +%T) profile_step.py 64 seeds, hidden 304, batch 256"
(cd benchmarks && XLA_FLAGS="$G" timeout ${T:-150} python3 profile_step.py --method multi_condor --size ${SIZE:-condor} \
  --seeds 64 --chunk ${CHUNK:-10} --top 15 --set activation_dtype=float16 hidden=304 latent_dim=304 batch_size=256 \
  > $OUT/profile_pad.json 2> $OUT/profile_pad.err)
python3 -c "import json,sys; d=json.load(open(sys.argv[1])); keys=('ms_per_iteration', 'kernel_ms_per_iteration', 'kernels_per_iteration', 'ms_per_iteration_by_kind', 'hlo_loop_body'); print({k: d.get(k) for k in keys}); [print(' ', t['name'], t['kind'], t['ms_per_iteration'], t['per_iteration']) for t in d['top_kernels'][:10]]" $OUT/profile_pad.json \
  || tail -3 $OUT/profile_pad.err
echo "== done at $(date -u +%T), $SECONDS s"

# Issue #8 benchmarks on the GPU machine, part by part (PARTS=, each under its own time limit):
#   condor_seeds      seed_scaling.py, condor preset, S=${CS:-1,64,256}, default precision (TF32)
#   condor_seeds_bf16 the same with matmul_precision=bfloat16
#   mc_seeds          seed_scaling.py, multi_condor preset, S=${MS:-1,4,16,64,256}
#   grid              grid_eval.py, grids ${GRIDS:-10,32,100,316,1000}^2 x steps ${GS:-100,500}
#   sweep             train_sweep.py: condor over batch/window/latent, multi_condor over goals
# Rows go to benchmarks/results.jsonl and tables to RESULTS.md; both are copied to $OUT.
source benchmarks/device/_setup.sh
cd benchmarks
before=$(wc -l < RESULTS.md)
for part in ${PARTS:-condor_seeds condor_seeds_bf16 mc_seeds grid sweep}; do
  echo "== $part at $SECONDS s"
  case $part in
    condor_seeds) timeout ${TP:-200} python3 seed_scaling.py --method condor --seeds ${CS:-1,64,256} ;;
    condor_seeds_bf16) timeout ${TP:-200} python3 seed_scaling.py --method condor --seeds ${CS:-1,64,256} \
                         --set matmul_precision=bfloat16 ;;
    mc_seeds) timeout ${TP:-200} python3 seed_scaling.py --method multi_condor --seeds ${MS:-1,4,16,64,256} ;;
    grid) timeout ${TP:-200} python3 grid_eval.py --grid ${GRIDS:-10,32,100,316,1000} --steps ${GS:-100,500} --repeats 2 ;;
    sweep) timeout ${TP:-300} python3 train_sweep.py --methods condor --batch ${SB:-100,500,1000} --window ${SW:-5,30} \
             --latent ${SL:-64,600} --goals "" ;
           timeout ${TP:-300} python3 train_sweep.py --methods multi_condor --batch "" --window "" --latent "" \
             --goals ${SG:-2,3,5,8} ;;
  esac 2>&1 | grep -E '"(seeds|value|axis|grid_points|steps|compile_seconds|iterations_per_second|cost_vs_one_seed|model_iterations_per_second|start_steps_per_second|seconds_per_chunk)"|rror' | tr -d '\n' | sed 's/  */ /g; s/"seeds"/\n"seeds"/g; s/"axis"/\n"axis"/g; s/"grid_points"/\n"grid_points"/g'
  echo
done
tail -n +$((before + 1)) RESULTS.md > $OUT/results_tables.md
cp results.jsonl $OUT/results.jsonl
echo "done at $SECONDS s"

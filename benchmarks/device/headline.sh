# Issue #8 headline: CONDOR models per GPU-hour, measured end to end (compile, training with checkpoint
# selection, evaluation) with experiments/lasa_condor.py: every LASA shape (SHAPES=, default all 30) x K=
# seeds per shape (default 2) in one call, matmul precision P= (default bfloat16; "default" = TF32), the
# condor preset's 41 000 iterations (I= to shorten). The table's mean RMSE / % spurious against the
# TF32 run (lasa_condor_h100_shapes*.md) shows whether the precision costs accuracy.
source benchmarks/device/_setup.sh
timeout -s TERM ${T:-560} python3 experiments/lasa_condor.py --shapes ${SHAPES:-all} --seeds ${K:-2} \
  ${I:+--iterations $I} --set matmul_precision=${P:-bfloat16} --out $OUT/lasa_condor_${P:-bfloat16}_k${K:-2} 2>&1 \
  | grep -v "it/s\]" | tail -45
echo "done at $SECONDS s"

# Issue #8 headline over two or more device calls (benchmarks/device/bg.sh), for a run longer than one call's
# 10 minutes (e.g. all 30 LASA shapes x K=4 seeds at the condor preset): MODE=start (first call), then
# MODE=wait (each next call, made within the machine's 30 s warm period) until it has ended.
# K= seeds per shape (default 4), P= matmul precision (default bfloat16), I= iterations (default: preset),
# S= more config overrides ("key=value ...", e.g. "activation_dtype=bfloat16_hidden" with P=default), TAG= output
# name (default lasa_condor_P_kK).
NAME=headline bash benchmarks/device/bg.sh python3 experiments/lasa_condor.py --shapes ${SHAPES:-all} \
  --seeds ${K:-4} ${I:+--iterations $I} --set matmul_precision=${P:-bfloat16} ${S:-} \
  --out runs/bg/headline/${TAG:-lasa_condor_${P:-bfloat16}_k${K:-4}}

# LASA shapes 16-30 (issue #2), GPU determinism (issue #4) and two XLA flag trials for the H100 speed target.
source benchmarks/device/_setup.sh
H2=Multi_Models_4,NShape,PShape,RShape,Saeghe,Sharpc,Sine,Snake,Spoon,Sshape,Trapezoid,WShape,Worm,Zshape,heee
timeout 340 python3 experiments/lasa_condor.py --shapes $H2 --out $OUT/lasa_h2 2>&1 | grep -v "it/s" | tail -30 | tee $OUT/lasa_h2.log
echo "lasa h2 done at $SECONDS s"
cd benchmarks
timeout 70 python3 determinism.py --preset quick --iterations 2000 2>&1 | grep -v "it/s\]" | tail -12
echo "determinism done at $SECONDS s"
for flags in "--xla_gpu_triton_gemm_any=true" "--xla_gpu_triton_gemm_any=true --xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,WHILE,CONDITIONAL --xla_gpu_graph_min_graph_size=1"; do
  echo "== XLA_FLAGS=$flags"
  XLA_FLAGS="$flags" timeout 60 python3 train_step.py --preset condor 2>&1 | grep -E 'iterations_per_second|rror' | tail -3
done
cp results.jsonl $OUT/
echo "all done at $SECONDS s"

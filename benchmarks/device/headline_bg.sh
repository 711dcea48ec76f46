# Issue #8 headline over two or more device calls, for a run longer than one call's 10 minutes (e.g. all
# 30 LASA shapes x K=4 seeds at the condor preset). MODE=start (first call): installs, then starts
# experiments/lasa_condor.py in a process session of its own (it outlives the call while the machine is
# held) writing to runs/headline/ (git-ignored, so it stays on the warm machine), and waits W= seconds
# (default 540). MODE=wait (each next call, made within the machine's 30 s warm period): waits up to W=
# seconds more; once the run has ended, copies its table, JSON, figure and log to $OUT.
# K= seeds per shape (default 4), P= matmul precision (default bfloat16), I= iterations (default: preset).
dir=runs/headline
if [ "${MODE:-start}" = start ]; then
  source benchmarks/device/_setup.sh
  rm -rf $dir && mkdir -p $dir
  setsid nohup python3 experiments/lasa_condor.py --shapes ${SHAPES:-all} --seeds ${K:-4} ${I:+--iterations $I} \
    --set matmul_precision=${P:-bfloat16} --out $dir/lasa_condor_${P:-bfloat16}_k${K:-4} > $dir/log.txt 2>&1 &
  echo $! > $dir/pid
else
  SECONDS=0
fi
pid=$(cat $dir/pid)
while kill -0 $pid 2>/dev/null && [ $SECONDS -lt ${W:-540} ]; do sleep 5; done
if kill -0 $pid 2>/dev/null; then
  echo "still running at $SECONDS s: call again with MODE=wait within 30 s"; grep -o "[0-9]*/[0-9]* \[[^]]*\]" $dir/log.txt | tail -1
else
  cp $dir/lasa_condor_* $dir/log.txt $OUT/ 2>/dev/null; grep -v "it/s\]" $dir/log.txt | tail -40; echo "finished by $SECONDS s"
fi

source benchmarks/device/_setup.sh
H2=Multi_Models_4,NShape,PShape,RShape,Saeghe,Sharpc,Sine,Snake,Spoon,Sshape,Trapezoid,WShape,Worm,Zshape,heee
timeout 380 python3 experiments/lasa_condor.py --shapes $H2 --out $OUT/lasa_h2 2>&1 | grep -v "it/s" | tail -30 | tee $OUT/lasa_h2.log
echo "lasa h2 done at $SECONDS s"
cd benchmarks
if [ $SECONDS -lt 470 ]; then timeout 60 python3 determinism.py --preset quick --iterations 2000 2>&1 | grep -E 'bit_identical|max_abs_param|rmse|spurious|rror'; fi
cp results.jsonl $OUT/
echo "all done at $SECONDS s"

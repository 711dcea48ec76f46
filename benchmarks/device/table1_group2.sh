source benchmarks/device/_setup.sh
timeout -s TERM ${T:-560} python3 experiments/table1.py --goals 2 --seeds 5 --iterations 5000 --lair .gl/lair --methods ${M:-multi_condor,stacked_condor,stable_node,multi_condor_no_tf,multi_condor_stability_tf,multi_condor_bc} --out $OUT/table1_g2 2>&1 | grep -v "it/s\]" | tail -25
echo "done at $SECONDS s"

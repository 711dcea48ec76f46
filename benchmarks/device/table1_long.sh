# Multi-Condor rows of Table 1 with longer training: I= iterations (default 10 000, the table preset's),
# G= groups (default 2,3), M= methods (default multi_condor), D= datasets of each group (N: the first N,
# START:STOP: a slice, e.g. 3: to finish a group a call could not; default all 4), S= config overrides
# ("key=value ..."), TAG= output name. Both groups of multi_condor at 10 000 iterations: about 5 minutes on an H100.
source benchmarks/device/_setup.sh
timeout -s TERM ${T:-570} python3 experiments/table1.py --goals ${G:-2,3} --seeds 5 --iterations ${I:-10000} \
  --lair .gl/lair --methods ${M:-multi_condor} --datasets ${D:-4} --out $OUT/table1_${TAG:-long} --set ${S:-} 2>&1 \
  | grep -v "it/s\]" | tail -30
echo "done at $SECONDS s"

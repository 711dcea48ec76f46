# Issue #8: the whole Table 1 (experiments/table1.py: every method, both groups, 4 datasets each, 5 seeds, the
# table preset's 10 000 iterations) on one GPU (WORKERS processes at once), over several device calls
# (benchmarks/device/bg.sh): MODE=start, then MODE=wait within 30 s of each call's end until it has ended;
# MODE=stop makes it write the part it finished. Its summary's wall time is the sweep's end-to-end time.
# TAG= output name (default table1_gpu_full), M= methods, G= groups, I= iterations, WORKERS= processes at once
# (default 4: two per group, sharing the GPU; 1 for one process); arguments go to table1.py.
NAME=table1 bash benchmarks/device/bg.sh python3 experiments/table1.py --goals ${G:-2,3} --seeds 5 \
  --iterations ${I:-10000} --workers ${WORKERS:-4} ${M:+--methods $M} --lair .gl/lair --out runs/bg/table1/${TAG:-table1_gpu_full} "$@"

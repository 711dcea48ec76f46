source benchmarks/device/_setup.sh
cd benchmarks
timeout 150 python3 determinism.py --preset quick --iterations 2000 2>&1 | grep -v "it/s\]" | tail -25
cp results.jsonl $OUT/
echo "all done at $SECONDS s"

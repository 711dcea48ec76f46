# Runs one command in the background over two or more device calls, for work longer than one call's 10
# minutes. The machine goes back 30 s after a call ends, so each next call must come at once.
#   MODE=start NAME=N bash benchmarks/device/bg.sh CMD ARGS...   installs, starts CMD in a process session
#       of its own (it outlives the call while the machine is held; its log is runs/bg/N/log.txt, its files
#       go where CMD writes them, best under runs/bg/N/), then waits like MODE=wait.
#   MODE=wait NAME=N bash benchmarks/device/bg.sh   waits up to W= seconds (default 540) for CMD to end.
#   MODE=stop NAME=N bash benchmarks/device/bg.sh   sends CMD SIGTERM (experiments/table1.py then writes the
#       part it finished) and waits up to 60 s for it to end.
# Every call brings back the log and the files under runs/bg/N/ as $OUT/files.tgz (while CMD runs: what it has written so far, e.g.
# table1.py's JSON after each finished cell, which is what survives a machine taken back mid-run); once CMD
# has ended it also prints the log's last lines, otherwise the progress bar's last state.
dir=runs/bg/${NAME:?set NAME}
case ${MODE:-start} in
  start)
    source benchmarks/device/_setup.sh
    rm -rf $dir && mkdir -p $dir/bench
    # Benchmark rows and tables go to $dir/bench (only this job's rows): each later device call re-copies the
    # tracked files, which would drop rows appended to benchmarks/results.jsonl (session 45 lost four so).
    export MAMP_BENCH_OUT=$PWD/$dir/bench
    # The job imports mamp_jax from a copy in the (git-ignored, so not re-copied) job folder: a process the
    # job starts while a later call re-copies the tree would otherwise find the package half there (session
    # 45: "No module named 'mamp_jax.config'").
    mkdir -p $dir/code && cp -r mamp_jax $dir/code/ && export MAMP_BG_CODE=$PWD/$dir/code
    export PYTHONPATH=$MAMP_BG_CODE:$PYTHONPATH  # (scripts that source _setup.sh again keep it first too)
    date -u +%FT%TZ > $dir/started
    setsid nohup "$@" > $dir/log.txt 2>&1 &
    echo $! > $dir/pid ;;
  stop)
    SECONDS=0; W=60; kill -TERM $(cat $dir/pid) 2>/dev/null ;;
  *)
    SECONDS=0 ;;
esac
pid=$(cat $dir/pid)
while kill -0 $pid 2>/dev/null && [ $SECONDS -lt ${W:-540} ]; do sleep 5; done
running=$(kill -0 $pid 2>/dev/null && echo 1)
[ -n "$running" ] || date -u +%FT%TZ > $dir/ended
# A call brings back at most 8 files: the log, and everything else packed in one archive.
cp $dir/log.txt $OUT/ && tar czf $OUT/files.tgz -C $dir --exclude log.txt --exclude code .
if [ -n "$running" ]; then
  echo "still running at $SECONDS s: call again with MODE=wait within 30 s"
  tr '\r' '\n' < $dir/log.txt | grep -v "^ *$" | tail -${LINES_SHOWN:-6}
else
  tr '\r' '\n' < $dir/log.txt | grep -v "it/s\]" | tail -40
  echo "ended; started $(cat $dir/started), ended $(cat $dir/ended)"
fi

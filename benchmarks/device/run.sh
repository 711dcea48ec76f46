# Runs one benchmark on a GPU device machine, from the repository root:
#
#   bash benchmarks/device/run.sh BENCHMARK [ARGS...]
#
# BENCHMARK: a script of benchmarks/ (seed_scaling or seed_scaling.py, whole_call, profile_step, ...), a path to
# a Python script (experiments/lasa_condor.py), or -- followed by any command (-- python3 -m mamp_jax.cli ...).
# First it installs the carried wheels (.whl*/*.whl, pip --no-deps, into /tmp/site: the GPU image has JAX and
# the rest) and the project (pip --no-deps -e ., with the checkout on PYTHONPATH in any case), then runs the
# command. The benchmark's JSON rows are appended to $OUT/results.jsonl and its table to $OUT/RESULTS.md
# (MAMP_BENCH_OUT), which come back from the device call; append the rows to benchmarks/results.jsonl here.
#
# Environment:
#   XLA_FLAGS           extra XLA options (mamp's GPU defaults are added to them), e.g. cuBLAS GEMMs:
#                       XLA_FLAGS=--xla_gpu_enable_triton_gemm=false
#   MAMP_BENCH_COMMIT   the commit of the tree sent (the device copy's git metadata lags): the rows record it
#   T                   time limit of a foreground run in seconds (default 570, inside a call's 10 minutes)
#   OUT                 where rows and files go (set on the device; default runs/device)
#   MAMP_RUN_READY=1    skips the installation (done already, or a dry run in a set-up checkout)
#   MODE, NAME, W       a background job for runs longer than one call (the machine stays warm 30 s):
#     MODE=start NAME=N bash benchmarks/device/run.sh BENCHMARK [ARGS...]   starts it in a process session of
#                       its own (log and rows under runs/bg/N/, which later calls do not re-copy; it runs
#                       from a copy of mamp_jax there), then waits like MODE=wait
#     MODE=wait NAME=N bash benchmarks/device/run.sh    waits up to W seconds (default 540) for it to end
#     MODE=stop NAME=N bash benchmarks/device/run.sh    sends it SIGTERM and waits up to 60 s
#   Each of these calls brings the job's log and its files so far back ($OUT/log.txt, $OUT/files.tgz). A job of
#   several benchmarks: -- bash -c "bash benchmarks/device/run.sh A ...; bash benchmarks/device/run.sh B ...".
#
# Carry .whl (and .whl_robot, .gl for the robot runs: MENAGERIE_ROOT is set from .gl/menagerie when present).
set -o pipefail
OUT=${OUT:-$PWD/runs/device}
mkdir -p "$OUT"

setup() {
  [ -n "$MAMP_RUN_READY" ] && return
  shopt -s nullglob
  local wheels=(.whl*/*.whl)
  if [ ${#wheels[@]} -gt 0 ]; then
    python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site \
      "${wheels[@]}" || exit 1
  fi
  shopt -u nullglob
  export PYTHONPATH=${MAMP_RUN_CODE:+$MAMP_RUN_CODE:}/tmp/site:$PWD${PYTHONPATH:+:$PYTHONPATH} PYTHONUNBUFFERED=1
  python3 -m pip install -q --no-deps -e . >/dev/null 2>&1 || true  # PYTHONPATH imports the checkout anyway
  [ -d .gl/menagerie ] && export MENAGERIE_ROOT=${MENAGERIE_ROOT:-$PWD/.gl/menagerie}
  export MUJOCO_GL=${MUJOCO_GL:-egl} MAMP_RUN_READY=1
  command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name --format=csv,noheader
}

resolve() {  # BENCHMARK ARGS... -> the command line in CMD
  case $1 in
    --) shift; CMD=("$@") ;;
    *.py) [ -f "$1" ] || [ ! -f "benchmarks/$1" ] || set -- "benchmarks/$1" "${@:2}"; CMD=(python3 "$@") ;;
    *) [ -f "benchmarks/$1.py" ] || { echo "run.sh: no benchmarks/$1.py" >&2; exit 2; }
       local name=$1; shift; CMD=(python3 "benchmarks/$name.py" "$@") ;;
  esac
}

pack() {  # DIR: a call brings back at most 8 files, so all but the rows, the table and the log go in one archive
  (cd "$1" && set -- $(ls -A | grep -vxE 'results.jsonl|RESULTS.md|log.txt|files.tgz|code') \
    && [ $# -gt 0 ] && tar czf "$OUT/files.tgz.part" "$@" && mv "$OUT/files.tgz.part" "$OUT/files.tgz")
}

case ${MODE:-run} in
  run)
    [ $# -ge 1 ] || { sed -n '1,28p' "$0"; exit 2; }
    setup; resolve "$@"
    export MAMP_BENCH_OUT=${MAMP_BENCH_OUT:-$OUT}
    echo "== $(date -u +%T) ${XLA_FLAGS:+XLA_FLAGS=$XLA_FLAGS }${CMD[*]}"
    if [ -n "$MAMP_RUN_JOB" ]; then  # inside a background job: no time limit unless T is set
      ${T:+timeout -s TERM $T} "${CMD[@]}" 2>&1 | tr '\r' '\n' | sed '/100%|/!{/%|.*\]$/d}'
    else
      timeout -s TERM ${T:-570} "${CMD[@]}" 2>&1 | tr '\r' '\n' | sed '/100%|/!{/%|.*\]$/d}'
    fi
    rc=$?
    echo "== exit $rc after $SECONDS s"
    [ -z "$MAMP_RUN_JOB" ] && [ "$(ls -A "$OUT" | wc -l)" -gt 8 ] && pack "$OUT" \
      && (cd "$OUT" && ls -A | grep -vxE 'results.jsonl|RESULTS.md|log.txt|files.tgz' | xargs rm -rf)
    exit $rc ;;
  start)
    dir=$PWD/runs/bg/${NAME:?set NAME}
    [ $# -ge 1 ] || { echo "run.sh: MODE=start needs a BENCHMARK" >&2; exit 2; }
    rm -rf "$dir" && mkdir -p "$dir/code" && cp -r mamp_jax "$dir/code/"
    export MAMP_RUN_CODE=$dir/code  # later calls re-copy the tree; the job keeps importing this copy
    setup; resolve "$@"
    date -u +%FT%TZ > "$dir/started"
    # the job's own calls of run.sh run in the foreground, their rows and files in the job's folder
    MAMP_BENCH_OUT=$dir MAMP_RUN_JOB=$dir OUT=$dir setsid nohup env -u MODE -u NAME -u W "${CMD[@]}" \
      > "$dir/log.txt" 2>&1 &
    echo $! > "$dir/pid" ;;
  stop)
    dir=$PWD/runs/bg/${NAME:?set NAME}; W=60; [ -f "$dir/pid" ] && kill -TERM "$(cat "$dir/pid")" 2>/dev/null ;;
  wait)
    dir=$PWD/runs/bg/${NAME:?set NAME} ;;
  *) echo "run.sh: MODE is start, wait or stop" >&2; exit 2 ;;
esac
# MODE=start, wait, stop: wait for the job, then bring back its log and files.
[ -f "$dir/pid" ] || { echo "run.sh: no job $NAME on this machine (a fresh one starts bare): MODE=start" >&2; exit 2; }
pid=$(cat "$dir/pid")
SECONDS=0
while kill -0 "$pid" 2>/dev/null && [ $SECONDS -lt ${W:-540} ]; do sleep 5; done
running=$(kill -0 "$pid" 2>/dev/null && echo 1)
[ -n "$running" ] || [ -f "$dir/ended" ] || date -u +%FT%TZ > "$dir/ended"
cp "$dir/log.txt" "$OUT/"; [ -f "$dir/results.jsonl" ] && cp "$dir/results.jsonl" "$OUT/"
[ -f "$dir/RESULTS.md" ] && cp "$dir/RESULTS.md" "$OUT/"
pack "$dir"
if [ -n "$running" ]; then
  echo "still running after $SECONDS s: call again with MODE=wait NAME=$NAME within 30 s"
  tr '\r' '\n' < "$dir/log.txt" | grep -v '^ *$' | tail -6
else
  tr '\r' '\n' < "$dir/log.txt" | sed '/100%|/!{/%|.*\]$/d}' | tail -40
  echo "ended; started $(cat "$dir/started"), ended $(cat "$dir/ended")"
fi

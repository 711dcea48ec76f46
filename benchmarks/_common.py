"""Shared helpers for the benchmark scripts: the benchmark dataset, timing, and RESULTS.md rows."""

from __future__ import annotations

import os
import time
from pathlib import Path

import jax

from mamp_jax import jsonio
from mamp_jax.xla_options import use_gpu_defaults

# Benchmarks time what `mamp` runs: its GPU XLA defaults (MAMP_JAX_XLA_DEFAULTS=0 times XLA's own);
# every row records the XLA_FLAGS it ran under.
use_gpu_defaults()


def output_dir() -> Path:
    """Where rows and tables go: ``benchmarks/``, or ``MAMP_BENCH_OUT`` when set (a background job on the
    device sets it to a git-ignored folder: each device call re-copies the tracked files, which would
    otherwise replace the ``results.jsonl`` that earlier parts of the job appended to)."""
    out = Path(os.environ.get("MAMP_BENCH_OUT") or Path(__file__).parent)
    out.mkdir(parents=True, exist_ok=True)
    return out


def benchmark_dataset(config, spec: str = "lasa:Sshape"):
    """The preprocessed dataset the benchmarks train on (LASA Sshape: 7 demos x 1000 points)."""
    from mamp_jax.prepared import prepare_spec

    return prepare_spec(spec, config)


def timed(fn, *args, repeats: int = 3):
    """Best wall time of ``fn(*args)`` over ``repeats`` runs (after one warm-up), blocking on results."""
    jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - start)
    return best


def report(name: str, figures: dict) -> None:
    """Prints ``figures`` as JSON and appends it to ``results.jsonl`` in :func:`output_dir`."""
    from mamp_jax.device import device_description

    row = {"benchmark": name, "device": device_description(), "jax": jax.__version__,
           "date": time.strftime("%Y-%m-%d"), "commit": _commit(), "xla_flags": backend_xla_flags(),
           **figures}
    print(jsonio.dumps(row, indent=2))
    if os.environ.get("MAMP_BENCH_NO_RECORD"):  # tests run the scripts without adding rows
        return
    with open(output_dir() / "results.jsonl", "a") as f:
        f.write(jsonio.dumps(row) + "\n")


def backend_xla_flags(flags: str | None = None, backend: str | None = None) -> str:
    """The options of ``flags`` (default: this process's ``XLA_FLAGS``) that the ``backend`` (default: JAX's)
    reads: on a CPU the ``--xla_gpu_*`` ones, which :func:`use_gpu_defaults` adds everywhere, are dropped."""
    flags = os.environ.get("XLA_FLAGS", "") if flags is None else flags
    if (backend or jax.default_backend()) != "cpu":
        return flags
    return " ".join(f for f in flags.split() if not f.startswith("--xla_gpu_"))


def compile_and_time(fn, *args, repeats: int = 3) -> tuple[float, float]:
    """``(compile_seconds, run_seconds)`` of ``jax.jit(fn)(*args)``: lowering and XLA compilation timed
    apart from the best of ``repeats`` runs of the compiled program (after one warm-up run)."""
    start = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_seconds = time.perf_counter() - start
    return compile_seconds, timed(compiled, *args, repeats=repeats)


# The benchmarks' own output files: a run that appends to them does not make the code differ from HEAD.
_OUTPUTS = ("benchmarks/results.jsonl", "benchmarks/RESULTS.md")


def _commit(where: Path | None = None) -> str:
    """HEAD's short hash, with ``+dirty`` when tracked files (other than the benchmarks' outputs) differ from
    it: then HEAD does not name the code that ran (e.g. a device copy of a working tree whose git metadata
    is older). ``MAMP_BENCH_COMMIT`` set: that, as the commit of the tree sent (the device's git metadata
    lags the copied files, so the sender names the commit in the command)."""
    import subprocess

    if os.environ.get("MAMP_BENCH_COMMIT"):
        return os.environ["MAMP_BENCH_COMMIT"]
    where = where or Path(__file__).parent
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=where, check=True).stdout.strip()
        changed = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ":(top)",
                                  *(f":(top,exclude){p}" for p in _OUTPUTS)], capture_output=True, text=True,
                                 cwd=where, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if changed else "")


def versions(commit: str | None = None) -> str:
    import platform

    return f"JAX {jax.__version__}, Python {platform.python_version()}, commit `{commit or _commit()}`"


def append_table(title: str, rows: list[dict], columns: list[str], note: str = "", commit: str | None = None) -> None:
    """Appends ``rows`` as a Markdown table to ``RESULTS.md`` under a heading that names the machine, the
    device, the versions and the date (skipped under ``MAMP_BENCH_NO_RECORD``, as the tests run it); it goes
    to :func:`output_dir`."""
    from mamp_jax.device import cpu_model, device_description

    if os.environ.get("MAMP_BENCH_NO_RECORD") or not rows:
        return
    cores = os.cpu_count()
    extra = extra_xla_flags()  # a run under other XLA options is another program: the heading says so
    flags = f" XLA_FLAGS beyond mamp's defaults: `{' '.join(extra)}`." if extra else ""
    lines = [f"\n### {title}\n", f"{device_description()}, {cores} CPU cores ({cpu_model()}), "
             f"{versions(commit)}, {time.strftime('%Y-%m-%d')}.{flags}{' ' + note if note else ''}\n",
             "| " + " | ".join(columns) + " |", "|" + "---:|" * len(columns)]
    for row in rows:
        lines.append("| " + " | ".join(_cell(row.get(c, "")) for c in columns) + " |")
    with open(output_dir() / "RESULTS.md", "a") as f:
        f.write("\n".join(lines) + "\n")


def extra_xla_flags(flags: str | None = None) -> list[str]:
    """The options in ``flags`` (default: this process's ``XLA_FLAGS``; a row's ``xla_flags``) other than
    mamp's GPU defaults (:data:`mamp_jax.xla_options.GPU_FLAGS`)."""
    from mamp_jax.xla_options import GPU_FLAGS

    flags = os.environ.get("XLA_FLAGS", "") if flags is None else flags
    return [f for f in flags.split() if f not in GPU_FLAGS]


def _cell(value) -> str:
    if isinstance(value, float):
        return f"{value:,.4g}" if abs(value) < 1e4 else f"{value:,.0f}"
    return f"{value:,}" if isinstance(value, int) else str(value)


def int_list(text: str) -> list[int]:
    """``"1,4,16"`` -> ``[1, 4, 16]`` (empty string -> ``[]``)."""
    return [int(t) for t in text.split(",") if t.strip()]


def settings_suffix(overrides: list[str]) -> str:
    """``", `--set a=1 b=2`"`` for a table title (``""`` without overrides), so the table says what ran."""
    return f", `--set {' '.join(overrides)}`" if overrides else ""

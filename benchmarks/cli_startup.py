"""Start-up time of the command line: wall time of ``mamp --help``, ``mamp train --help`` and ``import
mamp_jax`` (and the modules each leaves loaded) in fresh processes, median of ``--repeats``.

Usage: ``python benchmarks/cli_startup.py [--repeats 5] [--python PATH]`` (``--python``: another
environment's interpreter, e.g. a fresh venv's). Prints JSON and appends it to ``benchmarks/results.jsonl``.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time

from _common import report

_HELP = "from mamp_jax.cli import main\ntry:\n    main({argv})\nexcept SystemExit:\n    pass"
CASES = {
    "mamp --help": _HELP.format(argv=["--help"]),
    "mamp train --help": _HELP.format(argv=["train", "--help"]),
    "import mamp_jax": "import mamp_jax",
}
_LOADED = "\nimport sys\nprint('JAX_LOADED' if 'jax' in sys.modules else 'JAX_NOT_LOADED', file=sys.stderr)"


def _once(python: str, code: str) -> tuple[float, bool]:
    start = time.perf_counter()
    # From a neutral folder: run in a checkout, `python -c` would import its mamp_jax, not the environment's.
    proc = subprocess.run([python, "-c", code + _LOADED], capture_output=True, text=True, timeout=300,
                          cwd=tempfile.gettempdir())
    seconds = time.perf_counter() - start
    if proc.returncode != 0:
        raise SystemExit(f"{python} -c {code!r}: exit {proc.returncode}: {proc.stderr[-500:]}")
    return seconds, "JAX_LOADED" in proc.stderr


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--python", default=sys.executable, help="interpreter of the environment to measure")
    args = ap.parse_args()
    figures = {"python": args.python, "repeats": args.repeats}
    for name, code in CASES.items():
        _once(args.python, code)  # a warm file cache, as for a user's second command
        runs = [_once(args.python, code) for _ in range(args.repeats)]
        figures[name] = {"median_seconds": round(statistics.median(t for t, _ in runs), 3),
                         "min_seconds": round(min(t for t, _ in runs), 3), "loads_jax": runs[0][1]}
    report("cli_startup", figures)


if __name__ == "__main__":
    main()

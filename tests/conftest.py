import atexit
import importlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MENAGERIE_ROOT", os.path.join(os.path.dirname(__file__), "..", "..", "shared", "menagerie"))

# One XLA compilation cache for the whole session, the subprocesses the tests start included (they inherit
# the variables): many tests train the same tiny programs, and on 2 CPU cores compiling them is most of the
# time (tests/jobs/test_resume_faults.py with tests/jobs/test_cli.py: 209 s without, 131 s with). Compiled programs
# are looked up, never changed, so results are those of a fresh compilation. A folder of your own
# (JAX_COMPILATION_CACHE_DIR) is used as it is and kept.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _cache = tempfile.mkdtemp(prefix="mamp_jax_tests_xla_cache_")
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.3")

# LLVM's optimisation level of XLA's CPU backend: half the suite's time is XLA compiling small programs
# that then run for a moment, and level 0 compiles them faster (the suite on 2 cores: 1 039 s -> 828 s).
# XLA's own (HLO) passes still run, so the programs are the same; only their machine code is less
# optimised, and float32 results may differ in the last bits. A level in your own XLA_FLAGS is kept.
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} --xla_backend_optimization_level=0".strip()


EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


def import_experiment(name):
    """The module of the script ``experiments/NAME.py`` (scripts, not a package: they import each other by
    name, so the folder is on ``sys.path`` while one loads; a second call returns the same module)."""
    sys.path.insert(0, str(EXPERIMENTS))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(EXPERIMENTS))


def _run_main(main, argv):
    """``main(argv)`` of an experiment script run in this process (no new interpreter, JAX and matplotlib
    imported once), ending as its command line would: a ``CompletedProcess`` with the exit status and, on
    failure, the error message as ``stderr``."""
    status, message = 0, ""
    try:
        main([str(a) for a in argv])
    except SystemExit as e:
        if e.code not in (None, 0):
            status, message = (e.code if isinstance(e.code, int) else 1), str(e.code)
    except Exception as e:  # an uncaught error: the interpreter's status 1 and the message
        status, message = 1, f"{type(e).__name__}: {e}"
    return subprocess.CompletedProcess(argv, status, "", message)


@pytest.fixture(scope="session")
def run_main():
    """``run_main(module.main, argv)``: an experiment script's command line run in this process (see _run_main)."""
    return _run_main


@pytest.fixture(scope="session")
def experiment():
    """``experiment("table1")``: the module of an experiment script (see import_experiment)."""
    return import_experiment


@pytest.fixture(scope="session")
def tiny_config():
    from mamp_jax.config import preset

    return preset("tiny").replace(iterations=60, chunk=30)


@pytest.fixture(scope="session")
def two_goal_data(tiny_config):
    """Synthetic two-goal demonstrations, preprocessed (normalised) for training."""
    from mamp_jax.prepared import prepare_spec

    return prepare_spec("synthetic:two_goals?n_points=60", tiny_config)


@pytest.fixture
def rng():
    return np.random.default_rng(0)

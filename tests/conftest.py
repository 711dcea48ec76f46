import atexit
import importlib
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MENAGERIE_ROOT", os.path.join(os.path.dirname(__file__), "..", "..", "shared", "menagerie"))

# One XLA compilation cache for the whole session, the subprocesses the tests start included (they inherit
# the variables): many tests train the same tiny programs, and on 2 CPU cores compiling them is most of the
# time (tests/test_resume_faults.py with tests/test_cli.py: 209 s without, 131 s with). Compiled programs
# are looked up, never changed, so results are those of a fresh compilation. A folder of your own
# (JAX_COMPILATION_CACHE_DIR) is used as it is and kept.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _cache = tempfile.mkdtemp(prefix="mamp_jax_tests_xla_cache_")
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.3")


EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


def import_experiment(name):
    """The module of the script ``experiments/NAME.py`` (scripts, not a package: they import each other by
    name, so the folder is on ``sys.path`` while one loads; a second call returns the same module)."""
    sys.path.insert(0, str(EXPERIMENTS))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(EXPERIMENTS))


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
    from mamp_jax.pipeline import prepare_spec

    return prepare_spec("synthetic:two_goals?n_points=60", tiny_config)


@pytest.fixture
def rng():
    return np.random.default_rng(0)

"""`mamp` keeps its compiled programs in JAX's persistent cache; a second call with the same shapes loads them."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mamp_jax.compile_cache import cache_dir_to_use, default_cache_dir


def test_the_cache_folder_follows_jax_then_the_variable_then_the_default():
    assert cache_dir_to_use({}, configured="/mine") == "/mine"  # a cache JAX already has is kept
    assert cache_dir_to_use({"MAMP_JAX_COMPILATION_CACHE": "/x"}, configured="/mine") == "/mine"
    for off in ("0", "off", "OFF", "false", "no"):
        assert cache_dir_to_use({"MAMP_JAX_COMPILATION_CACHE": off}) is None
    assert cache_dir_to_use({"MAMP_JAX_COMPILATION_CACHE": "/tmp/c"}) == "/tmp/c"
    xdg = {"XDG_CACHE_HOME": "/xdg"}
    assert cache_dir_to_use(xdg) == "/xdg/mamp_jax/jax" == str(default_cache_dir(xdg))
    assert default_cache_dir({}) == Path.home() / ".cache" / "mamp_jax" / "jax"


def _train(out, cache, env):
    subprocess.run([sys.executable, "-m", "mamp_jax.cli", "train", "--preset", "tiny", "--iterations", "10",
                    "--no-progress", "--out", str(out), "--set", "grid=4", "grid_steps=5", "select_every=0"],
                   check=True, capture_output=True, env=env)
    return json.loads((out / "metrics.json").read_text())["run"], sorted(p.name for p in cache.iterdir())


@pytest.mark.slow
def test_a_second_call_loads_the_programs_the_first_stored(tmp_path):
    cache = tmp_path / "cache"
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}  # the tests' own cache
    env["MAMP_JAX_COMPILATION_CACHE"] = str(cache)
    # Every program stored, however fast it compiled: JAX stores only those that took over 1 s by default, and
    # on a loaded machine a program near that line is stored by one call and not by the other.
    env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    first, stored = _train(tmp_path / "a", cache, env)
    assert first["compilation_cache"] == str(cache)
    assert any(name.endswith("-cache") for name in stored)  # the compiled programs
    second, after = _train(tmp_path / "b", cache, env)
    assert after == stored  # nothing new compiled: every program came from the cache
    a, b = (json.loads((tmp_path / d / "metrics.json").read_text()) for d in "ab")
    assert a["rmse"] == b["rmse"] and a["spurious_pct"] == b["spurious_pct"]  # and the same results

"""The GPU XLA defaults that `mamp`, the experiments and the benchmarks set for their own process."""

import os
import subprocess
import sys
import warnings

import pytest

from mamp_jax import xla_options
from mamp_jax.xla_options import GPU_FLAGS, OPT_OUT, use_gpu_defaults

FLAG = GPU_FLAGS[0]


def test_adds_the_flags_after_the_users_own():
    environ = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    assert use_gpu_defaults(environ) == GPU_FLAGS
    assert environ["XLA_FLAGS"] == f"--xla_force_host_platform_device_count=2 {FLAG}"
    assert use_gpu_defaults(environ) == ()  # a second call adds nothing
    assert environ["XLA_FLAGS"].count(FLAG) == 1


def test_empty_environment_gets_only_the_flags():
    environ = {}
    use_gpu_defaults(environ)
    assert environ["XLA_FLAGS"] == " ".join(GPU_FLAGS)


@pytest.mark.parametrize("value", ["false", "true", "0"])
def test_a_flag_the_user_names_is_left_as_set(value):
    name = FLAG.split("=")[0]
    environ = {"XLA_FLAGS": f"{name}={value}"}
    assert use_gpu_defaults(environ) == ()
    assert environ["XLA_FLAGS"] == f"{name}={value}"


@pytest.mark.parametrize("value", ["0", "false", "OFF", " no "])
def test_opt_out_leaves_xla_flags_alone(value):
    environ = {OPT_OUT: value}
    assert use_gpu_defaults(environ) == ()
    assert "XLA_FLAGS" not in environ
    environ[OPT_OUT] = "1"
    assert use_gpu_defaults(environ) == GPU_FLAGS


def test_after_jax_started_it_changes_nothing_and_warns_only_on_a_gpu(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "")
    monkeypatch.delenv(OPT_OUT, raising=False)
    monkeypatch.setattr(xla_options, "_backends_started", lambda: True)
    monkeypatch.setattr(xla_options, "_on_gpu", lambda: False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert use_gpu_defaults() == ()
    assert os.environ["XLA_FLAGS"] == ""
    monkeypatch.setattr(xla_options, "_on_gpu", lambda: True)
    with pytest.warns(UserWarning, match="already started its backends"):
        assert use_gpu_defaults() == ()
    assert os.environ["XLA_FLAGS"] == ""


def test_backends_started_is_seen_in_this_process():
    import jax.numpy as jnp

    jnp.ones(1).block_until_ready()
    assert xla_options._backends_started()


def test_mamp_sets_the_flags_for_its_process(monkeypatch, tmp_path):
    from mamp_jax import cli

    monkeypatch.setenv("XLA_FLAGS", "")
    monkeypatch.delenv(OPT_OUT, raising=False)
    monkeypatch.setattr(xla_options, "_backends_started", lambda: False)
    assert cli.main(["evaluate", "--run", str(tmp_path / "no_such_run")]) == 2
    assert os.environ["XLA_FLAGS"] == FLAG


def test_cpu_xla_accepts_the_flags_in_a_fresh_process():
    # XLA aborts on a flag it does not know, so this is the check that the CPU build parses them.
    code = ("from mamp_jax import use_gpu_defaults; added = use_gpu_defaults(); import jax.numpy as jnp; "
            "print(' '.join(added), float(jnp.arange(4.0).sum()))")
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", OPT_OUT)}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == [*GPU_FLAGS, "6.0"]


def test_importing_the_library_and_cli_does_not_start_jax():
    # `mamp` sets the flags after its imports: they must not have started JAX's backends yet.
    code = ("import mamp_jax, mamp_jax.cli, mamp_jax.pipeline, mamp_jax.training; "
            "from mamp_jax.xla_options import _backends_started; print(_backends_started())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_fit_on_a_gpu_without_the_flags_warns_once(monkeypatch, tiny_config, two_goal_data):
    from mamp_jax.training import fit, seed_keys

    monkeypatch.setenv("XLA_FLAGS", "")
    monkeypatch.delenv(OPT_OUT, raising=False)
    monkeypatch.setattr(xla_options, "_SHOWN_HINTS_CACHE", set())
    monkeypatch.setattr(xla_options, "_on_gpu", lambda: True)
    config = tiny_config.replace(iterations=2, chunk=2)
    with pytest.warns(UserWarning, match="use_gpu_defaults"):
        fit(config, two_goal_data.dataset, seed_keys(0, 1), progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        xla_options.hint_gpu_defaults()  # once per process
        xla_options._SHOWN_HINTS_CACHE.clear()
        monkeypatch.setenv("XLA_FLAGS", FLAG)
        xla_options.hint_gpu_defaults()  # nothing missing
        monkeypatch.setenv("XLA_FLAGS", "")
        monkeypatch.setenv(OPT_OUT, "0")
        xla_options.hint_gpu_defaults()  # opted out

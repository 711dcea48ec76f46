"""The configuration parts: one frozen dataclass per concern, joined into the flat Config; the execution
options resolved once into the value a trainer is built from."""

import dataclasses
import json

import jax.numpy as jnp
import pytest

from mamp_jax import nn
from mamp_jax.config import PARTS, Config, ExecConfig, NetworkConfig, OptimConfig, field_names, preset
from mamp_jax.execution import Execution, resolve
from mamp_jax.trainer import make_trainer


def test_every_field_belongs_to_exactly_one_part():
    names = [name for part in PARTS for name in part.field_names()]
    assert len(names) == len(set(names))
    assert set(names) | {"method"} == set(field_names())
    assert max(len(part.field_names()) for part in PARTS) <= 14  # a few fields per concern


@pytest.mark.parametrize("method", ["condor", "multi_condor", "continuous", "multi_puma", "stable_node"])
def test_the_parts_of_a_config_join_back_into_it(method):
    config = preset("quick", method)
    parts = [part.of(config) for part in PARTS]
    assert Config.from_parts(*parts, method=method) == config
    assert preset("quick").network == NetworkConfig(hidden=128, n_layers=3, latent_dim=128)
    assert config.execution == ExecConfig()  # the presets leave execution at its defaults
    assert hash(config.optim) == hash(OptimConfig.of(config))  # frozen, hashable


def test_each_part_checks_its_own_fields():
    with pytest.raises(ValueError, match=r"invalid config: hidden=0 \(must be >= 1\)"):
        NetworkConfig(hidden=0)
    with pytest.raises(ValueError, match="loss_scale=3"):
        ExecConfig(loss_scale=3.0)
    with pytest.raises(ValueError, match="window=1"):
        OptimConfig(window=1)
    with pytest.raises(ValueError, match="must be int, got str"):
        NetworkConfig(hidden="big")
    with pytest.raises(TypeError, match="not a configuration part"):
        Config.from_parts(Config())
    # The checks that span parts stay with the joined config.
    with pytest.raises(ValueError, match="has a single attractor"):
        Config.from_parts(NetworkConfig(), method="condor").replace(n_goals=2)


def test_a_run_saved_as_a_flat_config_loads_into_the_parts():
    saved = {"method": "multi_condor", "hidden": 64, "latent_dim": 64, "latent_dynamics": "gaussian",
             "n_goals": 3, "iterations": 500, "lean_norm_gelu": True, "threshold": 2.0}  # a bool, as saved once
    config = Config.from_dict(json.loads(json.dumps(saved)))
    assert config.network.hidden == 64 and config.data.n_goals == 3 and config.optim.iterations == 500
    assert config.execution.lean_norm_gelu == "on" and config.evaluation.threshold == 2.0
    assert json.loads(config.to_json()) == dataclasses.asdict(config)  # and it saves flat again


def test_execution_is_resolved_for_a_backend_and_a_model_count():
    condor = preset("condor")
    assert resolve(condor, "gpu", 1).deferred_grads and not resolve(condor, "gpu", 64).deferred_grads
    assert not resolve(condor, "cpu", 1).deferred_grads
    half = condor.replace(activation_dtype="float16")
    one, many = resolve(half, "gpu", 1), resolve(half, "gpu", 64)
    assert one.loss_scaling and one.layers.dtype == jnp.float16 and one.layers.align == 8
    assert one.layers.lean_norm_gelu and not many.layers.lean_norm_gelu
    assert not one.deferred_grads  # the tape records float32 layers
    assert resolve(condor, "cpu") == Execution()  # float32 everything on a CPU
    assert ExecConfig(activation_dtype="float16").resolve("gpu", 1, "multi_condor") == one
    assert resolve(preset("tiny", "stable_node"), "gpu", 1).deferred_grads is False


def test_a_trainer_is_built_from_the_execution_it_is_given(tiny_config):
    config = tiny_config.replace(activation_dtype="float16")
    gpu_one = resolve(config, "gpu", 1)
    assert make_trainer(config, 2, execution=gpu_one).layers == gpu_one.layers  # whatever this machine is
    assert make_trainer(config, 2, execution=resolve(config, "gpu", 64)).layers.lean_norm_gelu is False
    assert make_trainer(tiny_config, 2).layers == nn.FLOAT32

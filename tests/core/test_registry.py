"""The method registry: every --method is one spec, and the package asks the spec instead of the name."""

import dataclasses
import re
from pathlib import Path

import pytest

from mamp_jax.config import METHODS, Config, is_multi_goal, preset
from mamp_jax.registry import MethodSpec, method_names, method_spec, register

PACKAGE = Path(__file__).resolve().parents[2] / "mamp_jax"


def test_every_method_is_registered_with_valid_settings():
    fields = {f.name for f in dataclasses.fields(Config)}
    assert list(METHODS) == list(method_names())
    for name in method_names():
        spec = method_spec(name)
        assert spec.settings["method"] == name and set(spec.settings) <= fields, name
        config = preset("tiny", name)
        assert config.method == name
        assert (config.n_goals >= 2) == spec.multi_goal, name  # multi-goal presets get 2 goals at least


def test_traits_select_the_families():
    assert method_names(family="condor") == ("condor", "multi_condor", "multi_condor_no_tf",
                                             "multi_condor_stability_tf", "multi_condor_bc")
    assert method_names(latent_goals=True) == method_names(family="condor")[1:]
    assert method_names(demonstrations=False) == ("continuous",)
    assert [n for n in method_names() if not is_multi_goal(n)] == ["condor", "continuous", "puma"]


def test_unknown_and_duplicate_methods_are_refused():
    with pytest.raises(ValueError, match=r"unknown method 'multi_condr'; did you mean 'multi_condor'\?"):
        method_spec("multi_condr")
    with pytest.raises(ValueError, match="already registered"):
        register(MethodSpec("condor", "condor", "one"))
    with pytest.raises(ValueError, match="family 'mystery'"):
        MethodSpec("x", "mystery", "one")
    with pytest.raises(TypeError):
        method_spec("condor").settings["mapping_weight"] = 1.0  # read-only


def test_no_module_spells_out_a_family_of_method_names():
    # A tuple or list of two or more method names outside the registry is a second definition of a family.
    names = "|".join(method_names())
    literal = re.compile(rf"[(\[]\s*\"({names})\"\s*,\s*\"({names})\"")
    found = [f"{p.relative_to(PACKAGE)}" for p in PACKAGE.rglob("*.py")
             if p.name != "registry.py" and literal.search(p.read_text())]
    assert not found, found

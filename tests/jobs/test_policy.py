"""The trained-policy API: mamp_jax.train returns a Policy, mamp_jax.load reads one back, and both work
inside the user's jit, vmap and grad, in data units, over any leading batch axes."""

import json
import re
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mamp_jax as mj
from mamp_jax.data.types import denormalize
from mamp_jax.methods import build_model

ROOT = Path(__file__).resolve().parents[2]
DATA = "synthetic:two_goals?n_points=60"


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("policy") / "run"
    policy = mj.train(DATA, preset="tiny", iterations=40, seeds=2, seed=3, out=out, progress=False, grid=8,
                      grid_steps=20)
    return policy, out


def test_train_returns_the_policy_that_load_reads_back(trained):
    policy, out = trained
    again = mj.load(out)
    assert isinstance(policy, mj.Policy) and policy.seed == again.seed == 3
    assert (policy.method, policy.dim, policy.data) == ("multi_condor", 2, DATA)
    for a, b in zip(jax.tree.leaves(policy), jax.tree.leaves(again)):
        np.testing.assert_array_equal(a, b)
    assert mj.load(out, seed=4).seed == 4
    metrics = json.loads((out / "metrics.json").read_text())
    assert policy.metrics["rmse"] == metrics["rmse"]["per_seed"][0]
    assert mj.load(out, seed=4).metrics["rmse"] == metrics["rmse"]["per_seed"][1]


def test_policy_is_in_data_units_and_matches_the_model_functions(trained):
    policy, out = trained
    params, config, _ = mj.load_run(out)
    first = jax.tree.map(lambda a: jnp.asarray(a[0]), params)
    model = build_model(config, 2)
    x = jnp.array([[20.0, 70.0], [80.0, 30.0]])
    np.testing.assert_allclose(policy.velocity(x), model.velocity(first, x), rtol=1e-6)
    np.testing.assert_allclose(policy.step(x), model.policy(first, x), rtol=1e-6)
    s = first.stats
    np.testing.assert_allclose(policy.goals, denormalize(s.goals, s.x_min, s.x_max), rtol=1e-6)
    assert policy.goals.shape == (2, 2)
    # data units: the goals lie inside the workspace box of the demonstrations (0..100 mm)
    assert np.all((policy.goals > 0) & (policy.goals < 100))


def test_rollout_steps_the_policy_over_any_leading_axes(trained):
    policy, _ = trained
    x0 = jnp.array([[[20.0, 70.0], [80.0, 30.0], [50.0, 50.0]]] * 2)  # (2, 3, 2)
    path = policy.rollout(x0, 5)
    assert path.shape == (6, 2, 3, 2)
    np.testing.assert_array_equal(path[0], x0)
    np.testing.assert_allclose(path[1], policy.step(x0), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(path[5], policy.step(policy.step(policy.step(policy.step(path[1])))),
                               rtol=1e-5, atol=1e-4)


def test_policy_goes_through_jit_vmap_and_grad(trained):
    policy, _ = trained
    x = jax.random.uniform(jax.random.key(1), (7, 2), minval=10.0, maxval=90.0)
    eager = policy.velocity(x)  # op by op, outside any jit
    np.testing.assert_allclose(jax.jit(policy.velocity)(x), eager, rtol=1e-5, atol=1e-6)

    @jax.jit
    def speed(pol, states):  # the policy as an argument of the user's own jit: a pytree of arrays
        return jnp.linalg.norm(pol.velocity(states), axis=-1)

    np.testing.assert_allclose(speed(policy, x), np.linalg.norm(eager, axis=-1), rtol=1e-5)
    np.testing.assert_allclose(jax.jit(jax.vmap(policy.velocity))(x), eager, rtol=1e-5, atol=1e-6)
    jac = jax.jit(jax.jacfwd(policy.velocity))(x[0])
    eps = 1e-2
    step = jnp.array([eps, 0.0])
    velocity = jax.jit(policy.velocity)
    numeric = (velocity(x[0] + step) - velocity(x[0] - step)) / (2 * eps)
    np.testing.assert_allclose(jac[:, 0], numeric, rtol=2e-2, atol=1e-4)
    # gradients with respect to the parameters too (fine-tuning in a user's pipeline)
    grads = jax.jit(jax.grad(lambda pol: jnp.sum(pol.velocity(x) ** 2)))(policy)
    assert isinstance(grads, mj.Policy)
    assert any(float(jnp.abs(g).max()) > 0 for g in jax.tree.leaves(grads.params.net))


def test_policy_is_immutable_and_checks_its_input(trained):
    policy, _ = trained
    with pytest.raises(AttributeError):
        policy.seed = 9
    with pytest.raises(ValueError, match=r"x: shape \(4, 3\); expected \(\.\.\., 2\)"):
        policy.velocity(jnp.zeros((4, 3)))
    with pytest.raises(ValueError, match="steps -1"):
        policy.rollout(jnp.zeros((2,)), -1)


def test_load_picks_seeds_by_number_or_best(trained, tmp_path):
    _, out = trained
    with pytest.raises(ValueError, match=r"seed 7: run .* holds seeds 3\.\.4"):
        mj.load(out, seed=7)
    with pytest.raises(ValueError, match="select 'last'"):
        mj.load(out, select="last")
    # the best seed: fewer spurious starts first, then the lower RMSE
    metrics = json.loads((out / "metrics.json").read_text())
    for spurious, rmse, best in (([5.0, 0.0], [1.0, 2.0], 4), ([0.0, 0.0], [1.0, 2.0], 3), ([0.0, 0.0], [3.0, 2.0], 4)):
        metrics["spurious_pct"]["per_seed"], metrics["rmse"]["per_seed"] = spurious, rmse
        (out / "metrics.json").write_text(json.dumps(metrics))
        assert mj.load(out, select="best").seed == best


def test_the_readme_snippet_loads_a_run_and_jits_the_velocity(trained, tmp_path):
    _, out = trained
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", readme, flags=re.S)
    snippet = next(b for b in blocks if "mj.load(" in b)
    assert len(snippet.strip().splitlines()) <= 10
    code = snippet.replace('"runs/multi_condor-synthetic_two_goals"', repr(str(out)))
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    assert namespace["v"].shape == (2, 2) and namespace["path"].shape == (501, 2, 2)
    np.testing.assert_allclose(namespace["v"], namespace["policy"].velocity(namespace["x"]), rtol=1e-5, atol=1e-6)


def test_the_example_script_runs_on_a_saved_run(trained, tmp_path):
    _, out = trained
    fig = tmp_path / "paths.png"
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "policy_rollouts.py"), "--run", str(out),
                           "--starts", "16", "--steps", "50", "--fig", str(fig)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert len(re.findall(r"^goal \d at .*spectral radius", proc.stdout, flags=re.M)) == 2
    assert re.search(r"\d+ of 16 starts end within 1 % of the diagonal", proc.stdout)
    assert fig.stat().st_size > 10_000


@pytest.mark.slow
@pytest.mark.parametrize("method, data", [("stacked_condor", DATA), ("stable_node", DATA),
                                          ("continuous", "shape:ellipse"), ("puma", "poses:two_poses")])
def test_every_method_loads_as_a_policy_that_steps_like_its_model(method, data, tmp_path):
    out = tmp_path / method
    policy = mj.train(data, method=method, preset="tiny", iterations=20, out=out, progress=False, grid=4,
                      grid_steps=5)
    params, config, _ = mj.load_run(out)
    first = jax.tree.map(lambda a: jnp.asarray(a[0]), params)
    low, high = policy.bounds
    x = jnp.stack([low + 0.3 * (high - low), low + 0.7 * (high - low)])
    if policy.dim == 7:  # R^3 x S^3: unit quaternions
        x = x.at[:, 3:].set(jnp.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]]))
    model = build_model(config, policy.dim)
    np.testing.assert_allclose(jax.jit(policy.step)(x), model.policy(first, x), rtol=1e-5, atol=1e-5)
    path = policy.rollout(x, 3)
    assert path.shape == (4, 2, policy.dim) and np.all(np.isfinite(path))
    assert policy.method == method and policy.goals.shape[-1] == policy.dim

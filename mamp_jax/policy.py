"""A trained model as one value: :class:`Policy`, from a run folder (:func:`load`) or from :func:`mamp_jax.train`.

A policy holds one model's parameters and what it needs to use them (config, state dimension), and works in
the user's data units: ``policy.velocity(x)``, ``policy.step(x)``, ``policy.rollout(x0, steps)``,
``policy.goals``. It is an immutable pytree (the parameters are its leaves, the rest static), so it passes
through ``jax.jit``, ``jax.vmap`` and ``jax.grad`` like an array, and every method is a pure function of
it and its arguments, batched over leading axes of ``x``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from pathlib import Path
from types import MappingProxyType
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import jsonio
from .checkpoint import load_run
from .config import Config
from .data.types import denormalize, normalize
from .model import Model, Params, stepper

# Per-seed metrics that rank the seeds of a run for ``select="best"``: fewer failed grid starts first,
# then the better imitation (the first of these a run has).
_FAILURE_KEYS = ("spurious_pct", "converged_spurious_pct")
_ERROR_KEYS = ("rmse", "chamfer_mean", "orientation_rmse_deg")


@functools.lru_cache(maxsize=64)
def _model(config: Config, dim: int) -> Model:
    # One model object per (config, dim), so policies of one run share their jitted functions' cache entries.
    from .methods import build_model

    return build_model(config, dim)


@dataclasses.dataclass(frozen=True)
class Policy:
    """One trained model in data units. Build one with :func:`load` or :func:`mamp_jax.train`.

    Attributes:
        params: the model's parameters (one seed: no leading run axis), in the model's own structure.
        config: the run's :class:`~mamp_jax.Config`.
        dim: the state dimension.
        seed: the training seed of this model.
        run_dir: the run folder it was loaded from (``None`` if it was built in memory).
        data: the data spec it was trained on (``None`` if unknown).
    """

    params: Params
    config: Config
    dim: int
    seed: int = 0
    run_dir: str | None = None
    data: str | None = None
    metrics_json: str = "{}"  # this seed's metrics, as JSON text (static and hashable; see ``metrics``)

    @property
    def method(self) -> str:
        """The learning method (``config.method``)."""
        return self.config.method

    @property
    def model(self) -> Model:
        """The pure model functions (normalised and data units) the policy calls with ``params``."""
        return _model(self.config, self.dim)

    @property
    def metrics(self) -> MappingProxyType:
        """This seed's evaluation when the run was trained: ``{name: value}`` (read-only)."""
        return MappingProxyType(json.loads(self.metrics_json))

    @property
    def goals(self) -> jax.Array:
        """``(n_goals, dim)`` goals in data units (for a contour: its samples)."""
        return denormalize(jnp.reshape(self.params.stats.goals, (-1, self.dim)), *self.bounds)

    @property
    def bounds(self) -> tuple[jax.Array, jax.Array]:
        """``(x_min, x_max)``: the workspace box in data units, ``(dim,)`` each."""
        s = self.params.stats
        return jnp.reshape(s.x_min, (-1, self.dim))[0], jnp.reshape(s.x_max, (-1, self.dim))[0]

    def _check(self, x, name: str = "x") -> jax.Array:
        x = jnp.asarray(x)
        if x.ndim < 1 or x.shape[-1] != self.dim:
            raise ValueError(f"{name}: shape {tuple(x.shape)}; expected (..., {self.dim}) states of this "
                             f"{self.dim}-D policy")
        return x

    def velocity(self, x) -> jax.Array:
        """``(..., dim) -> (..., dim)``: the displacement of one step from ``x`` (data units per step)."""
        return self.model.velocity(self.params, self._check(x))

    def step(self, x) -> jax.Array:
        """``(..., dim) -> (..., dim)``: the next state, ``x + velocity(x)`` kept in the workspace box."""
        return self.model.policy(self.params, self._check(x))

    def encode(self, x) -> jax.Array:
        """``(..., dim) -> (..., latent_dim)``: the latent state ``psi(x)``."""
        return self.model.encode(self.params, self._check(x))

    def rollout(self, x0, steps: int) -> jax.Array:
        """``(..., dim) -> (steps + 1, ..., dim)``: the path from ``x0`` (included) over ``steps`` steps."""
        from .rollout import rollout

        x0 = self._check(x0, "x0")
        if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 0:
            raise ValueError(f"steps {steps!r}: a whole number >= 0")
        box = self.bounds
        path = rollout(stepper(self.model, self.params), normalize(x0, *box), int(steps), self.model.unroll(1))
        return denormalize(path, *box)


jax.tree_util.register_dataclass(
    Policy, data_fields=["params"], meta_fields=["config", "dim", "seed", "run_dir", "data", "metrics_json"])


def _seed_metrics(metrics: dict, index: int, n_seeds: int) -> dict:
    """The entries of a run's ``metrics.json`` for one of its ``n_seeds`` models: ``{name: value}``."""
    out: dict[str, Any] = {}
    for name, entry in metrics.items():
        values = entry.get("per_seed") if isinstance(entry, dict) and name != "goal_stability" else None
        if isinstance(values, list) and len(values) == n_seeds:
            out[name] = values[index]
    if "goal_stability" in metrics and isinstance(metrics["goal_stability"].get("per_seed"), list):
        stable = metrics["goal_stability"]["per_seed"]
        if len(stable) == n_seeds:
            out["goals_stable"] = stable[index]
    return out


def _best_index(metrics: dict, n_seeds: int, run_dir) -> int:
    def per_seed(keys):
        for key in keys:
            values = metrics.get(key, {}).get("per_seed") if isinstance(metrics.get(key), dict) else None
            if isinstance(values, list) and len(values) == n_seeds:
                return [math.inf if v is None else float(v) for v in values]
        return [0.0] * n_seeds

    failures, errors = per_seed(_FAILURE_KEYS), per_seed(_ERROR_KEYS)
    if failures == [0.0] * n_seeds and errors == [0.0] * n_seeds and not metrics:
        raise ValueError(f"run {run_dir}: no metrics.json to pick the best seed from; pass seed=K instead")
    return min(range(n_seeds), key=lambda i: (failures[i], errors[i], i))


def load(run_dir, seed: int | None = None, select: str = "first") -> Policy:
    """The :class:`Policy` of one model of the run folder ``run_dir`` (written by ``mamp train`` or
    :func:`mamp_jax.train`).

    A run trained with ``--seeds N`` holds N models, seeds ``S .. S + N - 1`` (``S`` its ``--seed``).
    ``seed`` picks one by its seed number; otherwise ``select`` does: ``"first"`` (seed ``S``) or
    ``"best"`` (fewest spurious grid starts in its ``metrics.json``, then the lowest imitation error)."""
    if select not in ("first", "best"):
        raise ValueError(f"select {select!r}: 'first' or 'best'")
    params, config, meta = load_run(run_dir)
    n_seeds = int(np.shape(params.stats.x_min)[0])  # saved params always carry the leading run axis
    first = int(meta.get("seed", 0))
    metrics_path = Path(run_dir) / "metrics.json"
    metrics = {}
    if metrics_path.is_file():
        try:
            metrics = json.loads(metrics_path.read_text())
        except json.JSONDecodeError as err:
            raise ValueError(f"run {run_dir}: metrics.json is not valid JSON ({err})") from None
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not first <= seed < first + n_seeds:
            raise ValueError(f"seed {seed!r}: run {run_dir} holds seeds {first}..{first + n_seeds - 1}")
        index = int(seed) - first
    elif select == "best":
        index = _best_index(metrics, n_seeds, run_dir)
    else:
        index = 0
    one = jax.tree.map(lambda a: jnp.asarray(a[index]), params)
    dim = int(np.shape(params.stats.x_min)[-1])
    return Policy(one, config, dim, first + index, str(run_dir), meta.get("data"),
                  jsonio.dumps(_seed_metrics(metrics, index, n_seeds), sort_keys=True))


__all__ = ["Policy", "load"]

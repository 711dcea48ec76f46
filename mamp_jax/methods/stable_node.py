"""Baseline: StableNODE (Sochopoulos et al., 2024), as described in the thesis' section 4.2.

A bijection ``phi`` built from affine coupling layers maps the (normalised) task state to a latent state
``x``; there a nominal field ``f_theta(x)`` is corrected by ``u(x)`` so that a learned Lyapunov candidate
``V_theta`` decreases exponentially, and ``phi^-1`` maps back. Training fits the corrected field as a
neural ODE (diffrax) to demonstration windows.

Choices where the description leaves room (all documented here and in the README):

- One bijection: input map ``phi``, output map ``phi^-1``, so the task-space field
  ``y -> phi^-1(phi(y) + f_hat(phi(y)))`` is a function of the state alone (the grid evaluation and the
  policy need that).
- Several attractors: ``V_theta(x) = (1 + softplus(h_theta(x))) * prod_g |x - phi(goal_g)|^2``, zero at
  every goal and positive elsewhere. Between the goals such a ``V`` necessarily has other critical points
  (saddles), where ``grad V = 0 < V``: the correction ``grad V / |grad V|^2`` is singular there. That is
  the structural weakness of a Lyapunov construction with several minima that the thesis' Table 1 shows.
- Goals as equilibria: the nominal field is multiplied by ``P / (P + 1e-3)``, ``P = prod_g |x - x_g|^2``,
  so it vanishes at every goal (as Kolter and Manek shift ``f`` so that ``f(0) = 0``); near a goal the
  correction then gives ``x_dot ~ -alpha / 2 (x - x_g)``.
- The correction: ``u = 0`` where ``L = grad V . f + alpha V <= 0``; else
  ``u = -grad V L / (|grad V|^2 + delta) + eps * min(L / s, 1) * f``. With ``eps = 0`` (default)
  ``grad V . (f + u) = -alpha V`` wherever the correction acts (up to ``delta``): exponential decrease by
  construction. The thesis prints the middle branch as ``eps s L f``, which is discontinuous at ``L = s``
  unless ``s = 1``; ``eps min(L / s, 1) f`` is the continuous reading.
- The neural ODE is integrated by Tsit5 (diffrax's tableau) at a constant step of 1, one step per
  demonstration step, as a ``lax.scan`` of fixed length with the stages written out
  (:func:`fixed_step_solve`) instead of ``diffeqsolve``: the same steps, but no while loop of unknown trip
  count, whose stopping test makes a GPU wait for the host at every step (10x slower when processes share
  the GPU; benchmarks/RESULTS.md).
"""

from __future__ import annotations

from collections.abc import Sequence

import diffrax
import flax.linen as fnn
import jax
import jax.numpy as jnp
import numpy as np

from .. import losses, nn
from ..config import Config
from ..model import Model, Params, data_unit_functions
from .condor import Method, sample_windows

__all__ = ["Coupling", "corrected_field", "fixed_step_solve", "make_lyapunov", "make_stable_node"]

_GATE = 1e-3  # product of squared latent distances to the goals below which the nominal field fades out


class _MLP(fnn.Module):
    widths: Sequence[int]
    out: int

    @fnn.compact
    def __call__(self, x):
        for w in self.widths:
            x = jnp.tanh(fnn.Dense(w)(x))
        return fnn.Dense(self.out, kernel_init=fnn.initializers.zeros)(x)  # starts as the identity / zero


class Coupling(fnn.Module):
    """Affine coupling layers ``x_b -> x_b * exp(s(x_a)) + t(x_a)``, masks alternating over coordinates."""

    dim: int
    n_layers: int
    hidden: int

    def setup(self):
        self.nets = [_MLP((self.hidden, self.hidden), 2 * self.dim) for _ in range(self.n_layers)]

    def _mask(self, k):
        return (jnp.arange(self.dim) % 2 == k % 2).astype(jnp.float32)

    def _scale_shift(self, k, x_fixed):
        out = self.nets[k](x_fixed)
        return jnp.tanh(out[..., : self.dim]), out[..., self.dim:]  # bounded log-scale keeps it invertible

    def __call__(self, y):
        for k in range(self.n_layers):
            m = self._mask(k)
            s, t = self._scale_shift(k, m * y)
            y = m * y + (1 - m) * (y * jnp.exp(s) + t)
        return y

    def inverse(self, x):
        for k in reversed(range(self.n_layers)):
            m = self._mask(k)
            s, t = self._scale_shift(k, m * x)
            x = m * x + (1 - m) * ((x - t) * jnp.exp(-s))
        return x


def corrected_field(f, grad_v, v, *, alpha: float, s: float, eps: float, delta: float = 1e-8):
    """``f + u`` for one state: nominal velocity ``f``, Lyapunov gradient ``grad_v`` and value ``v``."""
    lyapunov = jnp.dot(grad_v, f) + alpha * v
    projection = -grad_v * lyapunov / (jnp.dot(grad_v, grad_v) + delta) + eps * jnp.minimum(lyapunov / s, 1.0) * f
    return f + jnp.where(lyapunov > 0, projection, 0.0)


def fixed_step_solve(field, y0, n_steps: int, tableau=diffrax.Tsit5.tableau, unroll: int | bool = 1):
    """The states at ``t = 1 .. n_steps`` of the autonomous ODE ``dy/dt = field(y)`` from ``y0`` at ``t = 0``,
    by the explicit Runge-Kutta method of ``tableau`` (default diffrax's Tsit5) at ``dt = 1``:
    ``(n_steps, *y0.shape)``, what ``diffeqsolve(ODETerm, Tsit5(), dt0=1.0, saveat=SaveAt(ts=1..n_steps))``
    gives. A fixed-length scan with the stages written out, so the program has no loop of unknown trip
    count (diffeqsolve's steps and Tsit5's stages are while loops); reverse mode differentiates through
    the steps, like diffrax's default adjoint."""
    b = [float(w) for w in np.asarray(tableau.b_sol)]
    while b and b[-1] == 0.0:  # a first-same-as-last stage only serves the error estimate: not needed
        b.pop()
    a_lower = [[float(w) for w in np.asarray(row)] for row in tableau.a_lower]

    def step(y, _):
        stages = [field(y)]
        for row in a_lower[:len(b) - 1]:
            stages.append(field(y + sum(w * k for w, k in zip(row, stages) if w != 0.0)))
        y_next = y + sum(w * k for w, k in zip(b, stages) if w != 0.0)
        return y_next, y_next

    _, ys = jax.lax.scan(step, y0, None, length=n_steps, unroll=unroll)
    return ys


def make_lyapunov(config: Config, dim: int):
    """``V(params, x, latent_goals) -> scalar``: the learned Lyapunov candidate of one latent state."""
    shape = _MLP((config.flow_hidden,), 1)

    def lyapunov(params, x, goals):
        distances = jnp.prod(jnp.sum((x - goals) ** 2, axis=-1))
        return (1.0 + jax.nn.softplus(shape.apply({"params": params.net["v"]}, x)[0])) * distances

    return lyapunov


def make_stable_node(config: Config, dim: int) -> Method:
    flow = Coupling(dim, config.flow_layers, config.flow_hidden)
    nominal = _MLP((config.flow_hidden, config.flow_hidden), dim)
    shape = _MLP((config.flow_hidden,), 1)
    lyapunov = make_lyapunov(config, dim)

    def init(key, stats) -> Params:
        k1, k2, k3 = jax.random.split(key, 3)
        x = jnp.zeros((dim,))
        # The nominal field starts small and random (zero output init would make it vanish everywhere).
        f_vars = nominal.init(k2, x)["params"]
        last = sorted(k for k in f_vars if k.startswith("Dense"))[-1]
        f_vars[last]["kernel"] = 0.1 * jax.random.normal(k2, f_vars[last]["kernel"].shape)
        net = {"flow": flow.init(k1, x)["params"], "f": f_vars, "v": shape.init(k3, x)["params"]}
        return Params(net, stats)

    def to_latent(params, z):
        return flow.apply({"params": params.net["flow"]}, z)

    def from_latent(params, x):
        return flow.apply({"params": params.net["flow"]}, x, method=Coupling.inverse)

    def latent_goals(params):
        return to_latent(params, params.stats.goals)

    def latent_field(params, x, latent_goals_=None):
        goals = latent_goals(params) if latent_goals_ is None else latent_goals_
        speed = jnp.max(jnp.abs(jnp.concatenate([params.stats.vel_min, params.stats.vel_max])))

        def one(point):
            # The nominal field is gated to vanish at every goal, so the goals are equilibria of f + u.
            closeness = jnp.prod(jnp.sum((point - goals) ** 2, axis=-1))
            gate = closeness / (closeness + _GATE)
            f = speed * gate * nominal.apply({"params": params.net["f"]}, point)
            v, grad_v = jax.value_and_grad(lyapunov, argnums=1)(params, point, goals)
            return corrected_field(f, grad_v, v, alpha=config.lyapunov_rate, s=config.correction_band,
                                   eps=config.correction_eps)

        flat = x.reshape(-1, dim)
        return jax.vmap(one)(flat).reshape(x.shape)

    # Its goals are equilibria by the Lyapunov correction: no anchors (the arguments are accepted and unused).
    def step_with_latent(params, z, anchors=None):
        x = to_latent(params, z)
        return x, from_latent(params, x + latent_field(params, x))

    def step_normalized(params, z, anchors=None):
        return step_with_latent(params, z)[1]

    def velocity_normalized(params, z, anchors=None):
        return step_normalized(params, z) - z

    encode, velocity, policy = data_unit_functions(to_latent, step_normalized)

    model = Model(init, to_latent, velocity_normalized, step_normalized, step_with_latent, latent_field,
                  latent_goals, lambda params: None, encode, velocity, policy, config, dim, nn.FLOAT32)
    n_steps = config.window - 1

    def loss(net, stats, key, data, step=0):
        params = Params(net, stats)
        windows = sample_windows(key, data, config.batch_size)
        goals = latent_goals(params)
        latent = fixed_step_solve(lambda x: latent_field(params, x, goals), to_latent(params, windows[:, 0]),
                                  n_steps, unroll=config.unroll)
        predicted = from_latent(params, latent)  # (window - 1, batch, dim)
        imitation = losses.window_mse(predicted, windows)
        return imitation, {"loss": imitation, "imitation": imitation}

    return Method(model, loss)

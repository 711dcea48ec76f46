"""Encoder psi, decoder phi and the gain network, wrapped as pure functions.

Layout follows CONDOR: every hidden Dense layer is followed by LayerNorm and GELU; the encoder's last
layer has no LayerNorm (its output is the latent state); the decoder and the gain network first
normalise the latent state they read.

Each network is defined once, as a layer sequence (:func:`_encoder`, :func:`_decoder`, :func:`_gains`)
over two layer functions, ``dense`` and ``norm``. The Flax modules run it through Flax layers (their
parameters, and the float32 forward pass); a :class:`mamp_jax.tape.Tape` runs it through tapped layers, and
the aligned path (:func:`_run_aligned`) through padded ones.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

# CONDOR was tuned with PyTorch's default Linear initialisation: weights and biases uniform in
# +-1/sqrt(fan_in). Using it keeps the published hyperparameters meaningful.
_kernel_init = nn.initializers.variance_scaling(1.0 / 3.0, "fan_in", "uniform")


def _bias_init(fan_in: int):
    bound = 1.0 / fan_in**0.5
    return lambda key, shape, dtype=jnp.float32: jax.random.uniform(key, shape, dtype, -bound, bound)


def _dense(features: int, fan_in: int, dtype=None, name: str | None = None) -> nn.Dense:
    return nn.Dense(features, dtype=dtype, kernel_init=_kernel_init, bias_init=_bias_init(fan_in), name=name)


@dataclasses.dataclass(frozen=True)
class Layers:
    """How the networks compute their layers: the same function, only speed and rounding differ.

    Attributes:
        dtype: the layers' computation dtype from float32 parameters (``jnp.bfloat16``, ``jnp.float16``);
            ``None``: float32 through the Flax modules (evaluation, and training by default). The outputs
            are float32 either way, so the latent field, Euler steps and losses downstream stay float32.
        output_dtype: the dtype of each network's last layer instead (e.g. float32: the latent state and the
            decoded output are then not rounded to bfloat16, whose 8-bit mantissa cannot resolve the small
            differences a field near its goal is made of); ``None``: ``dtype``.
        align, fold_bias, lean_norm_gelu: with ``dtype`` set, the padded layer path (:func:`_run_aligned`).
        tape: a :class:`mamp_jax.tape.Tape` that every layer is recorded on (deferred weight gradients), or
            ``None``. Tapped networks are float32 and must not run inside a ``lax`` loop body.
    """

    dtype: Any = None
    output_dtype: Any = None
    align: int = 1
    fold_bias: bool = False
    lean_norm_gelu: bool = False
    tape: Any = None

    def __post_init__(self):
        if self.align < 1:
            raise ValueError(f"Layers.align: {self.align}; expected at least 1")
        if self.tape is not None and self.dtype is not None:
            raise ValueError(f"Layers: a tape records float32 layers, not dtype={self.dtype}")

    def replace(self, **changes) -> Layers:
        return dataclasses.replace(self, **changes)


FLOAT32 = Layers()


def _last(module) -> Any:
    """The dtype of ``module``'s last layer."""
    return module.dtype if module.output_dtype is None else module.output_dtype


class _Declared:
    """The parameter dict a layer sequence reads inside a Flax module: none, each Flax layer holds its own."""

    def __getitem__(self, name):
        return None


def _flax_layers(module):
    """``(dense, norm)`` layer functions that create ``module``'s Flax layers, named by their path's last part
    (``Dense_0``, ``LayerNorm_0``, ...), in ``module.dtype`` (the last dense layer in ``module.output_dtype``)."""

    def dense(_, x, path, width, last=False):
        return _dense(width, x.shape[-1], _last(module) if last else module.dtype, name=path[-1])(x)

    def norm(_, x, path):
        return nn.LayerNorm(dtype=module.dtype, name=path[-1])(x)

    return dense, norm


class Encoder(nn.Module):
    """psi: ``(..., dim) -> (..., latent_dim)``."""

    hidden: Sequence[int]
    latent_dim: int
    linear_output: bool = False  # CONDOR ends with GELU; a linear output can reach negative latent values
    dtype: Any = None  # the layers' computation dtype (None: that of the inputs and parameters)
    output_dtype: Any = None  # the last layer's (None: dtype)

    @nn.compact
    def __call__(self, x):
        return _encoder(_Declared(), x, *_flax_layers(self), self.hidden, self.latent_dim, self.linear_output)


class Decoder(nn.Module):
    """phi: ``(..., latent_dim) -> (..., out_dim)``, the normalised task-space velocity."""

    hidden: Sequence[int]
    out_dim: int
    dtype: Any = None
    output_dtype: Any = None

    @nn.compact
    def __call__(self, y):
        return _decoder(_Declared(), y, *_flax_layers(self), self.hidden, self.out_dim)


class GainNet(nn.Module):
    """alpha(y) in ``(0, 1)^latent_dim``, scaled to the configured bounds by the latent field."""

    latent_dim: int
    dtype: Any = None
    output_dtype: Any = None

    @nn.compact
    def __call__(self, y):
        return _gains(_Declared(), y, *_flax_layers(self), self.latent_dim)


class BetaNet(nn.Module):
    """beta(|y|^2) in ``(0, 1)``: the radial gain of the unit-circle field, from the latent norm only."""

    hidden: int = 16

    @nn.compact
    def __call__(self, y):
        norm2 = jnp.sum(y**2, axis=-1, keepdims=True)
        h = nn.gelu(_dense(self.hidden, 1)(norm2))
        return nn.sigmoid(_dense(1, self.hidden)(h))


def build(hidden: int, n_layers: int, latent_dim: int, dim: int, adaptive_gains: bool, linear_output: bool = False,
          beta_net: bool = False, layers: Layers = FLOAT32):
    """Returns ``(init, encode, decode, gains, beta)`` pure functions over a dict of Flax variables, computed
    as ``layers`` says (:class:`Layers`; the parameters and the function are the same for every choice).

    ``layers.align`` > 1 (with ``layers.dtype``, mixed-precision training): each network pads its
    input's rows and every layer's width to multiples of ``align`` once, computes on the padded shapes and
    slices its output (:func:`_run_aligned`): the same function, but float16 / bfloat16 GEMMs whose
    dimensions are multiples of 8 need no pad kernel around each of them (XLA adds one for the tensor
    cores; the condor preset's width 300 and 250 states are not multiples of 8). ``fold_bias`` (with
    ``align`` > 1): each dense layer whose input has padded columns carries its bias in its kernel against a
    column of ones there, so the backward pass gets the bias gradient from the weight-gradient GEMM instead
    of a column reduction. ``lean_norm_gelu`` (with ``align`` > 1): the LayerNorms and the hidden layers'
    GELU(LayerNorm(.)) get a hand-written backward pass that keeps only their input (:func:`_lean_norm`)."""
    encoder = Encoder(hidden=(hidden,) * (n_layers - 1), latent_dim=latent_dim, linear_output=linear_output)
    decoder = Decoder(hidden=(hidden,) * (n_layers - 1), out_dim=dim)
    gain_net = GainNet(latent_dim=latent_dim)
    beta_module = BetaNet()

    def init(key):
        k_enc, k_dec, k_gain = jax.random.split(key, 3)
        k_beta = jax.random.fold_in(key, 1)  # a separate stream: the other networks' init is unchanged
        net = {
            "encoder": encoder.init(k_enc, jnp.zeros((dim,)))["params"],
            "decoder": decoder.init(k_dec, jnp.zeros((latent_dim,)))["params"],
        }
        if adaptive_gains:
            net["gains"] = gain_net.init(k_gain, jnp.zeros((latent_dim,)))["params"]
        if beta_net:
            net["beta"] = beta_module.init(k_beta, jnp.zeros((latent_dim,)))["params"]
        return net

    dtype, tape = layers.dtype, layers.tape

    def apply(module, sequence, params, inputs):
        if tape is not None:  # the plain layer functions, every layer tapped (mamp_jax.tape)
            return sequence(params, inputs, tape.dense_layer, tape.norm_layer)
        if dtype is None:
            return module.apply({"params": params}, inputs)
        if layers.align > 1:
            out = _run_aligned(sequence, params, inputs, layers.align, dtype, layers.output_dtype or dtype,
                               layers.fold_bias, layers.lean_norm_gelu)
        else:
            out = module.clone(dtype=dtype, output_dtype=layers.output_dtype).apply({"params": params}, inputs)
        return out.astype(jnp.result_type(inputs, jnp.float32))

    def encode(net, x):
        sequence = functools.partial(_encoder, hidden=encoder.hidden, latent_dim=latent_dim,
                                     linear_output=linear_output)
        return apply(encoder, sequence, net["encoder"], x)

    def decode(net, y):
        return apply(decoder, functools.partial(_decoder, hidden=decoder.hidden, out_dim=dim), net["decoder"], y)

    def gains(net, y):
        return apply(gain_net, functools.partial(_gains, latent_dim=latent_dim), net["gains"], y)

    def beta(net, y):
        return beta_module.apply({"params": net["beta"]}, y)

    return init, encode, decode, gains, beta


def layer_normalize(x, epsilon: float = 1e-6, n_valid: int | None = None):
    """LayerNorm without its scale and bias, with Flax ``LayerNorm``'s statistics (fast variance, clipped at
    zero); with ``n_valid``, over the first ``n_valid`` columns (the rest zero padding, which adds nothing to
    the sums)."""
    mean, rstd = _norm_stats(x, x.shape[-1] if n_valid is None else n_valid, epsilon)
    return (x - mean) * rstd


# The networks' layer sequences, written once over two layer functions: ``dense(p, x, path, width, last)``
# (``width``: its output features; ``last``: the network's output layer) and ``norm(p, x, path)`` (LayerNorm).
# ``p`` is the network's parameter dict (unused by the Flax layers, which hold their own). The Flax modules
# bind Flax layers, a tape its tapped layers, the aligned path (_run_aligned) its padded ones.
def _gelu_of_norm(norm, norm_gelu, p, x, path):
    """GELU(LayerNorm(x)): through ``norm_gelu(p, x, path)`` where the aligned path binds one, else composed."""
    return nn.gelu(norm(p, x, path)) if norm_gelu is None else norm_gelu(p, x, path)


def _encoder(p, x, dense, norm, hidden: Sequence[int], latent_dim: int, linear_output: bool, norm_gelu=None):
    for i, width in enumerate(hidden):
        h = dense(p[f"Dense_{i}"], x, ("encoder", f"Dense_{i}"), width)
        x = _gelu_of_norm(norm, norm_gelu, p[f"LayerNorm_{i}"], h, ("encoder", f"LayerNorm_{i}"))
    last = len(hidden)
    y = dense(p[f"Dense_{last}"], x, ("encoder", f"Dense_{last}"), latent_dim, last=True)
    return y if linear_output else nn.gelu(y)


def _decoder(p, y, dense, norm, hidden: Sequence[int], out_dim: int, norm_gelu=None):
    y = norm(p["LayerNorm_0"], y, ("decoder", "LayerNorm_0"))
    for i, width in enumerate(hidden):
        h = dense(p[f"Dense_{i}"], y, ("decoder", f"Dense_{i}"), width)
        y = _gelu_of_norm(norm, norm_gelu, p[f"LayerNorm_{i + 1}"], h, ("decoder", f"LayerNorm_{i + 1}"))
    last = len(hidden)
    return dense(p[f"Dense_{last}"], y, ("decoder", f"Dense_{last}"), out_dim, last=True)


def _gains(p, y, dense, norm, latent_dim: int, norm_gelu=None):
    y = norm(p["LayerNorm_0"], y, ("gains", "LayerNorm_0"))
    h = _gelu_of_norm(norm, norm_gelu, p["LayerNorm_1"], dense(p["Dense_0"], y, ("gains", "Dense_0"), latent_dim),
                      ("gains", "LayerNorm_1"))
    return nn.sigmoid(dense(p["Dense_1"], h, ("gains", "Dense_1"), latent_dim, last=True))


def _round_up(n: int, multiple: int) -> int:
    return -(-n // multiple) * multiple


def _pad_to(a, shape):
    return jnp.pad(a, [(0, n - m) for m, n in zip(a.shape, shape)])


def _run_aligned(layers, params, x, align: int, dtype, last_dtype, fold_bias: bool = False,
                 lean_norm_gelu: bool = False):
    """``layers`` (:func:`_encoder`, ...) on ``x (..., features)`` with its rows (the leading axes flattened;
    one row for a single state) and all widths zero-padded to multiples of ``align``; the output sliced back.

    Zero padding keeps the function: padded weight rows and columns, biases and LayerNorm scales and offsets
    are zero, so the padded columns stay 0 through every layer (GELU(0) = 0) and LayerNorm takes its
    statistics over the real columns only; padded rows are sliced off. The parameters are padded inside the
    traced function, so their gradients are those of the unpadded ones.

    ``fold_bias``: a dense layer whose input has padded columns (its width is not a multiple of ``align``)
    sets the first of them to 1 and appends its bias to its kernel as that column's row: the same function,
    and the bias gradient comes out of the weight-gradient GEMM. No width grows for it: a layer whose input
    has no padding adds its bias as usual.

    ``lean_norm_gelu``: every LayerNorm, and each hidden layer's GELU(LayerNorm(.)) as one, runs as
    :func:`_lean_norm`, whose backward pass stores and reads less activation memory than autodiff's; the
    same function."""
    lead, features = x.shape[:-1], x.shape[-1]
    rows = x.reshape(-1, features)
    n_rows = rows.shape[0]
    rows = _pad_to(rows, (_round_up(n_rows, align), _round_up(features, align)))

    def dense(p, h, path, width, last=False):
        n_in = p["kernel"].shape[0]
        layer_dtype = last_dtype if last else dtype
        out_width = _round_up(width, align)
        if fold_bias and h.shape[-1] > n_in:
            column = jax.lax.broadcasted_iota(jnp.int32, h.shape, h.ndim - 1)
            h = jnp.where(column == n_in, jnp.ones((), h.dtype), h)
            kernel = _pad_to(jnp.concatenate([p["kernel"], p["bias"][None]]), (h.shape[-1], out_width))
            out = h.astype(layer_dtype) @ kernel.astype(layer_dtype)
        else:
            kernel = _pad_to(p["kernel"], (h.shape[-1], out_width))
            bias = _pad_to(p["bias"], kernel.shape[1:])
            out = h.astype(layer_dtype) @ kernel.astype(layer_dtype) + bias.astype(layer_dtype)
        return out[..., :width] if last else out  # what follows the last layer is elementwise

    def padded_affine(p, h):
        return (_pad_to(p[name], h.shape[-1:]).astype(jnp.float32) for name in ("scale", "bias"))

    def norm(p, h, path):
        # Flax LayerNorm's arithmetic (float32 statistics), over the real columns only; the padded scale
        # and offset are 0, so the padded columns stay 0.
        scale, offset = padded_affine(p, h)
        if lean_norm_gelu:
            return _lean_norm(h, scale, offset, p["scale"].shape[0], jnp.dtype(dtype), False)
        normalized = layer_normalize(h.astype(jnp.float32), n_valid=p["scale"].shape[0])
        return (normalized * scale + offset).astype(dtype)

    def norm_gelu(p, h, path):
        return _lean_norm(h, *padded_affine(p, h), p["scale"].shape[0], jnp.dtype(dtype), True)

    out = layers(params, rows, dense, norm, norm_gelu=norm_gelu if lean_norm_gelu else None)
    return out[:n_rows].reshape(lead + out.shape[-1:])


_GELU_C = 0.7978845608028654  # sqrt(2 / pi), GELU's tanh approximation (jax.nn.gelu, approximate=True)
_GELU_A = 0.044715


def _norm_stats(x, n_valid: int, epsilon: float = 1e-6):
    """The mean and 1/std over the last axis of ``x``, whose columns past ``n_valid`` are zero padding."""
    mean = jnp.sum(x, axis=-1, keepdims=True) / n_valid
    var = jnp.maximum(0.0, jnp.sum(x * x, axis=-1, keepdims=True) / n_valid - mean * mean)
    return mean, jax.lax.rsqrt(var + epsilon)


@functools.partial(jax.custom_vjp, nondiff_argnums=(3, 4, 5))
def _lean_norm(x, scale, offset, n_valid: int, dtype, gelu: bool):
    """LayerNorm(x) * scale + offset of ``x (..., width)`` in float32 over its first ``n_valid`` columns, cast
    to ``dtype``, then (``gelu``) GELU in ``dtype``: the aligned path's ``norm`` and ``gelu(norm(...))``, whose
    backward pass keeps only ``x`` and two numbers per row and recomputes the rest (:func:`_lean_norm_bwd`)."""
    return _lean_norm_fwd(x, scale, offset, n_valid, dtype, gelu)[0]


def _lean_norm_fwd(x, scale, offset, n_valid, dtype, gelu):
    xf = x.astype(jnp.float32)
    mean, rstd = _norm_stats(xf, n_valid)
    z = ((xf - mean) * rstd * scale + offset).astype(dtype)
    return (nn.gelu(z) if gelu else z), (x, mean, rstd, scale, offset)


def _lean_norm_bwd(n_valid, dtype, gelu, residuals, dh):
    # Autodiff of the composition stores float32 intermediates and the GELU's tanh; this keeps x alone and
    # recomputes them. XLA still writes dz (float32) once and reads it back for the row sums with dx and for
    # the column sums (as the compiled 64-seed program shows), so the saving is in residuals, not in passes.
    x, mean, rstd, scale, offset = residuals
    xhat = (x.astype(jnp.float32) - mean) * rstd
    dz = dh.astype(jnp.float32)
    if gelu:
        z = (xhat * scale + offset).astype(dtype).astype(jnp.float32)  # the forward's rounding
        t = jnp.tanh(_GELU_C * (z + _GELU_A * z * z * z))
        dz = dz * (0.5 * (1.0 + t) + 0.5 * z * (1.0 - t * t) * _GELU_C * (1.0 + 3.0 * _GELU_A * z * z))
    g = dz * scale
    row_g = jnp.sum(g, axis=-1, keepdims=True) / n_valid
    row_gx = jnp.sum(g * xhat, axis=-1, keepdims=True) / n_valid
    dx = rstd * (g - row_g - xhat * row_gx)  # LayerNorm's backward, the variance clip at 0 taken as inactive
    rows = tuple(range(x.ndim - 1))
    return dx.astype(x.dtype), jnp.sum(dz * xhat, axis=rows), jnp.sum(dz, axis=rows)


_lean_norm.defvjp(_lean_norm_fwd, _lean_norm_bwd)

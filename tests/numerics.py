"""Comparisons of floating-point results that hold on any machine.

Two programs that compute the same function (autodiff against a hand-written backward pass, one vmapped
group against several, a fused kernel against its parts) round differently, and by how much depends on
the CPU, the XLA version and how it fuses: exact equality, or an element-wise relative tolerance that a
near-zero entry turns into a huge relative error, holds on one machine only. These compare an error with
the scale of the values it is an error of.
"""

import jax
import numpy as np


def _leaves(tree) -> list[np.ndarray]:
    return [np.asarray(leaf, np.float64) for leaf in jax.tree.leaves(tree)]


def relative_error(actual, desired) -> float:
    """``||actual - desired|| / ||desired||`` (Frobenius norm over all leaves of two pytrees of arrays)."""
    a, d = _leaves(actual), _leaves(desired)
    assert len(a) == len(d), f"{len(a)} leaves against {len(d)}"
    diff = sum(float(np.sum((x - y) ** 2)) for x, y in zip(a, d))
    scale = sum(float(np.sum(y ** 2)) for y in d)
    return float(np.sqrt(diff / max(scale, np.finfo(np.float64).tiny)))


def assert_close_to_scale(actual, desired, rel: float, err_msg: str = "") -> None:
    """Every leaf of ``actual`` within ``rel`` of ``desired`` relative to that leaf's norm, and every element
    within ``rel`` of the leaf's largest magnitude: entries near zero are judged by the scale of their
    tensor, not by their own."""
    a, d = _leaves(actual), _leaves(desired)
    assert len(a) == len(d), f"{len(a)} leaves against {len(d)}"
    for i, (x, y) in enumerate(zip(a, d)):
        assert x.shape == y.shape, f"leaf {i}: shape {x.shape} against {y.shape} {err_msg}"
        error = relative_error(x, y)
        assert error <= rel, f"leaf {i} {y.shape}: relative error {error:.3g} > {rel:g} {err_msg}"
        np.testing.assert_allclose(x, y, rtol=0, atol=rel * float(np.max(np.abs(y), initial=0.0)),
                                   err_msg=f"leaf {i} {err_msg}")

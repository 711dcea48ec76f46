"""The optional parts of the package and what they need: ``pip install 'mamp_jax[robot]'`` and so on.

``import mamp_jax`` needs none of them; a feature that does calls :func:`require` first, which names the
feature, the missing package and the install command in one line (a :class:`MissingExtra`)."""

from __future__ import annotations

import importlib

# extra -> the modules it provides (import names)
EXTRAS: dict[str, tuple[str, ...]] = {
    "robot": ("mujoco", "mujoco.mjx", "mujoco_menagerie"),
    "image": ("cv2",),
    "tune": ("optuna",),
}


class MissingExtra(ImportError):
    """A feature's optional dependency is not installed."""


def require(extra: str, feature: str) -> None:
    """Raises :class:`MissingExtra` unless every module of ``extra`` imports; ``feature`` says what needs it."""
    for module in EXTRAS[extra]:
        try:
            importlib.import_module(module)
        except ImportError as error:
            raise MissingExtra(f"{feature} needs {module} ({error}): pip install 'mamp_jax[{extra}]'") from None


__all__ = ["EXTRAS", "MissingExtra", "require"]

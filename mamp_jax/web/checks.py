"""The checks of the page's requests, before :class:`~mamp_jax.web.api.App` acts on them: the bounds of a
training started from the page (:data:`TRAIN_LIMITS`, :data:`MAX_ACTIVATIONS`), the rate limit on new field
pictures (:class:`TokenBucket`), the parsing of numbers and boxes, and :class:`ApiError`, the answer other
than 200 that each check raises.
"""

from __future__ import annotations

import numbers
import threading
import time

# The config values a training started from the page may take, [low, high] (the low ends are Config's own):
# every preset fits, CONDOR's published settings among them, and no single value asks for more memory or
# time than a laptop has. `mamp train` itself has no such limits.
TRAIN_LIMITS = {
    "iterations": (1, 200_000), "n_goals": (1, 20), "chunk": (1, 10_000),
    "hidden": (1, 1024), "latent_dim": (1, 1024), "n_layers": (1, 8), "flow_hidden": (1, 1024),
    "flow_layers": (1, 16), "batch_size": (1, 4096), "window": (2, 500), "stability_window": (2, 500),
    "resample": (0, 10_000), "max_points": (0, 100_000), "contour_points": (8, 100_000),
    "grid": (1, 300), "grid_steps": (0, 20_000), "grid_batch": (1, 65_536), "eval_starts": (1, 100_000),
    "select_grid": (1, 100), "select_steps": (0, 20_000), "select_points": (2, 10_000),
    "run_groups": (1, 16), "align_layers": (1, 256),
}
# batch_size x window x max(hidden, latent_dim) x n_layers: a rough count of the activations one training
# step keeps for its backward pass; 2**28 float32 values are 1 GiB (the condor preset needs 3.4 M).
MAX_ACTIVATIONS = 2**28
FIELD_BURST, FIELD_REFILL_S = 5, 10.0  # new field boxes at once, and seconds until one more may be asked


class ApiError(Exception):
    """An answer other than 200: ``status``, a message for the page and, for a 429, ``retry_after`` seconds."""

    def __init__(self, status: int, message: str, retry_after: int | None = None):
        super().__init__(message)
        self.status = status
        self.retry_after = retry_after


class TokenBucket:
    """At most ``burst`` takes at once, refilled at one per ``refill_s`` seconds of ``clock``."""

    def __init__(self, burst: int, refill_s: float, clock=time.monotonic):
        self.burst, self.refill_s, self.clock = burst, refill_s, clock
        self._tokens, self._since = float(burst), clock()
        self._lock = threading.Lock()

    def take(self) -> float:
        """Takes one: 0.0 if there was one, else the seconds until there is (nothing taken)."""
        with self._lock:
            now = self.clock()
            self._tokens = min(self.burst, self._tokens + (now - self._since) / self.refill_s)
            self._since = now
            if self._tokens >= 1:
                self._tokens -= 1
                return 0.0
            return (1 - self._tokens) * self.refill_s


def _integer(value, name: str, limits: tuple[int, int]) -> int:
    low, high = limits
    if isinstance(value, str) and value.strip().lstrip("-").isdigit():
        value = int(value)
    if not (isinstance(value, numbers.Real) and not isinstance(value, bool) and low <= value <= high
            and float(value).is_integer()):
        raise ApiError(400, f"{name} {value!r}: must be a whole number in [{low}, {high}]")
    return int(value)


def limits_problem(config) -> str | None:
    """Why ``config`` is beyond :data:`TRAIN_LIMITS` or :data:`MAX_ACTIVATIONS`, or None."""
    for name, (low, high) in TRAIN_LIMITS.items():
        value = getattr(config, name)
        if not low <= value <= high:
            return f"{name}={value}: must be in [{low}, {high}] for a training started from the page"
    activations = config.batch_size * config.window * max(config.hidden, config.latent_dim) * config.n_layers
    if activations > MAX_ACTIVATIONS:
        return (f"batch_size x window x max(hidden, latent_dim) x n_layers = {activations}: at most "
                f"{MAX_ACTIVATIONS} for a training started from the page (about 1 GiB of activations per step)")
    return None


def parse_box(text: str | None) -> tuple[float, float, float, float] | None:
    """``x_min,y_min,x_max,y_max`` -> a tuple of 4 numbers (None for no box)."""
    if not text:
        return None
    try:
        box = tuple(float(v) for v in text.split(","))
    except ValueError:
        box = ()
    if len(box) != 4:
        raise ApiError(400, f"box {text!r}: expected x_min,y_min,x_max,y_max")
    return box


def _number(payload: dict, key: str) -> float:
    value = payload.get(key)
    if not (isinstance(value, numbers.Real) and not isinstance(value, bool) and abs(value) < 1e30):
        raise ApiError(400, f"{key} {value!r}: expected a finite number")
    return float(value)

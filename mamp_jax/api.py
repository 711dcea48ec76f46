"""The whole job from Python, as ``mamp train`` runs it: :func:`run_config` builds the config from the
command's choices, :func:`train` trains, evaluates and writes the run folder and returns its
:class:`~mamp_jax.policy.Policy`.

``preset="auto"`` (the default of both) is resolved by :func:`resolve_preset`: ``quick`` where JAX has no
accelerator, the published ``condor`` settings where it has one.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from .config import PRESETS, Config, preset
from .names import resolve
from .registry import method_spec

AUTO = "auto"

# What `--preset auto` announces, as measured: the default job (`mamp train` on the built-in two_goals set,
# training, evaluation and plots) on the 2-core CPU (README), and the condor preset's training rate on one
# H100 (633 iterations/s, docs/performance.md).
_EXPECTED = {
    ("quick", "cpu"): "about 1.5 min on a 2-core CPU",
    ("condor", "gpu"): "41 000 iterations in about 65 s on an H100",
}


def resolve_preset(name: str, backend: str | None = None) -> str:
    """The size preset ``name`` stands for: itself (any case), or for ``"auto"`` ``"quick"`` on a CPU and
    ``"condor"`` (the published settings) on an accelerator (``backend``: JAX's default backend if None)."""
    if str(name).casefold() != AUTO:
        return resolve(name, list(PRESETS), "preset")
    if backend is None:
        import jax

        backend = jax.default_backend()
    return "quick" if backend == "cpu" else "condor"


def expected_time(preset_name: str, backend: str) -> str | None:
    """What the default job takes with ``preset_name`` on ``backend``, as measured (None if not measured)."""
    return _EXPECTED.get((preset_name, "cpu" if backend == "cpu" else "gpu"))


def run_config(method: str = "multi_condor", data: str = "synthetic:two_goals", preset_name: str = "quick",
               goals: int | str | None = None, iterations: int | None = None,
               overrides: dict[str, Any] | None = None, say=None) -> Config:
    """The config ``mamp train`` (and ``mamp tune``) builds from ``--method``, ``--data``, ``--preset`` (already
    resolved: not ``auto``), ``--goals`` (a count, ``"auto"`` or None), ``--iterations`` and ``--set``
    (``overrides``, typed values). The number of goals defaults to the synthetic set's own, 2 for the pose
    sets, else the preset's; a demonstration-free method given demonstrations imitates them. ``say(line)``
    tells what ``goals="auto"`` found (default: printed on stderr)."""
    method = method_spec(method).name
    overrides = dict(overrides or {})
    spec = method_spec(method)
    if goals == AUTO:
        overrides["n_goals"] = _auto_goals(data, say)
    elif goals is not None:
        overrides["n_goals"] = goals
    elif spec.goals != "one" and data.startswith("synthetic:"):
        from .data import synthetic_n_goals

        overrides["n_goals"] = synthetic_n_goals(data.partition(":")[2].partition("?")[0])
    if data.startswith("poses:"):  # the built-in pose sets: 2 goal poses, their own state space
        from .data.poses import pose_set_space

        if goals is None and spec.multi_goal:
            overrides["n_goals"] = 2
        overrides.setdefault("space", pose_set_space(data.partition(":")[2].partition("?")[0]))
    if iterations is not None:
        overrides["iterations"] = iterations
    if not spec.demonstrations and not data.startswith(("image:", "shape:")):
        overrides.setdefault("imitation_weight", 1.0)  # demonstrations given: imitate them (circle through goals)
    return preset(preset_name, method).replace(**overrides)


def _auto_goals(spec: str, say=None) -> int:
    """The number of goals :func:`mamp_jax.data.stroke_checks.auto_goal_count` finds in ``spec``'s demos."""
    from .data import load_spec
    from .data.stroke_checks import auto_goal_count

    n_goals = auto_goal_count(load_spec(spec)[0])
    text = f"--goals auto: {n_goals} goal{'s' if n_goals != 1 else ''} in {spec}"
    (say or (lambda line: print(line, file=sys.stderr, flush=True)))(text)
    return n_goals


def default_out(method: str, data: str) -> Path:
    """Where a run goes without ``--out``: ``runs/METHOD-DATA``, or ``-2``, ``-3``... beside an earlier run."""
    from .run_folder import free_default

    slug = data.replace(":", "_").replace("/", "_").replace("*", "x")
    return free_default(f"runs/{method}-{slug}")


def train(data: str = "synthetic:two_goals", *, method: str = "multi_condor", preset: str = AUTO,
          goals: int | str | None = None, iterations: int | None = None, seeds: int = 1, seed: int = 0,
          out=None, overwrite: bool = False, progress: bool = True, select: str = "first", **overrides):
    """Trains ``seeds`` models of ``method`` on ``data`` (a data spec, as for ``mamp train --data``), evaluates
    them, writes the run folder ``out`` (default: ``runs/METHOD-DATA``) and returns the
    :class:`~mamp_jax.policy.Policy` of one of them (``select``: ``"first"`` or ``"best"``, as for
    :func:`~mamp_jax.policy.load`).

    ``overrides`` are config fields (``learning_rate=1e-3``, ``goal_equilibria="anchored"``), as ``--set``.
    The run folder is the one ``mamp train`` writes, so ``mamp evaluate``/``plot``/``view`` work on it."""
    from .pipeline import train_job
    from .policy import load

    preset_name = resolve_preset(preset)
    config = run_config(method, data, preset_name, goals, iterations, overrides)
    out = Path(out) if out is not None else default_out(config.method, data)
    train_job(config, data, out, n_seeds=seeds, seed=seed, progress=progress, overwrite=overwrite)
    return load(out, select=select)


__all__ = ["AUTO", "default_out", "expected_time", "resolve_preset", "run_config", "train"]

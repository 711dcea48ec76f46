"""The reports of a ``mamp tune`` study: ``tune_trials.csv`` (one row per trial), ``best_config.json`` (the
best finished trial, with the ``mamp train`` command that trains it) and ``tune_history.png``, each written
atomically so that workers sharing an out folder never see a half-written file.

Optuna and matplotlib are imported inside the functions only, so ``import mamp_jax`` stays light.
"""

from __future__ import annotations

import csv
import io
import math
import shlex
from pathlib import Path
from typing import TYPE_CHECKING, Any

from . import jsonio
from .checkpoint import atomic_write
from .config import Config

if TYPE_CHECKING:
    import optuna

TRIALS_FILE = "tune_trials.csv"
BEST_FILE = "best_config.json"
HISTORY_FILE = "tune_history.png"


def trials_table(study: optuna.Study) -> list[dict[str, Any]]:
    """One row per trial: number, state, value, duration (s), every param, the main metrics, the fault."""
    names = sorted({k for t in study.get_trials(deepcopy=False) for k in t.params})
    rows = []
    for t in study.get_trials(deepcopy=False):
        metrics = t.user_attrs.get("metrics", {})
        duration = t.duration.total_seconds() if t.duration is not None else None
        row = {"number": t.number, "state": t.state.name, "value": t.value, "duration_s": duration}
        row.update({f"param_{k}": t.params.get(k) for k in names})
        row.update({k: metrics.get(k) for k in ("rmse", "goal_distance", "spurious_pct")})
        row["last_intermediate"] = t.intermediate_values[max(t.intermediate_values)] if t.intermediate_values \
            else None
        row["fault"] = t.user_attrs.get("fault", "")
        rows.append(row)
    return rows


def best_summary(study: optuna.Study, config: Config, train_args: list[str] | None = None) -> dict | None:
    """The best finished trial as JSON: its ``params``, ``set`` (``key=value`` overrides for ``mamp train
    --set``), ``config`` (the full config, ``Config.from_dict(...)`` loads it), ``metrics`` and, given
    ``train_args``, the ``command`` that trains it. None when no trial has finished."""
    import optuna

    complete = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    if not complete:
        return None
    best = min(complete, key=lambda t: t.value)
    best_config = config.replace(**best.params)
    overrides = [f"{k}={v!r}" if isinstance(v, float) else f"{k}={v}" for k, v in best.params.items()]
    out = {"study": study.study_name, "trial": best.number, "value": best.value, "params": best.params,
           "set": overrides, "metrics": best.user_attrs.get("metrics", {}), "config": best_config.to_dict()}
    if train_args is not None:
        out["command"] = shlex.join(["mamp", "train", *_merge_sets(train_args, overrides)])
    return out


def _merge_sets(train_args: list[str], overrides: list[str]) -> list[str]:
    """``train_args`` with ``overrides`` appended to its ``--set`` list (or a new ``--set``)."""
    args = list(train_args)
    if "--set" not in args:
        return [*args, "--set", *overrides]
    at = args.index("--set") + 1
    while at < len(args) and not args[at].startswith("--"):
        at += 1
    return args[:at] + overrides + args[at:]


def history_figure(path, study: optuna.Study) -> Path:
    """``tune_history.png``: the value of every finished trial, pruned trials at their last intermediate value
    (crosses), and the best value so far (a step line), against the trial number."""
    import optuna

    from .plot import _plt

    plt = _plt()
    from matplotlib.ticker import MaxNLocator

    done, pruned = [], []
    for t in study.get_trials(deepcopy=False):
        if t.state == optuna.trial.TrialState.COMPLETE and math.isfinite(t.value):
            done.append((t.number, t.value))
        elif t.state == optuna.trial.TrialState.PRUNED and t.intermediate_values:
            pruned.append((t.number, t.intermediate_values[max(t.intermediate_values)]))
    fig, ax = plt.subplots(figsize=(7, 4))
    if done:
        numbers, values = zip(*sorted(done))
        ax.plot(numbers, values, "o", color="tab:blue", label="trial")
        best = [min(values[: i + 1]) for i in range(len(values))]
        ax.step(numbers, best, where="post", color="tab:red", label="best so far")
    if pruned:
        numbers, values = zip(*pruned)
        ax.plot(numbers, values, "x", color="0.5", label="pruned (last report)")
    ax.set_xlabel("trial")
    ax.set_ylabel("objective (rmse + goal distance + % spurious)")
    ax.set_title(f"{study.study_name}: {len(done)} finished, {len(pruned)} pruned")
    values = [v for _, v in done + pruned]
    if values:
        ax.legend()
        if min(values) > 0 and max(values) > 10 * min(values):  # a log axis only where values span decades
            ax.set_yscale("log")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    fig.tight_layout()
    buffer = io.BytesIO()  # written through atomic_write: workers sharing an out folder never clash on a tmp name
    fig.savefig(buffer, format="png", dpi=120)
    plt.close(fig)
    atomic_write(path, buffer.getvalue())
    return Path(path)


def write_reports(study: optuna.Study, config: Config, out_dir, train_args: list[str] | None = None) -> list[Path]:
    """Writes ``tune_trials.csv``, ``best_config.json`` (when a trial has finished) and ``tune_history.png``
    under ``out_dir``, each atomically (a temporary file, then a rename)."""
    out_dir = Path(out_dir)
    rows = trials_table(study)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]) if rows else ["number"])
    writer.writeheader()
    writer.writerows(rows)
    atomic_write(out_dir / TRIALS_FILE, buffer.getvalue())
    written = [out_dir / TRIALS_FILE]
    best = best_summary(study, config, train_args)
    if best is not None:
        jsonio.write(out_dir / BEST_FILE, best, indent=2)
        written.append(out_dir / BEST_FILE)
    written.append(history_figure(out_dir / HISTORY_FILE, study))
    return written

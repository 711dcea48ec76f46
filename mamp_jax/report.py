"""The short table ``mamp train`` and ``mamp evaluate`` print: the main metrics of a run, 4 significant
figures, with units. The full metrics stay in the run's JSON file."""

from __future__ import annotations

import math

# (metrics.json key, label, unit): "D" is the data's length unit, "%" a percentage of the grid's starts.
ROWS = (
    ("rmse", "reproduction RMSE", "D"),
    ("rmse_relative", "reproduction RMSE / workspace diagonal", "%"),
    ("frechet", "reproduction Frechet distance", "D"),
    ("spurious_pct", "spurious grid starts", "%"),
    ("spurious_moving_pct", "  of which still moving", "%"),
    ("goal_distance", "grid ends' distance to their goal", "D"),
    ("held_own_goal_pct", "demonstrations held at their own goal", "% of demos"),
    ("min_basin_pct", "smallest basin", "%"),
    ("chamfer_fraction", "Chamfer distance / contour size", ""),
    ("chamfer_converged_fraction", "  the same, at convergence", ""),
    ("coverage_pct", "contour covered by grid ends", "% of length"),
    ("largest_gap", "largest uncovered arc", "of length"),
    ("converged_spurious_pct", "spurious grid ends, converged", "%"),
    ("tangential_drift", "drift along the contour / approach speed", ""),
    ("orientation_error", "orientation error", "rad"),
    ("converged_pct", "start poses converged", "%"),
    ("orientation_rmse_deg", "orientation RMSE", "deg"),
)

_UNITS = {"lasa": "mm", "synthetic": "mm", "image": "px", "shape": "mm", "poses": "mm"}


def data_unit(spec: str | None) -> str:
    """The length unit of a data spec's states: mm for LASA and the synthetic sets, px for images, else
    ``"data units"`` (files and mixes are in whatever unit they were recorded in)."""
    return _UNITS.get(str(spec or "").partition(":")[0], "data units")


def significant(value, digits: int = 4) -> str:
    """``value`` with ``digits`` significant figures (``"n/a"`` for None or a non-finite number)."""
    if value is None or not math.isfinite(value):
        return "n/a"
    return f"{value:.{digits}g}"


def table(metrics: dict, title: str) -> str:
    """The run's main metrics as a text table (≤ 80 columns): ``label  mean ± std  unit`` per row."""
    unit = data_unit(metrics.get("run", {}).get("data"))
    lines = [title]
    for key, label, row_unit in ROWS:
        entry = metrics.get(key)
        if not isinstance(entry, dict) or "mean" not in entry:
            continue
        value = significant(entry["mean"])
        if len(entry.get("per_seed", [])) > 1:
            value += f" ± {significant(entry.get('std'), 2)}"
        lines.append(f"  {label:<42} {value:>18}  {row_unit.replace('D', unit)}".rstrip())
    if "goals_stable" in metrics:
        lines.append(f"  {'every goal a stable equilibrium':<42} {'yes' if metrics['goals_stable'] else 'no':>18}")
    run = metrics.get("run", {})
    if "train_seconds" in run:
        lines.append(f"  {'training time':<42} {significant(run['train_seconds'], 3):>18}  s")
    return "\n".join(lines)


__all__ = ["ROWS", "data_unit", "significant", "table"]

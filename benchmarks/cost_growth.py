"""Cost growth: how each benchmark figure grows with its work, from the rows in ``results.jsonl``.

Usage: ``python benchmarks/cost_growth.py [--device SUBSTRING] [--out benchmarks/cost_growth.png]``.

For each axis (seeds per call, grid start states, Euler steps, goals, latent dimension, batch size, window)
it takes the newest sweep on the matching device (``seed_scaling``, ``grid_eval``, ``train_sweep`` rows),
fits the log-log slope of wall time against the work (1.0: linear; 0: free, e.g. idle parallel hardware)
and the growth over the measured range, prints a table, appends it to ``RESULTS.md`` and plots the curves
(normalised to their smallest point) on one log-log figure.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from _common import append_table, extra_xla_flags

from mamp_jax import jsonio

HERE = Path(__file__).parent


def load_rows(path: Path, device: str) -> list[dict]:
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return [r for r in rows if device.lower() in r.get("device", "").lower()]


def curves(rows: list[dict]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{label: (work, seconds)}``: the newest sweep of every axis, seconds per unit of the fixed work."""
    out: dict[str, tuple[list, list]] = {}

    def newest(series):  # rows of one sweep are appended in order; keep the last value per work size
        merged = {}
        for x, y in series:
            merged[x] = y
        xs = sorted(merged)
        return np.array(xs, float), np.array([merged[x] for x in xs], float)

    for method in sorted({r.get("method") for r in rows if r["benchmark"] == "seed_scaling"}):
        s = [(r["seeds"], r["seconds_per_chunk"]) for r in rows
             if r["benchmark"] == "seed_scaling" and r.get("method") == method
             and r.get("matmul_precision", "default") == "default"
             and r.get("activation_dtype", "float32") == "float32"
             and r.get("remat", "off") == "off"  # rows before remat existed ran without it
             # XLA options beyond mamp's defaults compile another program
             and not extra_xla_flags(r.get("xla_flags", ""))]
        out[f"{method}: seeds per call"] = s
    for steps in sorted({r["steps"] for r in rows if r["benchmark"] == "grid_eval"}):
        out[f"grid: start states ({steps} steps)"] = [(r["grid_points"], r["seconds"]) for r in rows
                                                      if r["benchmark"] == "grid_eval" and r["steps"] == steps]
    grid = [r for r in rows if r["benchmark"] == "grid_eval"]
    steps_of = lambda n: {r["steps"] for r in grid if r["grid_points"] == n}  # noqa: E731
    swept = sorted(n for n in {r["grid_points"] for r in grid} if len(steps_of(n)) > 1)
    if swept:  # the largest grid measured at several step counts
        big = swept[-1]
        out[f"grid: steps ({big} starts)"] = [(r["steps"], r["seconds"]) for r in grid if r["grid_points"] == big]
    for r in rows:
        if r["benchmark"] == "train_sweep":
            label = f"{r['method']}: {r['axis']}"
            out.setdefault(label, []).append((r["value"], r["seconds_per_chunk"]))
    return {k: newest(v) for k, v in out.items() if len({x for x, _ in v}) >= 2}


def growth(work: np.ndarray, seconds: np.ndarray) -> dict:
    slope = float(np.polyfit(np.log(work), np.log(seconds), 1)[0])
    return {"from": work[0], "to": work[-1], "work_ratio": work[-1] / work[0],
            "time_ratio": seconds[-1] / seconds[0], "loglog_slope": round(slope, 2)}


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--device", default="", help="substring of the rows' device (e.g. H100, cpu)")
    ap.add_argument("--results", default=str(HERE / "results.jsonl"))
    ap.add_argument("--out", default=None, help="figure path (default benchmarks/cost_growth_<device>.png)")
    args = ap.parse_args()

    data = curves(load_rows(Path(args.results), args.device))
    if not data:
        raise SystemExit(f"no sweep rows for device {args.device!r} in {args.results}")
    table = [{"axis": label, **{k: (int(v) if k in ("from", "to") else round(float(v), 3))
                                for k, v in growth(*xy).items()}} for label, xy in data.items()]
    for row in table:
        print(jsonio.dumps(row))
    append_table(f"Cost growth (`cost_growth.py --device {args.device or 'any'}`)", table,
                 ["axis", "from", "to", "work_ratio", "time_ratio", "loglog_slope"],
                 note="Wall time against work on the newest sweep of each axis; slope 1 = linear.")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mamp_jax.plot import save_figure

    fig, ax = plt.subplots(figsize=(7.5, 5))
    for label, (x, y) in data.items():
        ax.loglog(x / x[0], y / y[0], "o-", ms=3, label=label)
    lim = max(x[-1] / x[0] for x, _ in data.values())
    ax.loglog([1, lim], [1, lim], "k--", lw=0.8, label="linear")
    ax.set_xlabel("work (relative to the smallest point)")
    ax.set_ylabel("wall time (relative)")
    ax.set_title(f"Cost growth ({args.device or 'all devices'})")
    ax.legend(fontsize=7)
    fig.tight_layout()
    tag = "".join(c if c.isalnum() else "_" for c in (args.device or "all")).lower()
    out = Path(args.out or HERE / f"cost_growth_{tag}.png")
    save_figure(fig, out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()

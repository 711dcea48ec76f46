"""One checkpoint-selection round of S vmapped models: the grid and the demonstrations rolled out as one
batch (``mamp_jax.selection.score``) against each set rolled out alone (``apart``).

Usage: ``python benchmarks/selection_round.py [--method condor] [--size condor] [--seeds 1,120]
[--data SPEC] [--set KEY=VALUE ...]``.

A round is ``select_grid^dim`` grid starts for ``select_steps`` steps plus the demonstrations' reproductions
(``T - 1`` steps, then ``select_steps`` more for the held check when there are several goals). On a GPU the
round is bound by its chain of dependent steps, which the joint rollout shortens; ``round_share`` is one
round's time against the ``select_every`` training iterations it follows, at the model-iterations/s of the
newest ``seed_scaling`` row of this device, method and ``activation_dtype`` (``--set``) whose seed count
is nearest (``rate_seeds``); the selection itself runs at float32 whatever the layers' dtype in training.
Prints JSON rows, appends them to ``results.jsonl`` and a table to ``RESULTS.md``.
"""

from __future__ import annotations

import argparse
import json

import jax
from _common import append_table, benchmark_dataset, compile_and_time, int_list, output_dir, report, settings_suffix
from train_sweep import DEFAULT_DATA, GOAL_SETS

from mamp_jax.config import parse_overrides, preset
from mamp_jax.device import device_description
from mamp_jax.methods import build_model
from mamp_jax.model import stats_from_dataset
from mamp_jax.selection import _score_grid_apart, score


def _training_rate(method: str, size: str, dtype: str, seeds: int) -> tuple[float, int] | tuple[None, None]:
    """``(model-iterations/s, its seed count)``: the newest ``seed_scaling`` row of this device with layers in
    ``dtype`` for the recorded seed count nearest ``seeds``, or ``(None, None)``."""
    device, best = device_description(), {}
    try:
        lines = (output_dir() / "results.jsonl").read_text().splitlines()
    except OSError:
        return None, None
    for line in lines:
        row = json.loads(line)
        if (row.get("benchmark") == "seed_scaling" and row.get("device") == device and row.get("method") == method
                and row.get("size") == size and row.get("activation_dtype", "float32") == dtype):
            best[row["seeds"]] = row["model_iterations_per_second"]
    if not best:
        return None, None
    nearest = min(best, key=lambda n: (abs(n - seeds), n))
    return best[nearest], nearest


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--method", default="condor")
    ap.add_argument("--size", default="condor")
    ap.add_argument("--seeds", type=int_list, default=[1, 120])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--data", default=None, help="dataset spec (default: LASA Sshape for condor, two_goals else)")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()

    config = preset(args.size, args.method).replace(**parse_overrides(args.set))
    spec = args.data or DEFAULT_DATA.get(args.method, GOAL_SETS[2])
    data = benchmark_dataset(config, spec)
    model = build_model(config, data.demos.shape[-1])
    stats = stats_from_dataset(data.dataset)
    rows = []
    for seeds in args.seeds:
        params = jax.vmap(lambda k: model.init(k, stats))(jax.random.split(jax.random.key(0), seeds))
        joint = jax.vmap(lambda p: score(model, p, data, config))
        apart = jax.vmap(lambda p: _score_grid_apart(model, p, data, config, lambda z: model.step_normalized(p, z)))
        compile_joint, joint_seconds = compile_and_time(joint, params, repeats=args.repeats)
        compile_apart, apart_seconds = compile_and_time(apart, params, repeats=args.repeats)
        rate, rate_seeds = _training_rate(args.method, args.size, config.activation_dtype, seeds)
        train_seconds = seeds * config.select_every / rate if rate else None
        row = {"method": args.method, "size": args.size, "data": spec, "seeds": seeds, "overrides": args.set,
               "select_grid": config.select_grid, "select_steps": config.select_steps,
               "demo_points": int(data.demos.shape[1]), "compile_seconds_joint": round(compile_joint, 2),
               "compile_seconds_apart": round(compile_apart, 2), "round_seconds_joint": round(joint_seconds, 6),
               "round_seconds_apart": round(apart_seconds, 6),
               "speedup": round(apart_seconds / joint_seconds, 2),
               "round_share_joint": round(joint_seconds / train_seconds, 4) if train_seconds else None,
               "round_share_apart": round(apart_seconds / train_seconds, 4) if train_seconds else None,
               "rate_seeds": rate_seeds}
        report("selection_round", row)
        rows.append(row)
    append_table(f"Checkpoint-selection round (`selection_round.py`, `{args.method}` at size `{args.size}`, {spec}"
                 f"{settings_suffix(args.set)})", rows,
                 ["seeds", "round_seconds_apart", "round_seconds_joint", "speedup", "round_share_apart",
                  "round_share_joint", "rate_seeds", "compile_seconds_joint"],
                 note="One selection round of S vmapped models; apart = the grid and the demonstrations rolled out "
                      "one after the other, joint = as one batch; round_share = a round's time / the "
                      f"{config.select_every} training iterations before it (newest seed_scaling row of this "
                      "device at the nearest seed count, rate_seeds).")


if __name__ == "__main__":
    main()

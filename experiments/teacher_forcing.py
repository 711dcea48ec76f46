"""Effect of the teacher-forcing decay (the thesis' Fig. 24): the learned field during training for
``mapping_decay`` 1 (the mapping loss stays) and 0.99 (it fades within a few hundred iterations).

Usage::

    python experiments/teacher_forcing.py [--preset quick] [--method multi_condor] [--data synthetic:two_goals]
        [--goals N] [--snapshots 100,500,1500,4000] [--decays 1.0,0.99] [--set KEY=VALUE ...]

Writes ``experiments/results/teacher_forcing.png`` (rows: decays, columns: snapshots) and
``teacher_forcing.json``: at every snapshot the mapping-loss weight, % spurious, goal distance, RMSE and
for the Multi-Condor family whether each latent goal still has its own attractor of the designed latent
field (:mod:`mamp_jax.metrics.latent`), with the latent goals' smallest separation.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from mamp_jax import jsonio
from mamp_jax.config import parse_overrides, preset
from mamp_jax.data import synthetic_n_goals
from mamp_jax.device import device_description
from mamp_jax.evaluate import evaluate
from mamp_jax.model import Params, goals_data_units, make_model, stats_from_dataset
from mamp_jax.plot import field_panel, save_figure
from mamp_jax.prepared import prepare_spec
from mamp_jax.run_metrics import latent_entry
from mamp_jax.run_plots import field_on_grid
from mamp_jax.training import make_trainer

RESULTS = Path(__file__).with_name("results")


def snapshots(config, prepared, checkpoints, desc, *, seed=0, chunk=500):
    """Params after each iteration count in ``checkpoints`` (one training run, no selection), trained in
    compiled chunks of at most ``chunk`` iterations so the bar moves."""
    data = jax.tree.map(jnp.asarray, prepared.dataset)
    trainer = make_trainer(config, data.demos.shape[-1])
    state = jax.jit(trainer.init)(jax.random.key(seed), data)
    runs = {}
    out, done = [], 0
    with tqdm(total=max(checkpoints), desc=desc, unit="it") as bar:
        for target in checkpoints:
            while done < target:
                n = min(chunk, target - done)
                if n not in runs:
                    runs[n] = jax.jit(lambda s, d, n=n: trainer.run(s, d, n)[0])
                state = jax.block_until_ready(runs[n](state, data))  # the bar then shows work done
                done += n
                bar.update(n)
            out.append(Params(state.net, stats_from_dataset(data)))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--method", default="multi_condor")
    ap.add_argument("--data", default="synthetic:two_goals")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--goals", type=int, default=None, help="number of goals (default: the synthetic set's, else 2)")
    ap.add_argument("--snapshots", default="100,500,1500,4000")
    ap.add_argument("--decays", default="1.0,0.99")
    ap.add_argument("--grid", type=int, default=40)
    ap.add_argument("--grid-steps", type=int, default=500)
    ap.add_argument("--threshold", type=float, default=2.0)
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="override config fields")
    ap.add_argument("--out", default=str(RESULTS / "teacher_forcing"))
    args = ap.parse_args(argv)
    checkpoints = [int(s) for s in args.snapshots.split(",")]
    decays = [float(d) for d in args.decays.split(",")]
    if checkpoints[0] < 1 or any(b <= a for a, b in zip(checkpoints, checkpoints[1:])):
        raise ValueError(f"--snapshots: expected increasing iteration counts >= 1, got {args.snapshots}")
    if any(not 0.0 < d <= 1.0 for d in decays):
        raise ValueError(f"--decays: each decay must lie in (0, 1], got {args.decays}")
    n_goals = args.goals if args.goals is not None else (
        synthetic_n_goals(args.data.split(":", 1)[1]) if args.data.startswith("synthetic:") else 2)
    # Selection off: the figure shows the iterate itself at each snapshot.
    base = preset(args.preset, args.method).replace(**parse_overrides(args.set)).replace(
        n_goals=n_goals, select_every=0, iterations=max(checkpoints))
    prepared = prepare_spec(args.data, base)
    model = make_model(base, prepared.dataset.dim)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(decays), len(checkpoints), figsize=(3.2 * len(checkpoints), 3.1 * len(decays)),
                             squeeze=False)
    record = {"device": device_description(), "preset": args.preset, "method": args.method, "data": args.data,
              "seed": args.seed, "iterations": max(checkpoints),
              "overrides": args.set, "date": time.strftime("%Y-%m-%d"), "runs": {}}
    for r, decay in enumerate(decays):
        config = base.replace(mapping_decay=decay)
        params_list = snapshots(config, prepared, checkpoints, f"decay {decay}", seed=args.seed)
        # All snapshots of one decay as one batch of runs: one evaluation and one latent check.
        stacked = jax.tree.map(lambda *a: jnp.stack(a), *params_list)
        ev = evaluate(model, stacked, prepared.demos, prepared.lengths,
                      grid=args.grid, grid_steps=args.grid_steps, threshold=args.threshold, run_axes=1)
        latent = latent_entry(model, stacked, config).get("latent_attractors")
        record["runs"][str(decay)] = []
        for c, (iteration, params) in enumerate(zip(checkpoints, params_list)):
            spurious = float(ev.grid.spurious_pct[c])
            weight = config.mapping_weight * decay**iteration
            row = {"iteration": iteration, "spurious_pct": spurious,
                   "goal_distance": float(ev.grid.mean_goal_distance[c]), "rmse": float(np.mean(ev.rmse[c])),
                   "mapping_weight": weight}
            title = f"gamma={decay}, it {iteration}, lambda={weight:.2g}\n{spurious:.1f}% spurious"
            if latent is not None:
                row.update(latent_separation=latent["separation"][c], latent_distinct=latent["distinct"][c])
                title += f", latent sep. {latent['separation'][c]:.2f}" + ("" if latent["distinct"][c] else " (merged)")
            record["runs"][str(decay)].append(row)
            bounds = (np.asarray(params.stats.x_min), np.asarray(params.stats.x_max))
            xs, ys, vel = field_on_grid(model, params, bounds, n=40)
            field_panel(axes[r, c], xs, ys, vel, prepared.demos, prepared.lengths,
                        np.asarray(goals_data_units(params.stats)), bounds, title)
    fig.suptitle(f"{args.method} on {prepared.name}: teacher-forcing decay (rows) during training (columns)")
    fig.tight_layout()
    out = Path(args.out)
    save_figure(fig, out.with_suffix(".png"), dpi=100)
    jsonio.write(out.with_suffix(".json"), record, indent=2)
    print(jsonio.dumps(record, indent=2))
    return record


if __name__ == "__main__":
    from mamp_jax.xla_options import use_gpu_defaults

    use_gpu_defaults()  # the GPU XLA defaults `mamp` uses, before JAX starts
    main()

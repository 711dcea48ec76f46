"""Why Multi-Condor uses the coupled Gaussian field: the additive potentials' extra minima (thesis Figs. 11-13).

Two goals in a ``dim``-dimensional latent space, 4 000 random starts in the box they span, 3 000 Euler
steps of each field. For the additive (per-coordinate) Gaussian and gravitational fields the end points
scatter over many distinct minima whose projections fill the segment between the goals; the
multivariate (coupled) Gaussian field of eq. 8 ends every start at one of the two goals.

Usage: ``python experiments/latent_dynamics.py [--dim 8]``. Writes
``experiments/results/latent_dynamics.{png,json}``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mamp_jax import dynamics, jsonio
from mamp_jax.plot import save_figure

RESULTS = Path(__file__).with_name("results")


def end_points(field, goals, params, starts, steps):
    return jax.jit(lambda y: jax.lax.fori_loop(0, steps, lambda _, v: v + field(v, goals, params), y))(starts)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--dim", type=int, default=8)
    ap.add_argument("--starts", type=int, default=4000)
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--out", default=str(RESULTS / "latent_dynamics"))
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    # The goals differ by 3-7 units in every coordinate (unequal, so the mixed minima project apart).
    far = rng.uniform(3.0, 7.0, args.dim)
    goals = jnp.asarray(np.stack([np.zeros(args.dim), far]), jnp.float32)
    starts = jnp.asarray(rng.uniform(0.0, 1.0, (args.starts, args.dim)) * far, jnp.float32)
    distance = float(jnp.linalg.norm(goals[1] - goals[0]))
    cases = {
        "additive Gaussian (eq. 5)": (dynamics.additive_gaussian, dynamics.MixtureParams(0.5, 1.0)),
        "additive gravitational (eq. 4)": (dynamics.additive_gravitational, dynamics.MixtureParams(0.5, 1.0)),
        # Width comparable to the goals' distance so that every start of the box feels a goal.
        "multivariate Gaussian (eq. 8)": (dynamics.gaussian_mixture, dynamics.MixtureParams(0.5, 0.35 * distance)),
    }
    axis = (goals[1] - goals[0]) / distance

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(cases), figsize=(4.6 * len(cases), 4.0), squeeze=False)
    record = {"dim": args.dim, "starts": args.starts, "steps": args.steps, "fields": {}}
    for ax, (name, (field, params)) in zip(axes[0], cases.items()):
        ends = np.asarray(end_points(field, goals, params, starts, args.steps))
        speed = np.linalg.norm(np.asarray(field(jnp.asarray(ends), goals, params)), axis=-1)
        settled = speed < 1e-4
        distinct = np.unique(np.round(ends[settled], 1), axis=0)
        along = (ends - np.asarray(goals[0])) @ np.asarray(axis) / distance
        across = np.linalg.norm((ends - np.asarray(goals[0])) - np.outer(along * distance, np.asarray(axis)), axis=-1)
        at_goal = np.minimum(np.linalg.norm(ends - np.asarray(goals[0]), axis=-1),
                             np.linalg.norm(ends - np.asarray(goals[1]), axis=-1)) < 0.05
        record["fields"][name] = {"distinct_settled_end_points": int(len(distinct)),
                                  "share_ending_at_a_goal": float(at_goal.mean()),
                                  "share_settled": float(settled.mean())}
        ax.scatter(along[~at_goal], across[~at_goal], s=6, c="tab:red", alpha=0.5, label="end elsewhere")
        ax.scatter(along[at_goal], across[at_goal], s=30, c="tab:blue", label="end at a goal")
        ax.plot([0, 1], [0, 0], "*", color="gold", mec="k", ms=16, label="goals")
        ax.set_xlabel("position along the goal-to-goal segment")
        ax.set_ylabel("distance from the segment")
        ax.set_title(f"{name}\n{len(distinct)} distinct end points, {100 * at_goal.mean():.0f}% at a goal",
                     fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
        ax.set_ylim(-0.3, 0.6 * distance)
    fig.suptitle(f"End points of {args.starts} latent rollouts in {args.dim}-D (two goals)")
    fig.tight_layout()
    out = Path(args.out)
    save_figure(fig, out.with_suffix(".png"), dpi=100)
    jsonio.write(out.with_suffix(".json"), record, indent=2)
    print(jsonio.dumps(record, indent=2))


if __name__ == "__main__":
    from mamp_jax.xla_options import use_gpu_defaults

    use_gpu_defaults()  # the GPU XLA defaults `mamp` uses, before JAX starts
    main()

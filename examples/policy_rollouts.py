"""Use a trained model from Python: load (or train) a run's Policy, roll out many starts in one jitted call,
check each goal's stability with autodiff, and draw the paths.

    python examples/policy_rollouts.py --run runs/multi_condor-synthetic_two_goals
    python examples/policy_rollouts.py --data synthetic:two_goals --preset quick   # trains first

Prints one line per goal (the step's length there, 0 at an equilibrium, and its Jacobian's spectral radius:
below 1 where the step contracts) and
how many starts ended within 1 % of the workspace diagonal of a goal; writes ``--fig`` (default
``policy_rollouts.png``).
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

import mamp_jax as mj


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", default=None, help="a run folder written by 'mamp train' (else train one)")
    p.add_argument("--data", default="synthetic:two_goals", help="data spec to train on without --run")
    p.add_argument("--method", default="multi_condor")
    p.add_argument("--preset", default="auto")
    p.add_argument("--out", default=None, help="run folder of the training without --run")
    p.add_argument("--starts", type=int, default=64, help="random starts rolled out at once")
    p.add_argument("--steps", type=int, default=1000, help="Euler steps per start")
    p.add_argument("--fig", default="policy_rollouts.png")
    args = p.parse_args(argv)

    if args.run:
        policy = mj.load(args.run, select="best")
    else:
        policy = mj.train(args.data, method=args.method, preset=args.preset, out=args.out)
    low, high = policy.bounds
    starts = jax.random.uniform(jax.random.key(0), (args.starts, policy.dim), minval=low, maxval=high)

    # The policy is a pytree: pass it to a jitted function like an array.
    paths = jax.jit(lambda pol, x0: pol.rollout(x0, args.steps))(policy, starts)  # (steps + 1, starts, dim)
    jacobians = jax.vmap(jax.jacfwd(policy.step))(policy.goals)  # (n_goals, dim, dim)
    radii = jnp.max(jnp.abs(jnp.linalg.eigvals(jacobians)), axis=-1)
    residuals = jnp.linalg.norm(policy.velocity(policy.goals), axis=-1)  # 0 where the goal is an equilibrium

    diagonal = float(jnp.linalg.norm(high - low))
    ends = paths[-1]
    to_goal = jnp.min(jnp.linalg.norm(ends[:, None] - policy.goals[None], axis=-1), axis=1)
    for g, (goal, radius, residual) in enumerate(zip(np.asarray(policy.goals), np.asarray(radii),
                                                     np.asarray(residuals))):
        print(f"goal {g} at {[round(float(c), 3) for c in goal]}: step there {residual:.3g} "
              f"({residual / diagonal:.2g} of the diagonal), spectral radius of the step's Jacobian {radius:.6f}"
              f" ({'contracting' if radius < 1 else 'NOT contracting'})")
    reached = int(jnp.sum(to_goal < 0.01 * diagonal))
    print(f"{reached} of {args.starts} starts end within 1 % of the diagonal ({0.01 * diagonal:.3g}) of a goal "
          f"after {args.steps} steps ({policy.method}, seed {policy.seed})")
    _draw(args.fig, np.asarray(paths), np.asarray(policy.goals), policy)


def _draw(path, paths, goals, policy) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mamp_jax.report import data_unit

    unit = data_unit(policy.data)
    fig, ax = plt.subplots(figsize=(5.5, 5))
    for k in range(paths.shape[1]):
        ax.plot(paths[:, k, 0], paths[:, k, 1], color="tab:blue", lw=0.8, alpha=0.6,
                label="rollouts" if k == 0 else None)
    ax.scatter(paths[0, :, 0], paths[0, :, 1], s=10, color="tab:blue", label="starts")
    ax.scatter(goals[:, 0], goals[:, 1], marker="*", s=220, color="gold", edgecolor="black", zorder=5,
               label="goals")
    ax.set_xlabel(f"x ({unit})")
    ax.set_ylabel(f"y ({unit})")
    ax.set_aspect("equal")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"{policy.method}: {paths.shape[1]} rollouts of {paths.shape[0] - 1} steps")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    print(f"figure: {path}")


if __name__ == "__main__":
    main()

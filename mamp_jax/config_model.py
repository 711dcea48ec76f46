"""The configuration parts that shape the model and its losses: networks, latent field, CONDOR losses, and the
options of single methods (StableNODE, the continuous case, PUMA). :class:`mamp_jax.config.Config` joins them."""

from __future__ import annotations

import dataclasses

from .config_base import ConfigPart, at_least, one_of, positive

ENCODER_OUTPUTS = ("gelu", "linear")
LATENT_DYNAMICS = ("single", "gaussian", "gaussian_normalized", "partitioned", "additive_gaussian",
                   "additive_gravitational", "circle", "circle_mean")
CURVE_DYNAMICS = ("circle", "circle_mean")
STABILITY_LOSSES = ("contrastive", "triplet")
MAPPING_REFS = ("onehot", "random")
CIRCLE_RADIAL = ("logistic", "squared")
ORIENTATION_LOSSES = ("none", "mse_theta", "mse_z", "contrastive_theta", "contrastive_z")
NORM_SIDES = ("symmetric", "signed")
GOAL_SELECTIONS = ("task", "latent", "demo")
DISTANCE_METRICS = ("euclidean", "spherical")
SPHERE_STEPS = ("exp", "projected")
GOAL_EQUILIBRIA = ("learned", "anchored")


def manifold_name_problem(space: str) -> str:
    """Why ``space`` is not a valid state-space name, or ``""``."""
    if space == "euclidean":
        return ""
    parts = space.split("x")
    for part in parts:
        kind, n = part[:1], part[1:]
        if kind not in ("R", "S") or not n.isdigit() or int(n) < 1:
            return f"unknown part {part!r}: expected 'euclidean' or parts like R3, S2, S3 joined by 'x'"
    if all(p.startswith("R") for p in parts):
        return "an all-Euclidean space is 'euclidean'"
    return ""


@dataclasses.dataclass(frozen=True)
class NetworkConfig(ConfigPart):
    """The encoder psi, decoder phi and gain networks (:mod:`mamp_jax.nn`)."""

    # Networks: encoder psi = ``n_layers`` Dense layers (the last one has ``latent_dim`` units),
    # decoder phi mirrors it back to the task dimension.
    hidden: int = 300
    n_layers: int = 3
    latent_dim: int = 300
    # The encoder's last activation: CONDOR's GELU, or none (the partitioned system needs latent -1).
    encoder_output: str = "gelu"

    def problems(self) -> list[str]:
        return at_least(self, ("hidden", "n_layers", "latent_dim"), 1) + one_of(self, "encoder_output", ENCODER_OUTPUTS)


@dataclasses.dataclass(frozen=True)
class FieldConfig(ConfigPart):
    """The designed latent field and the task-space step (:mod:`mamp_jax.dynamics`, :mod:`mamp_jax.model`)."""

    # Latent dynamics (see mamp_jax.dynamics): "single" is CONDOR's ydot = alpha(y) * (y_goal - y); the
    # multi-goal fields scale their pull by the same gains alpha(y) (adaptive, in [gain_min, gain_max]) or
    # by fixed_gain.
    latent_dynamics: str = "single"
    sigma: float = 1.0  # width of each goal's Gaussian ("gaussian", "additive_*"), latent units
    double_well: float = 0.1  # beta of the partitioned system's double well on the last latent component
    adaptive_gains: bool = True
    gain_min: float = 0.0
    gain_max: float = 0.0997
    fixed_gain: float = 0.008
    # Let the stability loss's gradient reach the latent goal psi(x_goal), as in CONDOR's reference code.
    # Without it the separation margin pushes the equilibrium a few mm past the goal on LASA shapes whose
    # demonstrations arrive with speed (Sine: 9.5 mm vs 0.8 mm with it, 4000 iterations, same seed).
    goal_gradient: bool = True
    # Clip each task-space step so the state never leaves the box [-1, 1]^dim (a positively invariant set).
    saturate: bool = True
    # "anchored": every goal is an equilibrium of the task-space step by construction: the decoded velocity
    # minus, within anchor_radius of each goal, a smooth bump times the velocity decoded at that goal
    # (mamp_jax.model.anchor_weights); for a contour (the continuous case), within anchor_radius of the
    # contour, the bump of the distance to it times the velocity decoded at the nearest contour point, so
    # every point of the contour is an equilibrium; "learned": the decoded velocity as it is (CONDOR),
    # whose equilibria lie wherever training put them.
    goal_equilibria: str = "learned"
    # The bump's radius in normalised units (the box is [-1, 1]); for point goals capped at half the smallest
    # distance between two goals so that no goal lies in another goal's bump.
    anchor_radius: float = 0.2

    def problems(self) -> list[str]:
        problems = one_of(self, "latent_dynamics", LATENT_DYNAMICS) + positive(self, ("sigma", "double_well"))
        problems += one_of(self, "goal_equilibria", GOAL_EQUILIBRIA) + positive(self, ("anchor_radius",))
        problems += [f"fixed_gain={self.fixed_gain} (must be >= 0)"] if self.fixed_gain < 0 else []
        if not 0.0 <= self.gain_min <= self.gain_max:
            problems.append(f"gain_min={self.gain_min}, gain_max={self.gain_max} (need 0 <= min <= max)")
        return problems


@dataclasses.dataclass(frozen=True)
class LossConfig(ConfigPart):
    """The CONDOR-family losses: imitation, stability and teacher forcing (:mod:`mamp_jax.losses`)."""

    imitation_weight: float = 1.0
    stability_weight: float = 0.93
    stability_loss: str = "contrastive"
    stability_window: int = 2
    margin: float = 0.0333
    triplet_margin: float = 1e-4
    latent_step_margin: bool = False  # cap the margin by the latent system's own step (see losses.stability)
    # Teacher forcing (mapping loss): mapping_weight * mapping_decay**iteration * MSE(psi(goal_i), ref_i).
    # References: "onehot" = mapping_distance / sqrt(2) * e_i (every pair mapping_distance apart), "random"
    # = random directions of the same norm (fixed seed). The partitioned system uses its own prior instead.
    mapping_weight: float = 0.0
    mapping_decay: float = 1.0
    mapping_refs: str = "onehot"
    mapping_distance: float = 3.0

    def problems(self) -> list[str]:
        problems = one_of(self, "stability_loss", STABILITY_LOSSES) + at_least(self, ("stability_window",), 2)
        problems += one_of(self, "mapping_refs", MAPPING_REFS) + positive(self, ("mapping_distance",))
        problems += at_least(self, ("margin", "triplet_margin", "mapping_weight", "imitation_weight",
                                    "stability_weight"), 0)
        if not 0.0 < self.mapping_decay <= 1.0:
            problems.append(f"mapping_decay={self.mapping_decay} (must be in (0, 1])")
        return problems


@dataclasses.dataclass(frozen=True)
class StableNodeConfig(ConfigPart):
    """The StableNODE baseline only (:mod:`mamp_jax.methods.stable_node`)."""

    # StableNODE baseline (mamp_jax.methods.stable_node): coupling-layer bijection, Lyapunov correction.
    flow_layers: int = 4
    flow_hidden: int = 64
    lyapunov_rate: float = 0.01  # alpha: V must decrease at least like exp(-alpha t), t in steps
    correction_band: float = 1e-3  # s
    correction_eps: float = 0.0  # eps; 0 keeps the exact Lyapunov decrease

    def problems(self) -> list[str]:
        return (at_least(self, ("flow_layers", "flow_hidden"), 1) + positive(self, ("lyapunov_rate", "correction_band"))
                + at_least(self, ("correction_eps",), 0))


@dataclasses.dataclass(frozen=True)
class ContourConfig(ConfigPart):
    """The continuous case only: a contour of goals on the latent unit circle (:mod:`mamp_jax.methods.continuous`)."""

    # Continuous case (method "continuous", mamp_jax.methods.continuous): a closed curve of goals mapped
    # onto the latent unit circle. beta(|y|^2) is the circle's radial gain, clipped to
    # [circle_beta_min, circle_beta_max]; circle_radial "logistic" is rdot = beta r (1 - r), "squared" the
    # thesis' printed beta r (1 - r)^2 (not attracting from outside).
    circle_radial: str = "logistic"
    circle_beta_min: float = 0.005
    circle_beta_max: float = 0.0997
    norm_weight: float = 1.0  # contrastive norm (eq. 13): curve onto |y[:2]| = 1, negatives off it
    norm_margin: float = 0.1  # epsilon of eq. 13, on (|y[:2]|^2 - 1)^2
    hard_negatives: bool = True  # negatives = hard negatives + random workspace points (else random only)
    # "symmetric": eq. 13 (negatives off the circle either way); "signed" (default): outside negatives to
    # r > 1, inside ones to r < 1 (losses.signed_norm). Star, quick networks, 8000 iterations, same seed:
    # 11.7 % spurious with eq. 13 (the far field points at the box corners), 1.2 % signed.
    norm_sides: str = "signed"
    orientation_loss: str = "mse_z"  # none | mse_theta | mse_z | contrastive_theta | contrastive_z
    orientation_weight: float = 1.0
    orientation_margin: float = 0.01  # tolerance of the contrastive orientation losses
    contour_points: int = 1000  # the contour is resampled to this many points at uniform arc length
    contour_speed: float = 0.05  # largest per-step displacement (normalised units) the decoder can output

    def problems(self) -> list[str]:
        problems = one_of(self, "circle_radial", CIRCLE_RADIAL) + one_of(self, "orientation_loss", ORIENTATION_LOSSES)
        problems += one_of(self, "norm_sides", NORM_SIDES)
        if not 0.0 < self.circle_beta_min <= self.circle_beta_max < 2.0:
            problems.append(f"circle_beta_min={self.circle_beta_min}, circle_beta_max={self.circle_beta_max} "
                            "(need 0 < min <= max < 2 for a stable unit circle)")
        problems += at_least(self, ("norm_weight", "norm_margin", "orientation_weight", "orientation_margin"), 0)
        if self.contour_points < 8 or not self.contour_speed > 0:
            problems.append(f"contour_points={self.contour_points} (>= 8), contour_speed={self.contour_speed} (> 0)")
        return problems


@dataclasses.dataclass(frozen=True)
class PoseConfig(ConfigPart):
    """The PUMA methods only: state spaces with sphere parts and the triplet loss (:mod:`mamp_jax.methods.puma`)."""

    # PUMA (methods "puma"/"multi_puma", mamp_jax.methods.puma): no designed latent field; the triplet loss
    # makes psi of every task-space rollout approach psi of its selected goal. ``space`` names the state
    # space: "euclidean" (every coordinate in R) or parts joined by "x", e.g. "R3xS3" for a position and a
    # unit quaternion (mamp_jax.manifolds); sphere parts move by the exponential map ("exp") or a projected
    # Euler step ("projected"). goal_selection: (a) "task" nearest goal, (b) "latent" nearest latent goal,
    # (c) "demo" the goal of the nearest demonstration point in latent space (thesis eq. 18-19).
    # distance_metric "spherical": great-circle distances in latent space (eq. 16-17) and on the sphere parts
    # of task states; "euclidean": plain norms everywhere.
    space: str = "euclidean"
    sphere_step: str = "exp"
    goal_selection: str = "demo"
    distance_metric: str = "euclidean"
    # The goal selections' nearest-neighbour distance: "euclidean" (plain norms, whatever the triplet uses) or
    # "metric" (distance_metric's). Close paths, spherical triplet, (c), 1000 iterations, 5 seeds: 94.5 %
    # converged with "metric", 96.1 % with "euclidean" (100.0 against 99.9 % with the boundary loss; 600
    # iterations: 63.9 against 91.0 %): a great-circle lookup ignores the latent norm.
    selection_distance: str = "euclidean"
    boundary_weight: float = 0.0  # lambda of the boundary loss (thesis 3.3.3); 0 = off
    boundary_eps: float = 0.05  # states within this of a face of [-1, 1]^d count as on the boundary
    angle_threshold: float = 5.0  # degrees: a converged pose is within threshold and this angle of a goal
    eval_starts: int = 10_000  # random start poses of the pose evaluation (state spaces with sphere parts)

    def problems(self) -> list[str]:
        problems = one_of(self, "goal_selection", GOAL_SELECTIONS) + one_of(self, "distance_metric", DISTANCE_METRICS)
        problems += one_of(self, "sphere_step", SPHERE_STEPS)
        problems += one_of(self, "selection_distance", ("metric", "euclidean"))
        space_problem = manifold_name_problem(self.space)
        if space_problem:
            problems.append(f"space={self.space!r} ({space_problem})")
        if self.boundary_weight < 0 or not self.boundary_eps > 0 or not self.angle_threshold > 0:
            problems.append(f"boundary_weight={self.boundary_weight} (>= 0), boundary_eps={self.boundary_eps} (> 0), "
                            f"angle_threshold={self.angle_threshold} (> 0)")
        return problems + at_least(self, ("eval_starts",), 1)

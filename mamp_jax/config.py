"""Static configuration: one frozen dataclass, named presets, and strict overrides."""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
from collections.abc import Mapping
from typing import Any

_MULTI_CONDOR = ("multi_condor", "multi_condor_no_tf", "multi_condor_stability_tf", "multi_condor_bc")
_PUMA = ("puma", "multi_puma")
_VALID_METHODS = ("condor", *_MULTI_CONDOR, "stacked_condor", "stable_node", "continuous", *_PUMA)
_VALID_STABILITY = ("contrastive", "triplet")
_VALID_DYNAMICS = ("single", "gaussian", "gaussian_normalized", "partitioned", "additive_gaussian",
                   "additive_gravitational", "circle", "circle_mean")
_CURVE_DYNAMICS = ("circle", "circle_mean")
_VALID_RADIAL = ("logistic", "squared")
_VALID_ORIENTATION = ("none", "mse_theta", "mse_z", "contrastive_theta", "contrastive_z")
_VALID_REFS = ("onehot", "random")
_VALID_ENCODER_OUTPUT = ("gelu", "linear")
_VALID_SELECTION = ("task", "latent", "demo")
_VALID_METRIC = ("euclidean", "spherical")
_VALID_SPHERE_STEP = ("exp", "projected")


# Config.matmul_precision -> the jax.lax.DotAlgorithmPreset name every training matmul uses (None: platform default;
# "bfloat16_emulated": float32 matmuls whose operands are rounded to bfloat16 first, mamp_jax.emulate, so a CPU
# shows the accuracy of "bfloat16", which the CPU backend itself ignores).
MATMUL_ALGORITHMS: dict[str, str | None] = {"default": None, "float32": "F32_F32_F32",
                                            "tensorfloat32": "TF32_TF32_F32", "bfloat16": "BF16_BF16_F32",
                                            "bfloat16_emulated": None}
# Config.activation_dtype values (the dtype the networks' layers compute in during training).
ACTIVATION_DTYPES = ("float32", "bfloat16", "bfloat16_hidden", "float16", "float16_hidden")
# Config.remat values (what the CONDOR-family rollouts keep of each step for the backward pass).
REMAT_MODES = ("off", "step", "dots", "bfloat16")


@dataclasses.dataclass(frozen=True)
class Config:
    """Everything that shapes a run. Hashable, so it can be closed over by jitted functions.

    Defaults are CONDOR's LASA settings (first-order, 2-D); :data:`PRESETS` holds named variants.
    """

    method: str = "condor"
    # Networks: encoder psi = ``n_layers`` Dense layers (the last one has ``latent_dim`` units),
    # decoder phi mirrors it back to the task dimension.
    hidden: int = 300
    n_layers: int = 3
    latent_dim: int = 300
    # The encoder's last activation: CONDOR's GELU, or none (the partitioned system needs latent -1).
    encoder_output: str = "gelu"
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
    # Losses.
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
    # StableNODE baseline (mamp_jax.methods.stable_node): coupling-layer bijection, Lyapunov correction.
    flow_layers: int = 4
    flow_hidden: int = 64
    lyapunov_rate: float = 0.01  # alpha: V must decrease at least like exp(-alpha t), t in steps
    correction_band: float = 1e-3  # s
    correction_eps: float = 0.0  # eps; 0 keeps the exact Lyapunov decrease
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
    # Optimisation.
    batch_size: int = 250
    window: int = 15
    learning_rate: float = 4.9e-4
    # 1: a constant learning rate (CONDOR's); < 1: cosine decay over `iterations` to this fraction of it.
    lr_final_fraction: float = 1.0
    weight_decay: float = 1e-4
    iterations: int = 41_000
    chunk: int = 500
    grad_clip: float = 0.0  # clip the global gradient norm to this value before AdamW; 0 = off
    # Training-state checkpoints (for `mamp train --resume`) every this many iterations, rounded up to a
    # whole chunk; 0 = only at the end. Each one is written atomically.
    checkpoint_every: int = 0
    saturate: bool = True
    unroll: bool = True  # unroll the imitation window: ~1.3x faster steps on CPU and GPU
    # Run the stability starts through the first steps of the imitation rollout as one batch: the same
    # arithmetic with fewer sequential network passes (the GPU is launch-bound at these sizes).
    shared_rollout: bool = True
    # CONDOR-family losses: take the weight gradients after the backward pass, one matmul per weight over all
    # its uses (mamp_jax.tape); the same gradient with far fewer kernels per iteration. "auto": on GPUs and
    # TPUs for one model per device (launch-bound at these sizes), off for several vmapped models (bandwidth-
    # bound: the tape's concatenations cost more) and on CPUs (one tall matmul is slower there).
    defer_weight_grads: str = "auto"
    # AdamW on one flat vector of all parameters (optax.flatten): one fused update instead of one per leaf.
    flat_optimizer: bool = False
    # Matrix-unit precision of the training step's matmuls (forward and backward): "default" (the platform's:
    # TF32 on NVIDIA GPUs since Ampere, float32 on CPUs), "float32", "tensorfloat32" or "bfloat16" (bf16
    # inputs, float32 accumulation). Evaluation always runs at the default precision. XLA's CPU backend
    # computes every one of these at float32 (a bf16 matmul there equals the float32 one exactly).
    matmul_precision: str = "default"
    # Mixed precision of the training step: "bfloat16" runs the networks' layers (matmuls, LayerNorm outputs,
    # GELU) in bfloat16, so activations and their cotangents take half the memory traffic of float32; the
    # parameters, the optimizer, the latent field, the Euler states and the losses stay float32 (LayerNorm
    # statistics too). It already rounds every matmul input as matmul_precision="bfloat16" does, and also
    # the matmul outputs. Evaluation runs at float32. Not with the tape (defer_weight_grads="on"). Only the
    # encoder, decoder and gain networks (mamp_jax.nn); StableNODE's flow stays float32. "bfloat16_hidden":
    # the same, but each network's last layer at float32 (the latent state and the decoded output unrounded).
    # "float16" / "float16_hidden": the same in float16, whose 11 significant bits match the TF32 matrix units'
    # inputs (bfloat16 keeps 8), with dynamic loss scaling (mamp_jax.loss_scale) for its narrow range: the
    # loss is multiplied by loss_scale (a power of two) before the backward pass, the scale halves after a
    # gradient that overflowed (that step is skipped) and doubles after loss_scale_period good steps.
    activation_dtype: str = "float32"
    loss_scale: float = 32768.0
    loss_scale_period: int = 2000
    # The share of the iterations trained at activation_dtype, from the start (rounded down to whole chunks);
    # the rest train at float32, so the last stretch of training (where checkpoint selection mostly picks its
    # model) is at full precision. 1: all of them.
    activation_dtype_until: float = 1.0
    # With a 16-bit activation_dtype: the networks pad their rows (states per call) and widths to multiples
    # of align_layers once per call and slice their outputs (mamp_jax.nn), the same function; XLA otherwise
    # pads both operands of every float16 / bfloat16 GEMM whose dimensions are not multiples of 8 (the
    # condor preset's width 300 and 250 states) for the tensor cores, one kernel each. 1: off. 8 is measured
    # faster for vmapped 16-bit models on a GPU (benchmarks/RESULTS.md, "Layer options"). Without a 16-bit
    # activation_dtype it changes nothing.
    align_layers: int = 8
    # With align_layers > 1 and a 16-bit activation_dtype: each dense layer whose input width is not a multiple
    # of align_layers carries its bias in its padded kernel against a column of ones in the padding
    # (mamp_jax.nn._run_aligned; no width grows for it), so the backward pass gets the bias gradient from
    # the weight-gradient GEMM rather than from a column-sum kernel per layer and step. The same function.
    # Measured faster on a GPU from 1 to 256 vmapped models (benchmarks/RESULTS.md, "Layer options"). Without
    # align_layers > 1 and a 16-bit dtype it changes nothing.
    fold_bias: bool = True
    # With align_layers > 1 and a 16-bit activation_dtype: every LayerNorm, and each hidden layer's
    # GELU(LayerNorm(.)) as one, gets a hand-written backward pass (mamp_jax.nn._lean_norm) that stores only
    # its input and two numbers per row and recomputes the normalisation and the GELU's tanh. The same
    # function; its gradient in float32. "on" / "off"; "auto": on for up to 16 models per device on a GPU,
    # where it is measured faster, off for more (slower there: XLA keeps a float32 cotangent between its
    # passes) and on CPUs (not timed there): mamp_jax.train.uses_lean_norm_gelu, benchmarks/RESULTS.md.
    lean_norm_gelu: str = "auto"
    # Rematerialisation of the CONDOR-family rollouts' steps (jax.checkpoint around each Euler step): "off"
    # stores every step's activations for the backward pass; "step" stores only each step's input and
    # recomputes the networks' forward pass in the backward one; "dots" stores the matmul outputs and
    # recomputes the rest. More arithmetic for less stored activation memory; the same gradient; not with
    # the tape. On a GPU it is measured slower (benchmarks/RESULTS.md), so it is for fitting more
    # vmapped seeds into memory, not for speed. "bfloat16" stores every activation, rounded to bfloat16
    # (the forward pass and the loss stay float32, the gradient is approximate): half the traffic between the
    # passes, with no recomputation.
    remat: str = "off"
    # Runs vmapped in one call (seeds, datasets) are split into this many groups whose steps are traced side
    # by side in one loop body (mamp_jax.train.chunk_program): independent, smaller kernel chains that a GPU's
    # CUDA graph with concurrent regions may overlap. The same models; 1: one vmapped group (2 and 4 groups
    # are measured slower on a GPU: each smaller kernel costs about as much as the whole batch's;
    # benchmarks/RESULTS.md).
    run_groups: int = 1
    # Checkpoint selection (CONDOR's protocol): every select_every iterations score the model on a
    # select_grid^dim grid (select_steps Euler steps) and on the demos; keep the best. 0 = keep the last.
    select_every: int = 1000
    select_grid: int = 16
    select_steps: int = 2000
    select_points: int = 100
    # With several goals, selection also counts the demonstrations whose reproduction is not held at its own
    # goal select_steps steps later (mamp_jax.selection); False: the grid and the errors only.
    select_held: bool = True
    # Data preprocessing.
    n_goals: int = 1
    workspace_margin: float = 0.3
    resample: int = 0  # 0: keep the recorded points; N: N points at uniform arc length
    # 0: keep every recorded point; N: subsample long demonstrations in time, one stride for all of them, so
    # the longest has about N points (a fixed rollout budget, e.g. Table 1's 500 steps, then covers them)
    max_points: int = 0
    # Bend each demonstration so it ends exactly on its goal (data.preprocess.bend_to_goals): hand-drawn
    # demonstrations of one goal end a few units apart, and imitation then pulls the equilibrium off the goal.
    end_at_goal: bool = False
    smoothing: float = 0.0
    # Evaluation.
    grid: int = 100
    grid_steps: int = 500
    grid_batch: int = 16_384
    # The spurious-attractor threshold (mamp_jax.metrics.threshold): an absolute distance in data units when
    # > 0, else threshold_pct % of the workspace diagonal (the same in any unit). CONDOR's 2 mm on LASA is
    # 2.2-2.9 % of its shapes' diagonals, so 2 % is at least as strict on every one of them.
    threshold: float = 0.0
    threshold_pct: float = 2.0

    def __post_init__(self):
        # Types first (a string where a number belongs would break the range checks below). ints are
        # accepted for floats; bools are not numbers here.
        accepted = {"int": numbers.Integral, "float": numbers.Real, "bool": bool, "str": str}
        problems = []
        for field in dataclasses.fields(self):
            value, kind = getattr(self, field.name), accepted.get(getattr(field.type, "__name__", field.type))
            if kind is None:
                continue
            if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
                problems.append(f"{field.name}={value!r} (must be {field.type}, got {type(value).__name__})")
            elif kind is numbers.Real and not math.isfinite(value):
                problems.append(f"{field.name}={value!r} (must be a finite number)")
        if problems:
            raise ValueError("invalid config: " + "; ".join(problems))
        if self.method not in _VALID_METHODS:
            problems.append(f"method={self.method!r} (valid: {', '.join(_VALID_METHODS)})")
        if self.stability_loss not in _VALID_STABILITY:
            problems.append(f"stability_loss={self.stability_loss!r} (valid: {', '.join(_VALID_STABILITY)})")
        for name in ("hidden", "n_layers", "latent_dim", "batch_size", "iterations", "chunk", "n_goals", "grid"):
            if getattr(self, name) < 1:
                problems.append(f"{name}={getattr(self, name)} (must be >= 1)")
        for name in ("window", "stability_window"):
            if getattr(self, name) < 2:
                problems.append(f"{name}={getattr(self, name)} (must be >= 2)")
        for name, valid in (("latent_dynamics", _VALID_DYNAMICS), ("mapping_refs", _VALID_REFS),
                            ("circle_radial", _VALID_RADIAL), ("orientation_loss", _VALID_ORIENTATION),
                            ("norm_sides", ("symmetric", "signed")), ("goal_selection", _VALID_SELECTION),
                            ("distance_metric", _VALID_METRIC), ("sphere_step", _VALID_SPHERE_STEP),
                            ("selection_distance", ("metric", "euclidean")),
                            ("defer_weight_grads", ("auto", "on", "off")),
                            ("lean_norm_gelu", ("auto", "on", "off")),
                            ("matmul_precision", tuple(MATMUL_ALGORITHMS)),
                            ("activation_dtype", ACTIVATION_DTYPES),
                            ("remat", REMAT_MODES),
                            ("encoder_output", _VALID_ENCODER_OUTPUT)):
            if getattr(self, name) not in valid:
                problems.append(f"{name}={getattr(self, name)!r} (valid: {', '.join(valid)})")
        for name in ("grid_batch", "flow_layers", "flow_hidden"):
            if getattr(self, name) < 1:
                problems.append(f"{name}={getattr(self, name)} (must be >= 1)")
        single = self.method == "condor" or (self.latent_dynamics == "single" and self.method in _MULTI_CONDOR)
        if single and self.n_goals > 1:
            problems.append(f"n_goals={self.n_goals} (method {self.method!r} with latent_dynamics="
                            f"{self.latent_dynamics!r} has a single attractor: use 1 goal or a multi-goal method)")
        if self.latent_dynamics == "partitioned" and self.n_goals != 2:
            problems.append(f"n_goals={self.n_goals} (latent_dynamics 'partitioned' has exactly 2 attractors)")
        for name in ("sigma", "double_well", "mapping_distance", "lyapunov_rate", "correction_band", "learning_rate",
                     "threshold_pct"):
            if not getattr(self, name) > 0:
                problems.append(f"{name}={getattr(self, name)} (must be > 0)")
        if not math.isfinite(self.threshold):
            problems.append(f"threshold={self.threshold} (data units, finite; 0 for threshold_pct of the workspace)")
        if self.threshold_pct > 100:
            problems.append(f"threshold_pct={self.threshold_pct} (a percentage of the workspace diagonal, <= 100)")
        for name in ("threshold", "margin", "triplet_margin", "mapping_weight", "imitation_weight", "stability_weight",
                     "workspace_margin", "weight_decay", "fixed_gain", "correction_eps"):
            if getattr(self, name) < 0:
                problems.append(f"{name}={getattr(self, name)} (must be >= 0)")
        if self.remat != "off" and self.defer_weight_grads == "on":
            why = ("its own backward pass replaces the tape's" if self.remat == "bfloat16"
                   else "the tape records each layer once, a rematerialised step runs it twice")
            problems.append(f"remat={self.remat!r} with defer_weight_grads='on' ({why})")
        if self.activation_dtype != "float32" and self.defer_weight_grads == "on":
            problems.append(f"activation_dtype={self.activation_dtype!r} with defer_weight_grads='on' (the tape "
                            "records float32 layers: use 'auto' or 'off')")
        if self.activation_dtype.startswith("bfloat16") and self.matmul_precision not in ("default", "bfloat16"):
            problems.append(f"activation_dtype={self.activation_dtype!r} with matmul_precision="
                            f"{self.matmul_precision!r} (bfloat16 layers multiply bfloat16 operands: use 'default')")
        if self.activation_dtype.startswith("float16"):
            if self.matmul_precision != "default":
                problems.append(f"activation_dtype={self.activation_dtype!r} with matmul_precision="
                                f"{self.matmul_precision!r} (float16 layers multiply float16 operands: use 'default')")
            if self.remat == "bfloat16":
                problems.append(f"activation_dtype={self.activation_dtype!r} with remat='bfloat16' (it would store "
                                "the float16 activations rounded to bfloat16)")
        if not (self.loss_scale >= 1.0 and math.frexp(self.loss_scale)[0] == 0.5):
            problems.append(f"loss_scale={self.loss_scale} (must be a power of two >= 1, so that unscaling is exact)")
        if self.run_groups < 1:
            problems.append(f"run_groups={self.run_groups} (must be >= 1)")
        if self.align_layers < 1:
            problems.append(f"align_layers={self.align_layers} (must be >= 1)")
        if self.loss_scale_period < 1:
            problems.append(f"loss_scale_period={self.loss_scale_period} (must be >= 1)")
        if not 0.0 <= self.activation_dtype_until <= 1.0:
            problems.append(f"activation_dtype_until={self.activation_dtype_until} (must be in [0, 1])")
        if not 0.0 < self.mapping_decay <= 1.0:
            problems.append(f"mapping_decay={self.mapping_decay} (must be in (0, 1])")
        if not 0.0 <= self.gain_min <= self.gain_max:
            problems.append(f"gain_min={self.gain_min}, gain_max={self.gain_max} (need 0 <= min <= max)")
        if not 0.0 <= self.lr_final_fraction <= 1.0:
            problems.append(f"lr_final_fraction={self.lr_final_fraction} (must be in [0, 1]; 1 keeps it constant)")
        if self.select_every < 0 or self.select_grid < 1 or self.select_steps < 0 or self.select_points < 2:
            problems.append("select_every >= 0, select_grid >= 1, select_steps >= 0, select_points >= 2 required")
        if self.grid_steps < 0 or self.resample < 0 or self.smoothing < 0 or self.max_points < 0:
            problems.append("grid_steps, resample, max_points and smoothing must be >= 0")
        if 0 < self.max_points < self.window:
            problems.append(f"max_points={self.max_points} (the subsampled demos could be shorter than window="
                            f"{self.window})")
        if self.resample == 1:
            problems.append("resample=1 (0 keeps the recorded points, else at least 2 points)")
        elif 0 < self.resample < self.window:
            problems.append(f"resample={self.resample} (the resampled demos would be shorter than window="
                            f"{self.window})")
        curve_method, curve_field = self.method == "continuous", self.latent_dynamics in _CURVE_DYNAMICS
        if curve_method != curve_field:
            problems.append(f"method={self.method!r} with latent_dynamics={self.latent_dynamics!r} (the curve fields "
                            f"{', '.join(_CURVE_DYNAMICS)} go with method 'continuous' and only with it)")
        if not 0.0 < self.circle_beta_min <= self.circle_beta_max < 2.0:
            problems.append(f"circle_beta_min={self.circle_beta_min}, circle_beta_max={self.circle_beta_max} "
                            "(need 0 < min <= max < 2 for a stable unit circle)")
        for name in ("norm_weight", "norm_margin", "orientation_weight", "orientation_margin"):
            if getattr(self, name) < 0:
                problems.append(f"{name}={getattr(self, name)} (must be >= 0)")
        if self.contour_points < 8 or not self.contour_speed > 0:
            problems.append(f"contour_points={self.contour_points} (>= 8), contour_speed={self.contour_speed} (> 0)")
        space_problem = _space_problem(self.space)
        if space_problem:
            problems.append(f"space={self.space!r} ({space_problem})")
        elif self.space != "euclidean" and self.method not in _PUMA:
            problems.append(f"space={self.space!r} with method {self.method!r} (state spaces with sphere parts are "
                            f"learned by the PUMA methods {', '.join(_PUMA)}; other methods need 'euclidean')")
        if self.method == "puma" and self.n_goals != 1:
            problems.append(f"n_goals={self.n_goals} (method 'puma' has a single goal; use 'multi_puma')")
        if self.boundary_weight < 0 or not self.boundary_eps > 0 or not self.angle_threshold > 0:
            problems.append(f"boundary_weight={self.boundary_weight} (>= 0), boundary_eps={self.boundary_eps} (> 0), "
                            f"angle_threshold={self.angle_threshold} (> 0)")
        if self.eval_starts < 1:
            problems.append(f"eval_starts={self.eval_starts} (must be >= 1)")
        if self.grad_clip < 0 or self.checkpoint_every < 0:
            problems.append(f"grad_clip={self.grad_clip}, checkpoint_every={self.checkpoint_every} (must be >= 0)")
        if problems:
            raise ValueError("invalid config: " + "; ".join(problems))

    def replace(self, **changes: Any) -> Config:
        """A copy with ``changes``; an unknown key is an error that names it."""
        unknown = sorted(set(changes) - {f.name for f in dataclasses.fields(self)})
        if unknown:
            raise ValueError(f"unknown config key(s): {', '.join(unknown)}{_did_you_mean(unknown[0])} "
                             f"(known: {', '.join(field_names())})")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        from . import jsonio

        return jsonio.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> Config:
        values = dict(values)
        if isinstance(values.get("lean_norm_gelu"), bool):  # saved before it took "auto" / "on" / "off"
            values["lean_norm_gelu"] = "on" if values["lean_norm_gelu"] else "off"
        return cls().replace(**values)


def _space_problem(space: str) -> str:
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


def field_names() -> list[str]:
    return [f.name for f in dataclasses.fields(Config)]


# Short names users type for config fields, which string similarity alone does not find.
_ALIASES = {"lr": "learning_rate", "iters": "iterations", "steps": "grid_steps", "goals": "n_goals",
            "batch": "batch_size", "layers": "n_layers", "width": "hidden", "clip": "grad_clip",
            "seed": "--seed", "seeds": "--seeds"}


def _did_you_mean(key: str) -> str:
    """``"; did you mean 'learning_rate'?"`` for a mistyped key, or ``""``."""
    key = str(key)
    alias = _ALIASES.get(key.lower().replace("-", "_"))
    if alias is not None and alias.startswith("--"):
        return f"; did you mean the option {alias}?"
    close = [alias] if alias else difflib.get_close_matches(key, field_names(), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


PRESETS: dict[str, Config] = {
    # CONDOR's published LASA hyperparameters.
    "condor": Config(),
    # A few minutes on a 2-core CPU: smaller networks, fewer iterations, coarser evaluation grid.
    "quick": Config(hidden=128, latent_dim=128, iterations=4000, batch_size=128, chunk=250, grid=40,
                    grid_steps=2000, select_every=500, select_grid=10, select_steps=2000),
    # Seconds: for tests and smoke runs.
    "tiny": Config(hidden=32, latent_dim=32, iterations=200, batch_size=32, window=5, chunk=50, grid=10,
                   grid_steps=50, select_every=0),
}


# What each method name sets on top of a size preset: the thesis' Multi-Condor and its ablations (Table 1).
METHODS: dict[str, dict[str, Any]] = {
    "condor": dict(method="condor", latent_dynamics="single", mapping_weight=0.0),
    # imitation + stability + teacher forcing that fades
    "multi_condor": dict(method="multi_condor", latent_dynamics="gaussian", mapping_weight=1.0,
                         mapping_decay=0.999),
    # imitation + stability
    "multi_condor_no_tf": dict(method="multi_condor_no_tf", latent_dynamics="gaussian", mapping_weight=0.0),
    # stability + teacher forcing, no imitation
    "multi_condor_stability_tf": dict(method="multi_condor_stability_tf", latent_dynamics="gaussian",
                                      mapping_weight=1.0, mapping_decay=0.999, imitation_weight=0.0),
    # imitation only (behaviour cloning)
    "multi_condor_bc": dict(method="multi_condor_bc", latent_dynamics="gaussian", mapping_weight=0.0,
                            stability_weight=0.0),
    # baseline: one CONDOR model per goal, the workspace split by distance to the goals
    "stacked_condor": dict(method="stacked_condor", latent_dynamics="single", mapping_weight=0.0),
    # baseline: StableNODE, a Lyapunov-corrected neural ODE through a coupling-layer bijection
    "stable_node": dict(method="stable_node", latent_dynamics="single", mapping_weight=0.0),
    # a closed curve of goals (an object's contour) on the latent unit circle; the encoder must reach
    # negative latent values, so its output is linear
    "continuous": dict(method="continuous", latent_dynamics="circle", mapping_weight=0.0, imitation_weight=0.0,
                       encoder_output="linear", n_goals=1),
    # PUMA: triplet stability on psi along the task rollouts, no designed latent field; one goal, with the
    # PUMA paper's first-order settings (lr 1e-4 without weight decay, equal loss weights, a 2-step stability
    # window, triplet margin 1.25e-4; networks and batch from the size preset) ...
    "puma": dict(method="puma", latent_dynamics="single", mapping_weight=0.0, stability_loss="triplet",
                 stability_window=2, n_goals=1, learning_rate=1e-4, weight_decay=0.0, stability_weight=1.0,
                 triplet_margin=1.25e-4),
    # ... and with several goals, each sample pulled to the goal chosen by goal_selection (this project's
    # defaults otherwise: CONDOR's optimiser and weights, a 4-step stability window), with the boundary loss:
    # on R^3 x S^3 close paths it lifted random-start convergence from 88.8-99.2 % to 99.6-99.97 %
    # (experiments/results/orientation.md)
    "multi_puma": dict(method="multi_puma", latent_dynamics="single", mapping_weight=0.0, stability_loss="triplet",
                       stability_window=4, boundary_weight=1.0),
}


def preset(name: str, method: str | None = None) -> Config:
    """The size preset ``name``, with the settings of ``method`` (a key of :data:`METHODS`) applied."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r} (valid: {', '.join(PRESETS)})")
    config = PRESETS[name]
    if method is None:
        return config
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r} (valid: {', '.join(METHODS)})")
    changes = dict(METHODS[method])
    if is_multi_goal(method):  # multi-goal methods keep the preset's n_goals only if it is not CONDOR's 1
        changes.setdefault("n_goals", max(config.n_goals, 2))
    return config.replace(**changes)


def is_multi_goal(method: str) -> bool:
    return method not in ("condor", "puma", "continuous")


def parse_overrides(items: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """Parses ``key=value`` strings into typed values using the :class:`Config` field types."""
    types = {f.name: f.type for f in dataclasses.fields(Config)}
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep:
            raise ValueError(f"override {item!r} is not of the form key=value")
        if key not in types:
            raise ValueError(f"unknown config key {key!r} in --set {item!r}{_did_you_mean(key)} "
                             f"(known: {', '.join(types)})")
        kind = types[key]
        try:
            if kind in ("bool", bool):
                low = raw.strip().lower()
                if low not in ("true", "false", "1", "0", "yes", "no"):
                    raise ValueError(raw)
                out[key] = low in ("true", "1", "yes")
            elif kind in ("int", int):
                out[key] = int(raw)
            elif kind in ("float", float):
                out[key] = float(raw)
            else:
                out[key] = raw
        except ValueError:
            raise ValueError(f"--set {item!r}: {raw!r} is not a valid {kind} for {key!r}") from None
    return out

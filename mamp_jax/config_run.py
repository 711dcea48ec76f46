"""The configuration parts of a run around the model: optimisation, execution (the speed options), checkpoint
selection, data preparation and evaluation. :class:`mamp_jax.config.Config` joins them."""

from __future__ import annotations

import dataclasses
import math

from .config_base import ConfigPart, at_least, one_of, positive

# ExecConfig.matmul_precision -> the jax.lax.DotAlgorithmPreset name every training matmul uses (None: platform
# default; "bfloat16_emulated": float32 matmuls whose operands are rounded to bfloat16 first, mamp_jax.emulate,
# so a CPU shows the accuracy of "bfloat16", which the CPU backend itself ignores).
MATMUL_ALGORITHMS: dict[str, str | None] = {"default": None, "float32": "F32_F32_F32",
                                            "tensorfloat32": "TF32_TF32_F32", "bfloat16": "BF16_BF16_F32",
                                            "bfloat16_emulated": None}
# ExecConfig.activation_dtype values (the dtype the networks' layers compute in during training).
ACTIVATION_DTYPES = ("float32", "bfloat16", "bfloat16_hidden", "float16", "float16_hidden")
# ExecConfig.remat values (what the CONDOR-family rollouts keep of each step for the backward pass).
REMAT_MODES = ("off", "step", "dots", "bfloat16")


@dataclasses.dataclass(frozen=True)
class OptimConfig(ConfigPart):
    """The optimisation: batches, AdamW, the iteration count and chunks (:mod:`mamp_jax.trainer`)."""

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

    def problems(self) -> list[str]:
        problems = at_least(self, ("batch_size", "iterations", "chunk"), 1) + at_least(self, ("window",), 2)
        problems += positive(self, ("learning_rate",)) + at_least(self, ("weight_decay",), 0)
        if not 0.0 <= self.lr_final_fraction <= 1.0:
            problems.append(f"lr_final_fraction={self.lr_final_fraction} (must be in [0, 1]; 1 keeps it constant)")
        if self.grad_clip < 0 or self.checkpoint_every < 0:
            problems.append(f"grad_clip={self.grad_clip}, checkpoint_every={self.checkpoint_every} (must be >= 0)")
        return problems


@dataclasses.dataclass(frozen=True)
class ExecConfig(ConfigPart):
    """How training executes: options that change its speed and memory, not the function it trains (up to
    rounding). ``"auto"`` choices are resolved for a backend and a model count by
    :func:`mamp_jax.execution.resolve`."""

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
    # passes) and on CPUs (not timed there): mamp_jax.training.uses_lean_norm_gelu, benchmarks/RESULTS.md.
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
    # by side in one loop body (mamp_jax.training.chunk_program): independent, smaller kernel chains that a GPU's
    # CUDA graph with concurrent regions may overlap. The same models; 1: one vmapped group (2 and 4 groups
    # are measured slower on a GPU: each smaller kernel costs about as much as the whole batch's;
    # benchmarks/RESULTS.md).
    run_groups: int = 1

    def resolve(self, backend: str | None = None, runs: int = 1, method: str = "condor"):
        """These options for ``runs`` models per device of ``method`` on ``backend`` (``None``: JAX's default):
        the :class:`mamp_jax.execution.Execution` a trainer is built with."""
        from .config import preset  # the joined config imports this module
        from .execution import resolve

        return resolve(preset("condor", method).replace(**dataclasses.asdict(self)), backend, runs)

    def problems(self) -> list[str]:
        problems = []
        for name, valid in (("defer_weight_grads", ("auto", "on", "off")), ("lean_norm_gelu", ("auto", "on", "off")),
                            ("matmul_precision", tuple(MATMUL_ALGORITHMS)), ("activation_dtype", ACTIVATION_DTYPES),
                            ("remat", REMAT_MODES)):
            problems += one_of(self, name, valid)
        if problems:
            return problems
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
        problems += at_least(self, ("run_groups", "align_layers", "loss_scale_period"), 1)
        if not 0.0 <= self.activation_dtype_until <= 1.0:
            problems.append(f"activation_dtype_until={self.activation_dtype_until} (must be in [0, 1])")
        return problems


@dataclasses.dataclass(frozen=True)
class SelectionConfig(ConfigPart):
    """Checkpoint selection during training (:mod:`mamp_jax.selection`)."""

    # Checkpoint selection (CONDOR's protocol): every select_every iterations score the model on a
    # select_grid^dim grid (select_steps Euler steps) and on the demos; keep the best. 0 = keep the last.
    select_every: int = 1000
    select_grid: int = 16
    select_steps: int = 2000
    select_points: int = 100
    # With several goals, selection also counts the demonstrations whose reproduction is not held at its own
    # goal select_steps steps later (mamp_jax.selection); False: the grid and the errors only.
    select_held: bool = True

    def problems(self) -> list[str]:
        if self.select_every < 0 or self.select_grid < 1 or self.select_steps < 0 or self.select_points < 2:
            return ["select_every >= 0, select_grid >= 1, select_steps >= 0, select_points >= 2 required"]
        return []


@dataclasses.dataclass(frozen=True)
class DataConfig(ConfigPart):
    """How demonstrations are prepared (:mod:`mamp_jax.data.preprocess`)."""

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

    def problems(self) -> list[str]:
        problems = at_least(self, ("n_goals",), 1) + at_least(self, ("workspace_margin",), 0)
        if self.resample < 0 or self.smoothing < 0 or self.max_points < 0:
            problems.append("resample, max_points and smoothing must be >= 0")
        if self.resample == 1:
            problems.append("resample=1 (0 keeps the recorded points, else at least 2 points)")
        return problems


@dataclasses.dataclass(frozen=True)
class EvalConfig(ConfigPart):
    """The evaluation grid and the spurious-attractor threshold (:mod:`mamp_jax.metrics`)."""

    grid: int = 100
    grid_steps: int = 500
    grid_batch: int = 16_384
    # The spurious-attractor threshold (mamp_jax.metrics.threshold): an absolute distance in data units when
    # > 0, else threshold_pct % of the workspace diagonal (the same in any unit). CONDOR's 2 mm on LASA is
    # 2.2-2.9 % of its shapes' diagonals, so 2 % is at least as strict on every one of them.
    threshold: float = 0.0
    threshold_pct: float = 2.0
    # Contours only (mamp_jax.methods.continuous_evaluation): a contour sample is covered when a grid end (at
    # convergence) lies within coverage_fraction of the contour's size (its bounding-box diagonal);
    # hold_steps: how long states placed on the contour are rolled out to measure how far they drift;
    # converge_steps: the most steps in all the grid is rolled out for, until every end moves less than
    # threshold / 1000 in a step (the Chamfer distance and the coverage at convergence); converge_batch: ends
    # rolled on together, each batch until its slowest end stops (small on a CPU, where a few slow ends would
    # otherwise hold the whole grid; the whole grid on an accelerator, which steps it at the cost of one).
    coverage_fraction: float = 0.02
    hold_steps: int = 1000
    converge_steps: int = 5000
    converge_batch: int = 16_384

    def problems(self) -> list[str]:
        problems = at_least(self, ("grid", "grid_batch", "converge_batch"), 1) + at_least(self, ("grid_steps",), 0)
        problems += positive(self, ("coverage_fraction",)) + at_least(self, ("hold_steps", "converge_steps"), 0)
        if self.threshold < 0:
            problems.append(f"threshold={self.threshold} (must be >= 0)")
        problems += positive(self, ("threshold_pct",))
        if self.threshold_pct > 100:
            problems.append(f"threshold_pct={self.threshold_pct} (a percentage of the workspace diagonal, <= 100)")
        return problems

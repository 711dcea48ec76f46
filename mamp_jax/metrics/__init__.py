"""Evaluation metrics for reproduced motions and for the stability of the learned goals."""

from .contour import chamfer_mean as chamfer_mean
from .contour import chamfer_squared as chamfer_squared
from .contour import nearest_distances as nearest_distances
from .curves import chamfer as chamfer
from .curves import curve_metrics as curve_metrics
from .curves import dtw as dtw
from .curves import dtw_batch as dtw_batch
from .curves import frechet as frechet
from .curves import frechet_batch as frechet_batch
from .curves import rmse as rmse
from .curves import rmse_batch as rmse_batch
from .latent import LatentAttractors as LatentAttractors
from .latent import latent_attractors as latent_attractors
from .latent import model_latent_attractors as model_latent_attractors
from .stability import GoalLinearization as GoalLinearization
from .stability import GoalStability as GoalStability
from .stability import classify as classify_goals
from .stability import goal_linearization as goal_linearization
from .stability import goal_stability as goal_stability

__all__ = [
    "GoalLinearization",
    "GoalStability",
    "LatentAttractors",
    "chamfer",
    "chamfer_mean",
    "chamfer_squared",
    "classify_goals",
    "curve_metrics",
    "dtw",
    "dtw_batch",
    "frechet",
    "frechet_batch",
    "goal_linearization",
    "goal_stability",
    "latent_attractors",
    "model_latent_attractors",
    "nearest_distances",
    "rmse",
    "rmse_batch",
]

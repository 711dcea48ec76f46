"""Evaluation metrics for reproduced motions."""

from .curves import chamfer as chamfer
from .curves import curve_metrics as curve_metrics
from .curves import dtw as dtw
from .curves import dtw_batch as dtw_batch
from .curves import frechet as frechet
from .curves import frechet_batch as frechet_batch
from .curves import rmse as rmse
from .curves import rmse_batch as rmse_batch

__all__ = [
    "chamfer",
    "curve_metrics",
    "dtw",
    "dtw_batch",
    "frechet",
    "frechet_batch",
    "rmse",
    "rmse_batch",
]

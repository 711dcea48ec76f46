"""Demonstration data: loaders (LASA, files, synthetic), preprocessing and the :class:`Dataset` container."""

from .files import SUPPORTED_SUFFIXES as SUPPORTED_SUFFIXES
from .files import load_files as load_files
from .lasa import LASA_NAMES as LASA_NAMES
from .lasa import load_lasa as load_lasa
from .preprocess import imitation_windows as imitation_windows
from .preprocess import kmeans_goals as kmeans_goals
from .preprocess import pad_edge as pad_edge
from .preprocess import prepare as prepare
from .preprocess import resample_arclength as resample_arclength
from .preprocess import smooth_spline as smooth_spline
from .preprocess import validate_demo as validate_demo
from .preprocess import validate_demos as validate_demos
from .preprocess import workspace_bounds as workspace_bounds
from .spec import SPEC_FORMS as SPEC_FORMS
from .spec import load_spec as load_spec
from .synthetic import SYNTHETIC_NAMES as SYNTHETIC_NAMES
from .synthetic import make_synthetic as make_synthetic
from .synthetic import synthetic_goals as synthetic_goals
from .synthetic import synthetic_n_goals as synthetic_n_goals
from .types import Dataset as Dataset
from .types import denormalize as denormalize
from .types import denormalize_displacement as denormalize_displacement
from .types import normalize as normalize

__all__ = [
    "Dataset",
    "LASA_NAMES",
    "SPEC_FORMS",
    "SUPPORTED_SUFFIXES",
    "SYNTHETIC_NAMES",
    "denormalize",
    "denormalize_displacement",
    "imitation_windows",
    "kmeans_goals",
    "load_files",
    "load_lasa",
    "load_spec",
    "make_synthetic",
    "normalize",
    "pad_edge",
    "prepare",
    "resample_arclength",
    "smooth_spline",
    "synthetic_goals",
    "synthetic_n_goals",
    "validate_demo",
    "validate_demos",
    "workspace_bounds",
]

"""Demonstration data: loaders (LASA, files, synthetic), preprocessing and the :class:`Dataset` container;
closed goal curves (:class:`Contour`) from images and analytic shapes (``shapes``, OpenCV imported lazily)."""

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
from .shapes import BUILTIN_IMAGE_NAMES as BUILTIN_IMAGE_NAMES
from .shapes import CONTOUR_SPEC_FORMS as CONTOUR_SPEC_FORMS
from .shapes import SHAPE_NAMES as SHAPE_NAMES
from .shapes import analytic_contour as analytic_contour
from .shapes import assign_theta as assign_theta
from .shapes import builtin_image as builtin_image
from .shapes import builtin_names as builtin_names
from .shapes import contour_data_units as contour_data_units
from .shapes import contour_from_image as contour_from_image
from .shapes import contour_from_points as contour_from_points
from .shapes import load_contour_spec as load_contour_spec
from .shapes import order_contour as order_contour
from .shapes import resample_closed as resample_closed
from .shapes import write_builtin_images as write_builtin_images
from .spec import SPEC_FORMS as SPEC_FORMS
from .spec import load_spec as load_spec
from .synthetic import SYNTHETIC_NAMES as SYNTHETIC_NAMES
from .synthetic import make_synthetic as make_synthetic
from .synthetic import synthetic_goals as synthetic_goals
from .synthetic import synthetic_n_goals as synthetic_n_goals
from .types import Contour as Contour
from .types import Dataset as Dataset
from .types import denormalize as denormalize
from .types import denormalize_displacement as denormalize_displacement
from .types import normalize as normalize

__all__ = [
    "BUILTIN_IMAGE_NAMES",
    "CONTOUR_SPEC_FORMS",
    "Contour",
    "Dataset",
    "LASA_NAMES",
    "SHAPE_NAMES",
    "SPEC_FORMS",
    "SUPPORTED_SUFFIXES",
    "SYNTHETIC_NAMES",
    "analytic_contour",
    "assign_theta",
    "builtin_image",
    "builtin_names",
    "contour_data_units",
    "contour_from_image",
    "contour_from_points",
    "denormalize",
    "denormalize_displacement",
    "imitation_windows",
    "kmeans_goals",
    "load_contour_spec",
    "load_files",
    "load_lasa",
    "load_spec",
    "make_synthetic",
    "normalize",
    "order_contour",
    "pad_edge",
    "prepare",
    "resample_arclength",
    "resample_closed",
    "smooth_spline",
    "synthetic_goals",
    "synthetic_n_goals",
    "validate_demo",
    "validate_demos",
    "workspace_bounds",
    "write_builtin_images",
]

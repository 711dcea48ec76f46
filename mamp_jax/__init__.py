"""mamp_jax: multistable motion primitives from demonstration, in JAX.

A model is an encoder psi, a decoder phi and a designed latent dynamical system; everything is a
pure function of arrays, so it composes with ``jax.jit``, ``jax.vmap`` and ``jax.grad``.
"""

__version__ = "0.1.0"

from .checkpoint import load_run as load_run
from .checkpoint import save_run as save_run
from .compile_cache import use_compilation_cache as use_compilation_cache
from .config import PRESETS as PRESETS
from .config import Config as Config
from .config import preset as preset
from .data import Contour as Contour
from .data import Dataset as Dataset
from .data import load_contour_spec as load_contour_spec
from .data import load_spec as load_spec
from .data import prepare as prepare
from .data.contour_data import ContinuousData as ContinuousData
from .data.contour_data import continuous_data as continuous_data
from .evaluate import evaluate as evaluate
from .evaluate import summarize as summarize
from .methods.continuous_evaluation import evaluate_contour as evaluate_contour
from .methods.continuous_evaluation import summarize_contour as summarize_contour
from .model import Model as Model
from .model import Params as Params
from .model import Stats as Stats
from .model import make_model as make_model
from .rollout import rollout as rollout
from .train import fit as fit
from .train import make_train as make_train
from .train import make_trainer as make_trainer
from .train import seed_keys as seed_keys
from .xla_options import use_gpu_defaults as use_gpu_defaults

__all__ = [
    "Config", "ContinuousData", "Contour", "Dataset", "Model", "PRESETS", "Params", "Stats", "continuous_data",
    "evaluate", "evaluate_contour", "fit", "load_contour_spec", "load_run", "load_spec", "make_model",
    "make_train", "make_trainer", "prepare", "preset", "rollout", "save_run", "seed_keys", "summarize",
    "summarize_contour", "use_compilation_cache", "use_gpu_defaults",
]

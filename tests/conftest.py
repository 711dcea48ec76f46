import os

import numpy as np
import pytest

os.environ.setdefault("MENAGERIE_ROOT", os.path.join(os.path.dirname(__file__), "..", "..", "shared", "menagerie"))


@pytest.fixture(scope="session")
def tiny_config():
    from mamp_jax.config import preset

    return preset("tiny").replace(iterations=60, chunk=30)


@pytest.fixture(scope="session")
def two_goal_data(tiny_config):
    """Synthetic two-goal demonstrations, preprocessed (normalised) for training."""
    from mamp_jax.pipeline import prepare_spec

    return prepare_spec("synthetic:two_goals?n_points=60", tiny_config)


@pytest.fixture
def rng():
    return np.random.default_rng(0)

"""Everything here is slow: whole trainings, experiment scripts, the MJX robot and multi-device runs. The default
run (``-m 'not slow'``) skips this folder; ``python -m pytest -m slow`` runs it."""

import pathlib

import pytest

HERE = pathlib.Path(__file__).parent


def pytest_collection_modifyitems(config, items):
    for item in items:
        if HERE in pathlib.Path(item.fspath).parents:
            item.add_marker(pytest.mark.slow)

"""The core installs light: ``import mamp_jax`` and ``mamp train`` work without the optional stacks
(mujoco, OpenCV, Optuna), and a feature that needs one says which extra to install, in one line."""

import subprocess
import sys

import pytest

from mamp_jax.extras import EXTRAS, MissingExtra, require

OPTIONAL = ("mujoco", "mujoco_menagerie", "cv2", "optuna")
BLOCK = f"""
import importlib.abc, sys
class _Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name.split(".")[0] in {OPTIONAL!r}:
            raise ImportError("No module named " + repr(name) + " (blocked by the test)")
sys.meta_path.insert(0, _Block())
"""


def _python(code: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", BLOCK + code, *args], capture_output=True, text=True, timeout=600)


def test_import_mamp_jax_loads_no_optional_stack():
    proc = _python("import mamp_jax, mamp_jax.cli, mamp_jax.pipeline, mamp_jax.data, mamp_jax.web.api\n"
                   f"print(sorted(m for m in sys.modules if m.split('.')[0] in {OPTIONAL!r}))")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == "[]"


@pytest.mark.slow
def test_train_runs_without_the_optional_stacks(tmp_path):
    proc = _python("from mamp_jax.cli import main; sys.exit(main(sys.argv[1:]))", "train", "--preset", "tiny",
                   "--iterations", "2", "--no-progress", "--out", str(tmp_path / "run"), "--set", "chunk=2", "grid=4",
                   "grid_steps=2", "select_every=0")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / "run" / "metrics.json").is_file()


@pytest.mark.parametrize("argv, extra", [
    (["simulate", "--run", "RUN"], "robot"),
    (["robot-demos", "--out", "OUT"], "robot"),
    (["tune", "--trials", "1"], "tune"),
    (["train", "--method", "continuous", "--data", "image:builtin/star", "--preset", "tiny"], "image"),
])
def test_a_feature_without_its_extra_is_one_line_naming_the_install(argv, extra, tmp_path):
    argv = [a.replace("RUN", str(tmp_path)).replace("OUT", str(tmp_path / "out")) for a in argv]
    proc = _python("from mamp_jax.cli import main; sys.exit(main(sys.argv[1:]))", *argv)
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = [line for line in proc.stderr.strip().splitlines() if not line.endswith("...")]  # progress phases
    assert len(lines) == 1 and lines[0].startswith(f"mamp {argv[0]}: error: "), lines
    assert f"pip install 'mamp_jax[{extra}]'" in lines[0]
    assert not (tmp_path / "out").exists()


def test_require_passes_where_the_extra_is_installed_and_names_a_missing_module(monkeypatch):
    for extra in EXTRAS:
        require(extra, "this test")  # the test extra pulls every optional stack
    monkeypatch.setitem(EXTRAS, "_absent", ("mamp_jax_no_such_module",))
    with pytest.raises(MissingExtra, match=r"a feature needs mamp_jax_no_such_module .*\[_absent\]"):
        require("_absent", "a feature")

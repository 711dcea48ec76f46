"""The README's promises: two Quickstart commands, .ci/run runs the second verbatim, the API example runs."""

import re
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text()


def _section(title):
    match = re.search(rf"^## {title}\n(.*?)(?=^## )", README, re.S | re.M)
    assert match, f"README has no '## {title}' section"
    return match.group(1)


def test_quickstart_has_exactly_two_commands_and_ci_runs_the_test_one():
    block = re.search(r"```bash\n(.*?)```", _section("Quickstart"), re.S).group(1)
    commands = [line for line in block.splitlines() if line.strip()]
    assert len(commands) == 2
    assert "mamp train" in commands[0] and "pytest" in commands[1]
    ci = (ROOT / ".ci" / "run").read_text()
    assert commands[1] in ci.splitlines()


def test_python_api_example_runs():
    blocks = re.findall(r"```python\n(.*?)```", _section("Python API"), re.S)
    code = next(block for block in blocks if "mj.make_train(" in block)  # the training one (test_policy: the other)
    code = code.replace('mj.preset("quick", "multi_condor")',
                        'mj.preset("tiny", "multi_condor").replace(iterations=20, chunk=10)')
    namespace = {}
    exec(compile(code, "README.md", "exec"), namespace)
    x_next = np.asarray(namespace["x_next"])
    assert x_next.shape == (1, 2) and np.all(np.isfinite(x_next))
    assert not np.allclose(x_next, [[20.0, 70.0]])  # the field moved the state

"""``--version`` on every command and ``__version__`` in every package give the version pyproject.toml declares."""
import importlib
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

DECLARED = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())["project"]["version"]


@pytest.mark.parametrize("package", ["calibkit", "converters", "fusion", "eval"])
def test_package_version(package):
    assert importlib.import_module(package).__version__ == DECLARED


@pytest.mark.parametrize("prog,module", [("calibkit", "calibkit.cli"), ("convertkit", "converters.cli"),
                                         ("fusionkit", "fusion.cli"), ("evalkit", "eval.cli")])
def test_command_version(prog, module):
    done = subprocess.run([sys.executable, "-c", f"import sys, {module} as m; sys.argv[0] = {prog!r}; m.main()",
                           "--version"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == f"{prog} {DECLARED}"

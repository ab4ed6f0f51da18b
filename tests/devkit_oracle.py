"""Run code in the nuScenes-devkit oracle environment (``.venv-oracle``, numpy<2, nuscenes-devkit 1.2.0).

The devkit is never imported by the project's packages: tests hand it JSON through a subprocess.  A test folder
makes this file importable with a conftest.py that appends the ``tests`` folder to ``sys.path`` (see
tests/eval/conftest.py); then::

    from devkit_oracle import run_oracle
    output = run_oracle(Path(__file__).parent / "oracle" / "my_script.py", payload)

The script is run as ``python SCRIPT INPUT.json OUTPUT.json``; it reads the payload from INPUT.json and writes its
answer to OUTPUT.json (Python's json module on both sides, so NaN and Infinity survive the round trip).  A missing
oracle environment is a test failure, never a skip: ``make test`` creates it.
"""
from __future__ import annotations

import json
import os
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
ORACLE_PYTHON = Path(os.environ.get("DEVKIT_ORACLE_PYTHON", REPO_ROOT / ".venv-oracle" / "bin" / "python"))


def oracle_python() -> Path:
    """Path of the oracle interpreter; fails the calling test when it is missing or lacks the devkit."""
    if not ORACLE_PYTHON.exists():
        pytest.fail(f"nuScenes-devkit oracle environment not found at {ORACLE_PYTHON}; `make test` creates it "
                    "(a venv with numpy<2 and nuscenes-devkit==1.2.0)", pytrace=False)
    return ORACLE_PYTHON


def run_oracle(script: str | Path, payload: Any, timeout_s: float = 600.0) -> Any:
    """Run ``script`` in the oracle environment with ``payload`` and return the JSON it writes."""
    python = oracle_python()
    with tempfile.TemporaryDirectory(prefix="devkit-oracle-") as folder:
        source, answer = Path(folder) / "input.json", Path(folder) / "output.json"
        source.write_text(json.dumps(payload), encoding="utf-8")
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
        env["MPLBACKEND"] = "Agg"
        completed = subprocess.run([str(python), str(script), str(source), str(answer)], capture_output=True,
                                   text=True, timeout=timeout_s, env=env, cwd=folder)
        if completed.returncode != 0:
            if "No module named 'nuscenes'" in completed.stderr:
                pytest.fail(f"{python} cannot import nuscenes; `make test` creates the oracle environment",
                            pytrace=False)
            pytest.fail(f"oracle script {Path(script).name} failed (exit {completed.returncode}):\n"
                        f"{completed.stderr[-4000:]}", pytrace=False)
        return json.loads(answer.read_text(encoding="utf-8"))

"""Make tests/devkit_oracle.py importable as ``devkit_oracle`` for the eval tests."""
import sys
from pathlib import Path

TESTS_DIR = str(Path(__file__).resolve().parents[1])
if TESTS_DIR not in sys.path:
    sys.path.append(TESTS_DIR)

"""Package dependencies run one way: calibkit (cameras, calibration, store rules) <- converters, eval <- fusion.

Read from every import statement of every module (``ast``, function-level imports included). Two known exceptions
remain, each named here: calibkit's ``synth-board`` / ``synth-lidar-board`` commands call the simulator in
``converters.synth``, and ``make demo``'s orchestrator in ``fusion/demo.py`` runs ``convertkit``.
"""
import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("calibkit", "converters", "eval", "fusion")
ALLOWED = {"calibkit": set(), "converters": {"calibkit"}, "eval": {"calibkit"}, "fusion": {"calibkit", "eval"}}
KNOWN_EXCEPTIONS = {("calibkit/cli.py", "converters"), ("fusion/demo.py", "converters")}


def imported_packages(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names & set(PACKAGES)


def test_dependencies_run_one_way():
    found = set()
    for package in PACKAGES:
        for path in sorted((REPO / package).rglob("*.py")):
            for other in imported_packages(path) - {package}:
                found.add((path.relative_to(REPO).as_posix(), other, other in ALLOWED[package]))
    violations = {(module, other) for module, other, allowed in found if not allowed}
    assert violations == KNOWN_EXCEPTIONS, sorted(violations ^ KNOWN_EXCEPTIONS)

"""The package's layers: no module imports from a layer above its own, not even lazily."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "halfcar_tune"
LAYERS = {"model": 0, "compute": 1, "study": 2, "output": 3, "cli": 4}
"""Bottom up: model (vehicle, road) -> computation -> orchestration -> output -> the CLI."""


def _layer(path: Path) -> int | None:
    part = path.relative_to(PACKAGE).parts[0].removesuffix(".py")
    return LAYERS.get(part)


def _imported_layers(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        for name in names:
            parts = name.split(".")
            if parts[0] == "halfcar_tune" and len(parts) > 1 and parts[1] in LAYERS:
                found.add(parts[1])
    return found


def test_no_module_imports_upward() -> None:
    upward = []
    for path in sorted(PACKAGE.rglob("*.py")):
        own = _layer(path)
        if own is None:
            continue
        upward += [f"{path.relative_to(PACKAGE)} imports {name}"
                   for name in _imported_layers(path) if LAYERS[name] > own]
    assert upward == []


def test_the_checker_sees_an_upward_import(tmp_path: Path) -> None:
    probe = tmp_path / "probe.py"
    probe.write_text("def f():\n    from halfcar_tune.compute.augmented import VARIABLES\n")
    assert _imported_layers(probe) == {"compute"}

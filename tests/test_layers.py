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


def _imported(path: Path, prefix: tuple[str, ...], names: dict[str, int]) -> set[str]:
    """The parts after ``prefix`` of the modules ``path`` imports that are in ``names``."""
    found = set()
    n = len(prefix)
    for node in ast.walk(ast.parse(path.read_text())):
        modules = []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            modules = [node.module]
        elif isinstance(node, ast.Import):
            modules = [a.name for a in node.names]
        for name in modules:
            parts = tuple(name.split("."))
            if parts[:n] == prefix and len(parts) > n and parts[n] in names:
                found.add(parts[n])
    return found


def _imported_layers(path: Path) -> set[str]:
    return _imported(path, ("halfcar_tune",), LAYERS)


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


ROOMS = {"problem": 0, "store": 1, "verification": 2, "tables": 3, "yardsticks": 4,
         "engine": 5, "views": 6}
"""Inside ``study``, bottom up: the problem, where studies live, the time-domain check, the
tables, the yardsticks, the search engine, the views the output layer reads."""
STUDY = PACKAGE / "study"


def _imported_rooms(path: Path) -> set[str]:
    return _imported(path, ("halfcar_tune", "study"), ROOMS)


def test_no_room_of_study_imports_upward() -> None:
    """Issue 27: every sub-package of ``study`` imports only the rooms below it (lazily
    neither), so that each can be read and changed with the ones below alone."""
    assert {p.name for p in STUDY.iterdir() if p.is_dir() and p.name != "__pycache__"} \
        == set(ROOMS)
    upward = []
    for path in sorted(STUDY.rglob("*.py")):
        rel = path.relative_to(STUDY).parts
        if len(rel) < 2:
            continue
        own = ROOMS[rel[0]]
        upward += [f"study/{'/'.join(rel)} imports {name}"
                   for name in _imported_rooms(path) if ROOMS[name] > own]
    assert upward == []


def test_the_room_checker_sees_an_upward_import(tmp_path: Path) -> None:
    probe = tmp_path / "probe.py"
    probe.write_text("def f():\n    from halfcar_tune.study.engine.search import tune\n")
    assert _imported_rooms(probe) == {"engine"}

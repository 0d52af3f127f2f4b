"""``schedule.json``: the index of a speed-scheduled export (:mod:`halfcar_tune.model.schedule`).

A sampled LQG controller is designed for one speed; the car runs the controller of the table
speed nearest the speed it measures. ``controller`` writes the nominal controller's set in
its ``--out`` folder and each other table speed's set in ``speed-<v>/`` beside it; this file
says which folder holds which speed, the rule, and what the verification did and did not
run.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from halfcar_tune.model.schedule import SCHEDULE_STEP

__all__ = ["SCHEDULE_FORMAT", "SCHEDULE_NAME", "remove_schedule", "schedule_dict",
           "speed_folder", "write_schedule"]

SCHEDULE_FORMAT = "halfcar-tune-schedule/1"
SCHEDULE_NAME = "schedule.json"

RULE = ("run the controller of the table speed nearest the car's measured speed (a tie to the "
        "faster): nominal_speed + k * step")
VERIFIED = ("the verification's toleranced cars (speed 15-25 m/s among their tolerances) and "
            "the operating conditions each ran the controller of their table speed, from "
            "rest, for the whole run")
NOT_VERIFIED = ("a switch from one controller to another while driving: each controller has "
                "its own state, in its own balanced realisation (the states of two folders "
                "are not the same coordinates); the tool has not simulated a switch")


def speed_folder(speed: float) -> str:
    """The folder name of a table speed's set (``speed-15``, ``speed-20.5``) [m/s]."""
    return f"speed-{speed:g}"


def schedule_dict(nominal: float, speeds: Sequence[float]) -> dict[str, Any]:
    """The content of ``schedule.json`` for the table ``speeds`` [m/s] (the nominal's set is
    the folder itself, ``.``)."""
    return {
        "format": SCHEDULE_FORMAT, "rule": RULE, "nominal_speed": float(nominal),
        "step": SCHEDULE_STEP, "unit": "m/s",
        "speeds": [{"speed": float(v), "folder": "." if v == nominal else speed_folder(v)}
                   for v in speeds],
        "verified": VERIFIED, "not_verified": NOT_VERIFIED,
    }


def write_schedule(folder: Path, nominal: float, speeds: Sequence[float]) -> Path:
    """Write ``schedule.json`` into ``folder`` (through a temporary file; never through a
    symbolic link).

    Raises
    ------
    OutputError
        The file cannot be written, or it is a symbolic link or not a regular file.
    """
    from halfcar_tune.output.controller import check_target
    from halfcar_tune.output.files import write_atomic

    path = folder / SCHEDULE_NAME
    check_target(path)
    text = json.dumps(schedule_dict(nominal, speeds), indent=1) + "\n"
    return write_atomic(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


_FOLDER = re.compile(r"speed-[0-9][0-9.e+-]*")
"""What a table speed's folder is called (:func:`speed_folder`); an index naming anything else
is not followed."""


def remove_schedule(folder: Path) -> tuple[list[str], list[str]]:
    """Remove an earlier export's ``schedule.json`` from ``folder`` and the table speeds'
    folders it lists (they hold another design's controllers): ``(removed, left)``, the
    names removed and the folders left with a reason. A listed folder is removed only if it
    is a real folder (not a symbolic link) named like :func:`speed_folder`'s, directly in
    ``folder``, holding nothing but an export's files; an index that is not this tool's is
    removed without following it.

    Raises
    ------
    OutputError
        The index is a symbolic link or not a regular file (left alone), or cannot be
        removed.
    """
    from halfcar_tune.errors import OutputError
    from halfcar_tune.output.controller import NAMES, check_target

    path = folder / SCHEDULE_NAME
    check_target(path)
    if not path.exists():
        return [], []
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        data = None
    names: list[str] = []
    if isinstance(data, dict) and data.get("format") == SCHEDULE_FORMAT and isinstance(
            data.get("speeds"), list):
        names = [e["folder"] for e in data["speeds"] if isinstance(e, dict)
                 and isinstance(e.get("folder"), str) and _FOLDER.fullmatch(e["folder"])]
    removed, left = [], []
    for name in names:
        sub = folder / name
        if sub.is_symlink() or not sub.is_dir():
            if sub.is_symlink():
                left.append(f"{name} (a symbolic link)")
            continue
        entries = list(sub.iterdir())
        if any(e.name not in NAMES or e.is_symlink() or not e.is_file() for e in entries):
            left.append(f"{name} (it holds other files)")
            continue
        try:
            for e in entries:
                e.unlink()
            sub.rmdir()
        except OSError as exc:
            raise OutputError(f"cannot remove the earlier {sub}: {exc.strerror or exc}"
                              ) from None
        removed.append(f"{name}/")
    try:
        path.unlink()
    except OSError as exc:
        raise OutputError(f"cannot remove the earlier {path}: {exc.strerror or exc}") from None
    return [*removed, SCHEDULE_NAME], left

"""Where outputs go: a study's default report folder, derived safely from its name."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

__all__ = ["REPORTS_DIR", "report_folder", "safe_folder_name"]

REPORTS_DIR = Path("reports")
"""Default parent of every study's report folder (relative to the working directory)."""

_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")
MAX_LENGTH = 100
"""Longer names are cut (file systems allow 255 bytes a name) and tagged with their hash."""


def safe_folder_name(name: str) -> str:
    """``name`` as a single folder name that stays inside its parent.

    A name of letters, digits, ``.``, ``_`` and ``-`` not starting with a dot is kept as it
    is (up to 100 characters); any other name (``../x``, ``/abs/path``, a newline, a long
    name) has every other run of characters replaced by ``_``, leading dots removed, is cut to
    80 characters, and gets 8 hex digits of its SHA-256 appended, so that two different names
    never share a folder.
    """
    cleaned = _UNSAFE.sub("_", name).lstrip("._")
    if cleaned == name and cleaned and len(name) <= MAX_LENGTH:
        return name
    tag = hashlib.sha256(name.encode("utf-8", "surrogatepass")).hexdigest()[:8]
    return f"{cleaned[:80]}-{tag}" if cleaned else f"study-{tag}"


def report_folder(study_name: str, out: str | None = None) -> Path:
    """``out`` if given (the user's explicit choice), else ``reports/<safe study name>``."""
    return Path(out) if out else REPORTS_DIR / safe_folder_name(study_name)

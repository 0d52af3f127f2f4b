"""The toolchain is locked: the venv the suite runs in holds exactly the versions of uv.lock.

`make run` and `make test` install with ``uv sync --locked`` from ``uv.lock``; these tests check
the result independently of uv (the installed distributions against the lock file read as TOML)
and that the lock still answers ``pyproject.toml``'s ranges.
"""

from __future__ import annotations

import importlib.metadata
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from packaging.markers import Marker
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from tests.helpers import ROOT

LOCK = tomllib.loads((ROOT / "uv.lock").read_text(encoding="utf-8"))
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def _locked() -> dict[str, str]:
    """Locked version of every registry package whose resolution markers admit this
    interpreter (a package locked twice for different Pythons appears with this one's)."""
    out: dict[str, str] = {}
    for pkg in LOCK["package"]:
        if "registry" not in pkg.get("source", {}):
            continue
        markers = pkg.get("resolution-markers")
        if markers and not any(Marker(m).evaluate() for m in markers):
            continue
        out[canonicalize_name(pkg["name"])] = pkg["version"]
    return out


def _installed() -> dict[str, str]:
    return {canonicalize_name(d.metadata["Name"]): d.version
            for d in importlib.metadata.distributions()}


def test_every_installed_locked_package_has_its_locked_version() -> None:
    locked, installed = _locked(), _installed()
    wrong = {name: (installed[name], version) for name, version in locked.items()
             if name in installed and installed[name] != version}
    assert not wrong, f"installed != locked (installed, locked): {wrong}"


def test_the_runtime_and_dev_requirements_are_all_installed_from_the_lock() -> None:
    """Every requirement of the project and of its dev extra (what `make test` installs)
    is present, at its locked version, and inside pyproject.toml's range."""
    locked, installed = _locked(), _installed()
    reqs = [*PYPROJECT["project"]["dependencies"],
            *PYPROJECT["project"]["optional-dependencies"]["dev"]]
    for req in map(Requirement, reqs):
        name = canonicalize_name(req.name)
        assert name in locked, f"{req.name} is not in uv.lock"
        assert installed.get(name) == locked[name], (req.name, installed.get(name))
        assert req.specifier.contains(locked[name], prereleases=True), (req, locked[name])


def test_every_locked_wheel_carries_a_hash() -> None:
    for pkg in LOCK["package"]:
        for art in [*pkg.get("wheels", []), *([pkg["sdist"]] if "sdist" in pkg else [])]:
            assert re.fullmatch(r"sha256:[0-9a-f]{64}", art["hash"]), (pkg["name"], art)


def test_the_lock_covers_python_3_11_and_3_12_on_linux_with_one_version_each() -> None:
    for python in ("3.11", "3.12"):
        env = {"python_version": python, "python_full_version": f"{python}.0",
               "sys_platform": "linux", "platform_machine": "x86_64"}
        seen: dict[str, str] = {}
        for pkg in LOCK["package"]:
            markers = pkg.get("resolution-markers")
            if "registry" not in pkg.get("source", {}) or (
                    markers and not any(Marker(m).evaluate(env) for m in markers)):
                continue
            assert pkg["name"] not in seen, (python, pkg["name"])
            seen[pkg["name"]] = pkg["version"]
        for name in ("numpy", "scipy", "optuna", "mypy", "ruff"):
            assert name in seen, (python, name)
    for name in ("numpy", "scipy"):  # fork-strategy "fewest": the same numbers on both
        assert len([p for p in LOCK["package"] if p["name"] == name]) == 1, name


def test_the_bootstrap_pins_uv_with_hashes() -> None:
    text = (ROOT / "requirements" / "bootstrap.txt").read_text(encoding="utf-8")
    (pin,) = re.findall(r"^uv==(\S+)", text, flags=re.M)
    assert len(re.findall(r"--hash=sha256:[0-9a-f]{64}", text)) >= 2
    uv = Path(sys.executable).with_name("uv")
    if uv.exists():  # the venv `make` built; elsewhere (an own environment) nothing to compare
        out = subprocess.run([str(uv), "--version"], capture_output=True, text=True,
                             timeout=60, check=True).stdout
        assert out.split()[1] == pin


def test_uv_lock_still_answers_pyproject() -> None:
    """``uv lock --check``: the lock is what pyproject.toml's ranges resolve to (the Makefile's
    ``--locked`` refuses it otherwise). Offline: it must not need a resolution to say so."""
    uv = Path(sys.executable).with_name("uv")
    exe = str(uv) if uv.exists() else shutil.which("uv")
    if exe is None:
        pytest.skip("no uv beside this interpreter nor on PATH (make test installs one)")
    env = {**os.environ, "UV_PYTHON_DOWNLOADS": "never"}
    done = subprocess.run([exe, "lock", "--check", "--offline"], cwd=ROOT, capture_output=True,
                          text=True, timeout=120, env=env)
    assert done.returncode == 0, done.stderr

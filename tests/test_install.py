"""A non-editable install: the wheel, in a fresh venv, run from an empty folder.

The package must carry everything it reads (the bundled scenarios are package data) and write
only below the working directory (``studies/``, ``reports/``), never beside its own files.
"""

from __future__ import annotations

import importlib.metadata
import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
from pathlib import Path

import pytest

import halfcar_tune
from tests.helpers import ROOT

pytestmark = pytest.mark.slow


def _build_backend_installed() -> bool:
    """Whether this interpreter has the build requirements of ``pyproject.toml``, so that the
    wheel builds without fetching them (``--no-build-isolation``)."""
    from packaging.requirements import Requirement

    data = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    for req in map(Requirement, data["build-system"]["requires"]):
        try:
            version = importlib.metadata.version(req.name)
        except importlib.metadata.PackageNotFoundError:
            return False
        if not req.specifier.contains(version, prereleases=True):
            return False
    return True


# the checkout must not leak in through PYTHONPATH (the tests run with it); the bound cache
# goes to its default place, studies/ of the working directory
ENV = {k: v for k, v in os.environ.items()
       if not k.startswith("PYTHON") and k != "HALFCAR_BOUND_CACHE"}
ENV["HALFCAR_NO_BOUND"] = "1"  # the LMI bound takes 9 s; not what this test is about


def _build_wheel(tmp: Path) -> Path:
    """The wheel of a copy of the checkout (a build in place would leave build/ behind)."""
    src = tmp / "src"
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "build")
    shutil.copytree(ROOT / "halfcar_tune", src / "halfcar_tune", ignore=ignore)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    # without the build requirements here, pip fetches them from the package index
    isolation = ["--no-build-isolation"] if _build_backend_installed() else []
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", *isolation,
                    "-w", str(tmp / "dist"), str(src)], check=True, timeout=300, env=ENV)
    (wheel,) = (tmp / "dist").glob("halfcar_tune-*.whl")
    return wheel


def test_wheel_in_a_fresh_venv_from_an_empty_folder(tmp_path: Path) -> None:
    wheel = _build_wheel(tmp_path)
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True,
                   timeout=120, env=ENV)
    python = venv / "bin" / "python"
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--quiet",
                    "--no-deps", str(wheel)], check=True, timeout=300, env=ENV)
    # the dependencies come from this environment's site-packages, appended to the new venv's
    # path by a .pth file; a path line in a .pth is not itself scanned for .pth files, so the
    # editable finder of a development install there is never started
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; "
                                "print(sysconfig.get_paths()['purelib'])"], check=True,
                               capture_output=True, text=True, env=ENV).stdout.strip())
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")

    work = tmp_path / "empty"
    work.mkdir()
    env = ENV
    tool = str(venv / "bin" / "halfcar-tune")

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        r = subprocess.run([tool, *args], cwd=work, env=env, capture_output=True, text=True,
                           timeout=300)
        assert r.returncode == 0, (args, r.stdout, r.stderr)
        return r

    where = subprocess.run([str(python), "-c",
                            "import halfcar_tune; print(halfcar_tune.__file__)"],
                           cwd=work, env=env, capture_output=True, text=True, check=True)
    assert Path(where.stdout.strip()).is_relative_to(venv), where.stdout

    assert run("--version").stdout == f"halfcar-tune {halfcar_tune.__version__}\n"
    assert [ln.split()[0] for ln in run("scenarios").stdout.splitlines()] == [
        "paper", "paper-literal", "paper-robust", "paper-sensors", "paper-table2"]
    out = run("evaluate").stdout
    assert "scenario paper, method adm" in out and "xp1_acc" in out
    run("run", "--trials", "25", "--quiet", "--no-report")
    report = work / "reports" / "paper-adm-pareto"
    assert (work / "studies" / "halfcar.db").is_file()
    assert (report / "trials.csv").read_text().count("\n") == 26  # header and 25 trials
    assert (report / "pareto.csv").is_file()
    run("report", "--study-name", "paper-adm-pareto")
    assert (report / "report.html").stat().st_size > 10_000
    assert (report / "report.md").is_file()
    assert sorted(p.name for p in work.iterdir()) == ["reports", "studies"]
    # nothing written beside the installed package
    package = Path(where.stdout.strip()).parent
    assert not list(package.rglob("*.db")) and not list(package.rglob("bound-cache.json"))

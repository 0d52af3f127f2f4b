"""The study report: files, images, numbers, HTML in a browser, errors; the dashboard."""

from __future__ import annotations

import re
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pandas as pd
import pytest

from halfcar_tune.cli import main
from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.study.objectives import OBJECTIVES
from halfcar_tune.study.search import tune

PNGS = ["pareto.png", "history.png", "importance.png", "time_histories.png", "road_psd.png",
        "frequency_response.png"]


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("report")
    url = f"sqlite:///{root / 's.db'}"
    tune(20, storage=url, study_name="small")
    out = root / "out"
    assert main(["report", "--study-name", "small", "--storage", url, "--out", str(out)]) == 0
    return out


def test_report_holds_every_file(report: Path) -> None:
    for name in ["report.md", "report.html", "trials.csv", "pareto.csv", *PNGS]:
        assert (report / name).is_file(), name
        assert (report / name).stat().st_size > 1000, name


@pytest.mark.parametrize("name", PNGS)
def test_png_is_a_sensible_nonblank_image(report: Path, name: str) -> None:
    img = mpimg.imread(report / name)
    h, w = img.shape[:2]
    assert 300 <= h <= 3000 and 600 <= w <= 3000
    rgb = img[..., :3]
    assert rgb.std() > 0.05  # not a blank canvas
    assert np.mean(np.any(rgb < 0.9, axis=-1)) > 0.02  # something is drawn


def test_every_number_in_the_report_comes_from_the_csv(report: Path) -> None:
    md = (report / "report.md").read_text()
    trials = pd.read_csv(report / "trials.csv").set_index("number")
    rows = [ln for ln in md.splitlines() if ln.startswith("| ")]
    header = [c.strip() for c in rows[0].strip("|").split("|")]
    cols = {i: int(m.group(1)) for i, c in enumerate(header) if (m := re.search(r"#(\d+)", c))}
    assert len(cols) == 4  # best comfort, handling, force and the knee point
    checked = 0
    for ln in rows[1:]:
        cells = [c.strip() for c in ln.strip("|").split("|")]
        var = cells[0]
        for i, number in cols.items():
            value = float(cells[i].split()[0])
            expected = (trials.loc[number, f"x90_{var}"] if var in VARIABLES
                        else trials.loc[number, var])
            assert f"{value:.4g}" == f"{expected:.4g}", (var, number)
            if "(" in cells[i]:
                ratio = float(cells[i].split("(")[1].split(")")[0])
                limit = float(cells[2])
                assert f"{ratio:.2f}" == f"{expected / limit:.2f}"
            checked += 1
    assert checked == 4 * (len(VARIABLES) + len(OBJECTIVES))
    n_feasible = int(trials.feasible.sum())
    assert f"20 complete trials ({n_feasible} feasible)" in md


def _chromium() -> str | None:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe:
        return exe
    env = {"DEBIAN_FRONTEND": "noninteractive", "PATH": "/usr/sbin:/usr/bin:/sbin:/bin"}
    try:  # the test set-up installs Debian's chromium where it can
        subprocess.run(["apt-get", "update", "-qq"], check=True, capture_output=True,
                       timeout=600, env=env)
        subprocess.run(["apt-get", "install", "-y", "-qq", "chromium"], check=True,
                       capture_output=True, timeout=900, env=env)
    except (OSError, subprocess.SubprocessError):
        return None
    return shutil.which("chromium")


def test_html_renders_in_headless_chromium(report: Path, tmp_path: Path) -> None:
    exe = _chromium()
    if exe is None:
        pytest.skip("headless Chromium is not installed and 'apt-get install chromium' failed")
    shot = tmp_path / "shot.png"
    cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", f"--user-data-dir={tmp_path / 'profile'}",
           "--window-size=1400,2400", f"--screenshot={shot}",
           (report / "report.html").as_uri()]
    subprocess.run(cmd, capture_output=True, timeout=120)
    assert shot.is_file(), "Chromium wrote no screenshot"
    img = mpimg.imread(shot)[..., :3]
    assert img.std() > 0.05
    # the Pareto plot is on the page: its orange front points (tab:orange) are visible
    orange = (np.abs(img[..., 0] - 1.0) < 0.08) & (np.abs(img[..., 1] - 0.498) < 0.08) & (
        img[..., 2] < 0.15)
    assert orange.sum() > 50


def test_html_is_self_contained(report: Path) -> None:
    page = (report / "report.html").read_text()
    assert page.count("data:image/png;base64,") == len(PNGS)
    assert "http://" not in page and "https://" not in page
    # the x90 table is a real table: a header and one row per variable and objective
    table = page.split("<table>")[1].split("</table>")[0]
    assert table.count("<tr>") == 1 + len(VARIABLES) + len(OBJECTIVES)


def test_unknown_study_is_an_error(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'e.db'}"
    tune(21, storage=url, study_name="there")
    r = subprocess.run([sys.executable, "-m", "halfcar_tune.cli", "report", "--study-name",
                        "missing", "--storage", url], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "no study 'missing'" in r.stderr


def test_dashboard_missing_is_explained(monkeypatch: pytest.MonkeyPatch,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "optuna_dashboard", None)
    assert main(["dashboard", "--storage", "sqlite:///x.db"]) == 2
    assert "optuna-dashboard is not installed" in capsys.readouterr().err


def test_dashboard_serves_on_loopback(tmp_path: Path) -> None:
    pytest.importorskip("optuna_dashboard", reason="optuna-dashboard is not installed")
    url = f"sqlite:///{tmp_path / 'd.db'}"
    tune(21, storage=url, study_name="live")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "halfcar_tune.cli", "dashboard", "--storage",
                             url, "--port", str(port)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    try:
        body = ""
        for _ in range(60):
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/studies",
                                            timeout=2) as resp:
                    body = resp.read().decode()
                break
            except OSError:
                time.sleep(0.5)
        assert "live" in body
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_run_ends_with_the_report(tmp_path: Path) -> None:
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "halfcar_tune.cli", "run", "--trials", "25",
                        "--storage", f"sqlite:///{tmp_path / 'r.db'}", "--quiet", "--out",
                        str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"wrote {out / 'report.html'}" in r.stdout
    assert (out / "report.html").is_file() and (out / "pareto.png").is_file()

"""The study report: files, images, numbers, HTML in a browser, errors; the dashboard."""

from __future__ import annotations

import math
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
from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.problem.objectives import OBJECTIVES
from halfcar_tune.study.tables.results import GAIN_COLUMNS

# one pytest-xdist worker: the report fixture is made once
pytestmark = pytest.mark.xdist_group("report")

PNGS = ["pareto.png", "history.png", "hypervolume.png", "importance.png", "time_histories.png",
        "event.png", "disk_margin.png", "road_psd.png",
        "frequency_response.png"]


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("report")
    url = f"sqlite:///{root / 's.db'}"
    tune(20, storage=url, study_name="small")
    out = root / "out"
    assert main(["report", "--study-name", "small", "--storage", url, "--out", str(out)]) == 0
    return out


CSVS = ["trials.csv", "pareto.csv", "gains.csv"]


def test_report_holds_every_file(report: Path) -> None:
    for name in ["report.md", "report.html", *CSVS, *PNGS]:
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
    x90_table = md.split("\n\n| variable |")[1].split("\n\n")[0]
    rows = ["| variable |" + ln if i == 0 else ln
            for i, ln in enumerate(x90_table.splitlines()) if i != 1]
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
            if "(" in cells[i]:  # a limit in force (issue 26 item 22: buildability too)
                ratio = float(cells[i].split("(")[1].split(")")[0])
                limit = float(cells[2].removeprefix("±").removeprefix("min "))
                shown = abs(expected) if cells[2].startswith("±") else expected
                assert ratio == pytest.approx(shown / limit, abs=0.006), (var, number)
                assert cells[i].endswith("FAIL" if ratio > 1.005 and not
                                         cells[2].startswith("min") else ("pass", "FAIL"))
            checked += 1
    # the x90, the objectives and the gain measures, each as trials.csv gives it
    assert checked == 4 * (len(VARIABLES) + len(OBJECTIVES) + len(GAIN_COLUMNS))
    n_feasible = int(trials.feasible.sum())
    assert f"20 complete trials ({n_feasible} feasible;" in md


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
           # tall enough for every table above the plots (the robustness ones included)
           "--window-size=1400,12000", f"--screenshot={shot}",
           (report / "report.html").as_uri()]
    subprocess.run(cmd, capture_output=True, timeout=120)
    assert shot.is_file(), "Chromium wrote no screenshot"
    img = mpimg.imread(shot)[..., :3]
    assert img.std() > 0.05
    # the Pareto plot is on the page (below the tables): its orange front points
    # (tab:orange) are visible
    orange = (np.abs(img[..., 0] - 1.0) < 0.08) & (np.abs(img[..., 1] - 0.498) < 0.08) & (
        img[..., 2] < 0.15)
    assert orange.sum() > 50


def test_html_is_self_contained(report: Path) -> None:
    page = (report / "report.html").read_text()
    assert page.count("data:image/png;base64,") == len(PNGS)
    assert "http://" not in page and "https://" not in page
    # the x90 table is a real table: a header and one row per variable and objective
    table = page.split("<table>")[1].split("</table>")[0]
    assert table.count("<tr>") == 1 + len(VARIABLES) + len(OBJECTIVES) + len(GAIN_COLUMNS)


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
    finally:  # stopped whatever the machine's load (no timing is asserted here)
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.mark.slow
def test_run_ends_with_the_report(tmp_path: Path) -> None:
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "halfcar_tune.cli", "run", "--trials", "25",
                        "--storage", f"sqlite:///{tmp_path / 'r.db'}", "--quiet", "--out",
                        str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"wrote {out / 'report.html'}" in r.stdout
    assert (out / "report.html").is_file() and (out / "pareto.png").is_file()


# ------------------------------------------------------------------ weights, gains, units
def _md_section(md: str, heading: str) -> str:
    return md.split(f"\n## {heading}\n")[1].split("\n## ")[0]


def test_gains_csv_reproduces_each_designs_x90(report: Path) -> None:
    """K read back from gains.csv, evaluated on the scenario, gives the x90 the report and
    trials.csv show for that design."""
    from halfcar_tune.compute.evaluate import covariance_x90, prepare
    from halfcar_tune.model.vehicle import STATES

    plant = prepare("paper")
    gains = pd.read_csv(report / "gains.csv")
    trials = pd.read_csv(report / "trials.csv").set_index("number")
    assert list(gains.columns) == ["design", "trial", "method", "actuator", *STATES]
    assert gains["design"].tolist()[:4] == ["Table 5 CM"] * 2 + ["Table 5 ADM"] * 2
    assert len(gains) == 2 * 6  # CM, ADM and four Pareto designs; passive has no gain
    from halfcar_tune import evaluate

    for (design, trial), rows in gains.groupby(["design", "trial"], dropna=False, sort=False):
        assert rows["actuator"].tolist() == ["f1", "f2"]
        K = rows[list(STATES)].to_numpy(dtype=float)
        x90 = dict(zip(VARIABLES, covariance_x90(plant.aug, K), strict=True))
        if pd.isna(trial):
            expected = evaluate(method=rows["method"].iloc[0])
        else:
            expected = {v: trials.loc[int(trial), f"x90_{v}"] for v in VARIABLES}
        for v in VARIABLES:
            assert x90[v] == pytest.approx(expected[v], rel=1e-7), (design, v)


def test_weights_options_round_trip(report: Path) -> None:
    """Each design's --weights string reads back as exactly its weights, and rebuilds its
    x90 through evaluate."""
    from halfcar_tune import evaluate
    from halfcar_tune.cli import parse_weights
    from halfcar_tune.model.scenario import Weights
    from halfcar_tune.study.store.opening import load_existing_study

    study = load_existing_study("small", f"sqlite:///{report.parent / 's.db'}")
    md = (report / "report.md").read_text()
    items = [ln for ln in _md_section(md, "Weights of the designs").splitlines()
             if ln.startswith("- ")]
    assert len(items) == 6
    for ln in items:
        label, options = ln[2:].split(": `")
        options = options.rstrip("`")
        method = options.split()[1]
        w = Weights.from_mapping(parse_weights(options.split("--weights ")[1]))
        if m := re.search(r"#(\d+)", label):
            params = study.trials[int(m.group(1))].params
            assert w.as_dict() == {k[2:]: v for k, v in params.items()}  # exact
        else:
            assert w == Weights()  # the paper's Table 5
        assert evaluate(w, method=method)["xp1_acc"] > 0
    table = _md_section(md, "Weights of the designs").split("\n\n")[1].splitlines()
    assert table[0].startswith("| weight | Table 5 CM | Table 5 ADM | best comfort")
    assert len(table) == 2 + 10


def test_every_csv_has_a_units_companion(report: Path) -> None:
    for name in CSVS:
        table = pd.read_csv(report / name)
        units = pd.read_csv(report / name.replace(".csv", ".units.csv"),
                            keep_default_na=False)
        assert list(units.columns) == (["column", "unit", "description"]
                                       + (["limit", "limit_source"]
                                          if name in ("trials.csv", "pareto.csv") else []))
        assert units["column"].tolist() == list(table.columns)
        assert (units["unit"] != "").all() and (units["description"] != "").all()
    units = pd.read_csv(report / "trials.units.csv").set_index("column")
    assert units.loc["x90_xp1_acc", "unit"] == "m/s^2"
    assert units.loc["x90_f1", "unit"] == "N" and units.loc["w_f1", "unit"] == "-"
    assert "not the tyre deflection" in units.loc["x90_xt1", "description"]
    gains = pd.read_csv(report / "gains.units.csv").set_index("column")
    assert gains.loc["theta", "unit"] == "N/rad" and gains.loc["xt1_dot", "unit"] == "N s/m"


def test_report_explains_variables_and_static_deflections(report: Path) -> None:
    md = (report / "report.md").read_text()
    assert ("Static tyre deflections under gravity: 0.1147 m (front) and 0.0959 m (rear)"
            in md)
    legend = _md_section(md, "Variables")
    for v in VARIABLES:
        assert f"\n| {v} | " in legend
    assert "| xt1 | m | front axle: absolute vertical displacement" in legend
    assert "(not the tyre deflection)" in legend
    assert "| tyre1 | m | front tyre deflection" in legend
    assert "| travel1 | m | front suspension travel" in legend


def test_the_document_renders_from_report_data_alone(report: Path) -> None:
    """The blocks come from a ReportData and nothing else: no file is read or written."""
    from halfcar_tune.output.document import render_markdown
    from halfcar_tune.output.report import report_blocks
    from halfcar_tune.study.store.opening import load_existing_study
    from halfcar_tune.study.views.report_data import collect_report_data

    data = collect_report_data(
        load_existing_study("small", f"sqlite:///{report.parent / 's.db'}"), duration=5.0)
    md = render_markdown(report_blocks(data, []))
    assert "![" not in md and "## Weights of the designs" in md
    on_disk = (report / "report.md").read_text()
    # the same tables as the written report (its time histories were longer: no number of
    # the tables depends on them)
    for section in ("90 % bounds of the paper's designs and four Pareto designs",
                    "Weights of the designs", "Gains", "Variables"):
        assert _md_section(md, section) == _md_section(on_disk, section)


def test_text_columns_are_left_aligned_in_html(report: Path) -> None:
    page = (report / "report.html").read_text()
    assert ('<tr><td class="text">xt1</td><td class="text">m</td><td class="text">front axle: '
            'absolute vertical displacement') in page
    assert ".text{text-align:left}" in page


def test_robust_report_in_wk_mode_compares_no_wk_comfort_with_the_raw_bounds() -> None:
    """Issue 17 item 13: the per-condition LMI bounds are on the raw accelerations; a Wk
    study's worst-case comfort is not compared with them, nor is `bound` advised."""
    from types import SimpleNamespace

    from halfcar_tune.output.report import _robust_yardstick
    from halfcar_tune.study.yardsticks.yardstick import ConditionBound, RobustBound

    rb = RobustBound((ConditionBound("nominal", "optimal", True, 0.2, {}),
                      ConditionBound("v10", "not computed", None, math.nan, {})))
    data = SimpleNamespace(comfort="wk", scenario=SimpleNamespace(name="paper-robust"),
                           best_feasible_comfort=0.5)
    text = " ".join(s.text for s in _robust_yardstick(data, SimpleNamespace(bound=rb,
                                                                             direct=None)))
    assert text == ("No LMI bound exists for the Wk-weighted comfort measure here: the "
                    "per-condition bounds are computed on the raw accelerations only.")
    # an infeasible condition still tells, whatever the comfort measure (feasibility is raw)
    rb = RobustBound((ConditionBound("v10", "infeasible", False, math.nan, {}),))
    text = " ".join(s.text for s in _robust_yardstick(data, SimpleNamespace(bound=rb,
                                                                             direct=None)))
    assert text.startswith("On v10 no linear state feedback meets every limit")

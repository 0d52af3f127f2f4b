"""The command line: output formats, exit statuses and one-line errors."""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import halfcar_tune
from halfcar_tune.cli import main
from halfcar_tune.cli.app import build_parser
from halfcar_tune.compute.augmented import UNITS, VARIABLES
from halfcar_tune.compute.evaluate import make_design, prepare
from halfcar_tune.model.scenario import (
    TABLE3_VARIABLES,
    Weights,
    list_scenarios,
    scenario_descriptions,
)
from halfcar_tune.model.vehicle import STATES
from tests.helpers import cli


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "halfcar_tune.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=300)


def test_evaluate_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", "--json", "--method", "cm", "--weights", "x=2,f2=4"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out) == ["scenario", "method", "controller", "weights", "units", "x90",
                         "limits", "ratios", "gain", "robustness", "robustness_reasons"]
    assert out["method"] == "cm" and out["controller"] == "state" and out["scenario"] == "paper"
    assert out["weights"]["x"] == 2 and out["weights"]["f2"] == 4 and out["weights"]["xp2"] == 6
    assert list(out["x90"]) == list(VARIABLES)
    expected = halfcar_tune.evaluate(weights={"x": 2, "f2": 4}, method="cm")
    assert out["x90"] == pytest.approx(expected, rel=1e-12)
    assert out["units"] == UNITS and list(out["units"]) == list(VARIABLES)
    assert list(out["ratios"]) == list(out["limits"]) == list(TABLE3_VARIABLES)
    for v, r in out["ratios"].items():
        assert r == pytest.approx(out["x90"][v] / out["limits"][v], rel=1e-12)
    gain = out["gain"]
    assert gain["rows"] == ["f1", "f2"] and gain["columns"] == list(STATES)
    assert gain["units"][:2] == ["N/m", "N/rad"] and gain["units"][6:8] == ["N s/m", "N s/rad"]
    plant = prepare("paper")
    K = make_design(plant, "cm", Weights.from_mapping({"x": 2, "f2": 4})).K
    assert np.array(gain["values"]) == pytest.approx(K, rel=1e-12)


def test_evaluate_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", "--method", "passive"]) == 0
    out = capsys.readouterr().out
    assert "xp1_acc" in out and "NO" in out  # passive exceeds the acceleration limit
    line = next(ln for ln in out.splitlines() if ln.startswith("x "))
    assert float(line.split()[1]) == pytest.approx(7.7418e-3, rel=1e-4)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["evaluate", "--scenario", "nope"], "unknown scenario 'nope'"),
        (["evaluate", "--weights", "f1=0"], "R must be positive definite"),
        (["evaluate", "--weights", "x=abc"], "x is not a number"),
        (["evaluate", "--weights", "zz=1"], "unknown key weights.zz"),
        (["evaluate", "--method", "lqg"], "invalid choice: 'lqg'"),
        (["evaluate", "--frobnicate"], "unrecognized arguments: --frobnicate"),
        (["nosuchcommand"], "invalid choice"),
    ],
)
def test_user_errors_are_one_line_with_status_2(args: list[str], match: str) -> None:
    r = run_cli(*args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert match in lines[0]
    assert "Traceback" not in r.stderr


def test_negative_mass_in_scenario_file(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text("[vehicle]\nm_t1 = -87.0\n")
    r = run_cli("evaluate", "--scenario", str(p))
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "vehicle.m_t1 must be positive" in r.stderr


def test_baseline_writes_its_files(tmp_path: Path) -> None:
    out = tmp_path / "base"
    assert main(["baseline", "--scenario", "paper", "--out", str(out)]) == 0
    for name in ("baseline.csv", "baseline.md", "fig3_passive_vs_cm.png", "fig4_cm_vs_adm.png",
                 "fig5_forces.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 1000, name
    df = pd.read_csv(out / "baseline.csv")
    assert list(df["variable"]) == list(VARIABLES)
    for col in ("passive", "cm", "adm", "limit", "paper_passive", "paper_cm", "paper_adm",
                "cm/passive", "adm/passive", "adm/cm", "paper_cm/passive", "paper_adm/passive",
                "paper_adm/cm"):
        assert col in df.columns
    adm = halfcar_tune.evaluate(method="adm")
    row = df.set_index("variable")
    for v in VARIABLES:
        assert row.loc[v, "adm"] == pytest.approx(adm[v], rel=1e-5)
    assert row.loc["xp1_acc", "paper_adm/cm"] == pytest.approx(0.301, abs=1e-3)
    md = (out / "baseline.md").read_text()
    assert "0.2 % g" in md and "paper-literal" in md and "fig4_cm_vs_adm.png" in md
    # the errata it cites are a document of the repository
    assert "docs/paper-notes.md §1" in md and "NOTES.md" not in md
    assert (Path(__file__).resolve().parents[1] / "docs" / "paper-notes.md").is_file()


def test_baseline_unwritable_out(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    r = run_cli("baseline", "--out", str(blocker / "sub"))
    assert r.returncode == 2 and "--out" in r.stderr and r.stderr.count("\n") == 1


@pytest.mark.parametrize("args", [["evaluate"], ["evaluate", "--json"], ["--help"]])
def test_closed_stdout_pipe_ends_quietly(args: list[str]) -> None:
    """``halfcar-tune evaluate | head -1``: a reader that stops early is no error. The pipe is
    closed before the command writes anything, so the write always meets a closed pipe."""
    proc = subprocess.Popen([sys.executable, "-m", "halfcar_tune.cli", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=300) in (0, 141), err
    assert err in ("", CALIBRATION_LINE + "\n")  # with --json the notice goes to stderr


def test_bundled_name_hiding_a_user_file_says_so(tmp_path: Path) -> None:
    """From another folder: bundled scenarios still load; a user's studies/paper.toml is not
    read for the name ``paper`` (one note on stderr), but is by its path."""
    (tmp_path / "studies").mkdir()
    (tmp_path / "studies" / "paper.toml").write_text("[road]\nspeed = 35.0\n")
    (tmp_path / "studies" / "mine.toml").write_text("[road]\nspeed = 30.0\n")
    r = cli("evaluate", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "V 20 m/s" in r.stdout.splitlines()[1]  # after the calibration line
    assert r.stderr == ("halfcar-tune: note: 'paper' is the bundled scenario; studies/paper.toml "
                        "is not read (give --scenario studies/paper.toml for it)\n")
    r = cli("evaluate", "--scenario", "studies/paper.toml", cwd=tmp_path)
    assert r.returncode == 0 and r.stderr == "" and "V 35 m/s" in r.stdout
    r = cli("evaluate", "--scenario", "mine", cwd=tmp_path)
    assert r.returncode == 0 and r.stderr == "" and "scenario mine," in r.stdout


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (sub,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def test_every_option_of_every_command_has_help() -> None:
    parser = build_parser()
    commands = _subparsers(parser)
    assert {"evaluate", "baseline", "run", "report", "dashboard", "crosscheck", "bound",
            "export", "scenarios"} <= set(commands)
    missing = [f"{name} {'/'.join(a.option_strings) or a.dest}"
               for name, p in [("halfcar-tune", parser), *commands.items()]
               for a in p._actions
               if not isinstance(a, argparse._SubParsersAction)
               and (not a.help or a.help == argparse.SUPPRESS or not a.help.strip())]
    assert missing == []
    for name, p in commands.items():
        assert p.description, name


@pytest.mark.parametrize("command", ["evaluate", "baseline", "run", "crosscheck", "bound"])
def test_help_names_the_bundled_scenarios_and_the_weights(
        command: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main([command, "--help"])
    assert info.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for name in list_scenarios():
        assert name in text, name
    if command in ("evaluate", "crosscheck", "run"):
        assert ", ".join(TABLE3_VARIABLES) in text


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out == f"halfcar-tune {halfcar_tune.__version__}\n"
    assert halfcar_tune.__version__ == importlib.metadata.version("halfcar-tune")


def test_scenarios_lists_the_bundled_ones(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.splitlines()
    descriptions = scenario_descriptions()
    for name, text in descriptions.items():
        assert any(ln.split()[0] == name and ln.endswith(text) for ln in lines), name


CALIBRATION_LINE = ("calibration: road Gd(n0) rescaled from 0.000256 to 1.659e-05 m^3 so that "
                    "the passive x90 of x is 0.0077418 m (it was 0.03041 m)")


def test_passive_with_weights_warns(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", "--method", "passive", "--weights", "x=5"]) == 0
    err = capsys.readouterr().err
    assert err == ("halfcar-tune: warning: --method passive has no controller and ignores "
                   "--weights\n")
    assert main(["evaluate", "--method", "passive"]) == 0
    assert capsys.readouterr().err == ""


def test_calibration_is_the_first_line(capsys: pytest.CaptureFixture[str]) -> None:
    """A scenario whose [calibration] rescales the road says so, old and new Gd(n0) and the
    target; one without says nothing; with --json the line goes to stderr."""
    assert main(["evaluate"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == CALIBRATION_LINE
    assert out[1].startswith("scenario paper, method adm")
    assert main(["evaluate", "--scenario", "paper-table2"]) == 0
    assert capsys.readouterr().out.splitlines()[0].startswith("scenario paper-table2,")
    assert main(["evaluate", "--json"]) == 0
    captured = capsys.readouterr()
    json.loads(captured.out)
    assert captured.err == CALIBRATION_LINE + "\n"


def test_calibration_is_the_first_line_of_run(tmp_path: Path) -> None:
    r = cli("run", "--trials", "21", "--quiet", "--no-report", "--storage",
            f"sqlite:///{tmp_path / 's.db'}", "--out", str(tmp_path / "o"), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0] == CALIBRATION_LINE
    assert lines[1].startswith("study paper-adm-pareto in sqlite:///")


def test_run_searches_the_scenarios_search_box(tmp_path: Path) -> None:
    """``[search.bounds]`` of a scenario file is the box of ``run`` (the CLI checks the study
    with the same configuration it then searches)."""
    text = (Path(halfcar_tune.__file__).parent / "scenarios" / "paper.toml").read_text()
    (tmp_path / "box.toml").write_text(
        text.replace('name = "paper"', 'name = "box"')
        + "\n[search.bounds]\nxp1 = [0.5, 2.0]\nf2 = [1.0, 10.0]\n")
    url = f"sqlite:///{tmp_path / 's.db'}"
    r = cli("run", "--scenario", str(tmp_path / "box.toml"), "--trials", "16", "--no-refine",
            "--quiet", "--no-report", "--storage", url, "--out", str(tmp_path / "o"))
    assert r.returncode == 0, r.stderr
    import optuna

    trials = optuna.load_study(study_name="box-adm-pareto", storage=url).trials
    assert len(trials) == 16
    for t in trials:
        assert 0.5 <= t.params["w_xp1"] <= 2.0 and 1.0 <= t.params["w_f2"] <= 10.0, t.params
        assert t.distributions["w_f2"].low == 1.0 and t.distributions["w_f2"].high == 10.0


def test_calibration_line_says_which_car_it_is_computed_on(tmp_path: Path) -> None:
    """A copied paper scenario with a heavier car: the notice says the road is the paper
    car's and names the way to calibrate on the scenario's own car (issue 17, item 12)."""
    text = (Path(halfcar_tune.__file__).parent / "scenarios" / "paper.toml").read_text()
    p = tmp_path / "heavy.toml"
    p.write_text(text.replace("[road]\n", "[vehicle]\nm = 2500.0\n\n[road]\n", 1))
    r = run_cli("evaluate", "--scenario", str(p))
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[0] == (
        "calibration: road Gd(n0) rescaled from 0.000256 to 1.659e-05 m^3 so that the passive "
        "x90 of x on the paper's car at 20 m/s is 0.0077418 m (it was 0.03041 m); this "
        "scenario's car and speed are evaluated on that road (calibration.reference = "
        '"scenario" calibrates on them instead)')


def test_baseline_prints_the_table_of_the_papers_designs(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]
                                                         ) -> None:
    """Like the run summary: one row per design, x90 / limit per Table 3 variable (it
    printed only the paths of its files)."""
    assert main(["baseline", "--scenario", "paper", "--out", str(tmp_path / "b")]) == 0
    lines = capsys.readouterr().out.splitlines()
    head = lines.index(next(ln for ln in lines if ln.startswith("design")))
    assert lines[head].split() == ["design", *TABLE3_VARIABLES]
    rows = {ln.split()[0]: ln.split()[1:] for ln in lines[head + 2:head + 5]}
    assert list(rows) == ["passive", "CM", "ADM"]
    plant = prepare("paper")
    limits = plant.scenario.limits.as_dict()
    for method, label in (("passive", "passive"), ("cm", "CM"), ("adm", "ADM")):
        x90 = halfcar_tune.evaluate(method=method)
        assert [float(c) for c in rows[label]] == pytest.approx(
            [x90[v] / limits[v] for v in TABLE3_VARIABLES], abs=6e-4)
    assert any(ln.endswith("baseline.csv") for ln in lines)


def test_controller_command(tmp_path, capsys) -> None:
    assert main(["controller", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "at 500 Hz, delay 1 sample," in out and "cost" in out
    assert (tmp_path / "controller.json").is_file() and (tmp_path / "controller.h").is_file()


def test_controller_bad_sensors_and_rate(tmp_path, capsys) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[sensors]\nsample_rate = 500\n[sensors.noise]\ntravel1 = -1\n")
    assert main(["controller", "--scenario", str(bad), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "sensors.noise.travel1 must be positive" in err and err.count("\n") == 1
    slow = tmp_path / "slow.toml"
    slow.write_text("[sensors]\nsample_rate = 5\n[sensors.noise]\ntravel1 = 1e-5\n")
    assert main(["controller", "--scenario", str(slow), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "sample_rate 5 Hz is below twice the highest closed-loop frequency" in err

"""Malformed input gives one line naming the culprit: scenario tables, calibration, --weights,
dashboard --port."""

from __future__ import annotations

import socket
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from halfcar_tune.cli import parse_weights
from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.errors import HalfcarError, ParameterError, ScenarioError
from halfcar_tune.model.scenario import Calibration, load_scenario

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "halfcar_tune.cli", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=timeout)


def one_line_error(r: subprocess.CompletedProcess[str]) -> str:
    """The single stderr line of a failed command (status 2, no traceback, no warning)."""
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr and "Warning" not in r.stderr
    return lines[0]


# ----------------------------------------------------------------------------- item 4
TABLES = ("vehicle", "road", "limits", "weights", "velocity_weights", "calibration", "search")


@pytest.mark.parametrize("table", TABLES)
@pytest.mark.parametrize(("value", "shown"), [("5", "5"), ("'soft'", "'soft'"),
                                              ("[1, 2]", "[1, 2]")])
def test_every_table_given_as_a_non_table(tmp_path: Path, table: str, value: str,
                                          shown: str) -> None:
    p = tmp_path / "s.toml"
    p.write_text(f"{table} = {value}\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(p)
    assert str(info.value) == f"{p}: {table} must be a table (got {shown})"


def test_non_table_limits_on_the_command_line(tmp_path: Path) -> None:
    p = tmp_path / "s.toml"
    p.write_text("limits = 5\n")
    assert one_line_error(run_cli("evaluate", "--scenario", str(p))) == (
        f"halfcar-tune: error: {p}: limits must be a table (got 5)")


# ----------------------------------------------------------------------------- item 5
def calibration_file(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "cal.toml"
    p.write_text(f"[calibration]\n{body}\n")
    return p


@pytest.mark.parametrize("variable", ["f1", "f2"])
def test_calibrating_to_a_force_is_refused(tmp_path: Path, variable: str) -> None:
    """The passive forces are exactly zero: no roughness scale can reach a target."""
    p = calibration_file(tmp_path, f'variable = "{variable}"\nx90 = 1e-3')
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ScenarioError) as info:
            prepare(p)
    msg = str(info.value)
    assert msg == (f"{p}: calibration.variable: the passive x90 of {variable} is 0, so no road "
                   "roughness can give 0.001 N")
    assert "\n" not in msg


@pytest.mark.parametrize(("x90", "why"), [("0.0", "must be positive, got 0.0"),
                                          ("inf", "must be finite, got inf"),
                                          ("nan", "must be finite, got nan"),
                                          ("-1e-3", "must be positive, got -0.001")])
def test_calibration_target_must_be_positive_and_finite(tmp_path: Path, x90: str,
                                                        why: str) -> None:
    p = calibration_file(tmp_path, f'variable = "x"\nx90 = {x90}')
    with pytest.raises(ScenarioError) as info:
        load_scenario(p)
    assert str(info.value).startswith(f"{p}: calibration.x90 {why}")


def test_calibration_unknown_variable_is_refused_on_loading(tmp_path: Path) -> None:
    p = calibration_file(tmp_path, 'variable = "bounce"')
    with pytest.raises(ScenarioError) as info:
        load_scenario(p)
    msg = str(info.value)
    assert msg.startswith(f"{p}: calibration.variable: unknown variable 'bounce' (known: x, theta,")
    assert "tyre1" in msg and "xp2_acc_wk" in msg
    with pytest.raises(ParameterError, match="unknown variable 'bounce'"):
        Calibration(variable="bounce")


def test_calibration_of_a_zero_passive_response_computed(monkeypatch: pytest.MonkeyPatch,
                                                         tmp_path: Path) -> None:
    """The computed check behind the static one: a passive x90 of 0 or inf is refused by
    prepare with the same kind of message, without a RuntimeWarning."""
    import numpy as np

    from halfcar_tune.compute import evaluate as ev

    p = calibration_file(tmp_path, 'variable = "theta"\nx90 = 0.02')
    for bad in (0.0, np.inf):
        def fake(aug: object, K: object, *, bad: float = bad, **kw: object) -> np.ndarray:
            return np.full(16, bad)

        monkeypatch.setattr(ev, "covariance_x90", fake)
        ev._prepare.cache_clear()
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with pytest.raises(HalfcarError) as info:
                prepare(p)
        assert str(info.value) == (f"{p}: calibration: the passive x90 of theta is {bad:g}, so "
                                   "no road roughness can give 0.02 rad")
    ev._prepare.cache_clear()


def test_calibration_error_on_the_command_line(tmp_path: Path) -> None:
    p = calibration_file(tmp_path, 'variable = "f1"')
    line = one_line_error(run_cli("evaluate", "--scenario", str(p)))
    assert line == (f"halfcar-tune: error: {p}: calibration.variable: the passive x90 of f1 is "
                    "0, so no road roughness can give 0.0077418 N")


# ----------------------------------------------------------------------------- item 6
def test_weights_given_twice() -> None:
    with pytest.raises(ParameterError) as info:
        parse_weights("x=1,theta=2,x=2")
    assert str(info.value) == "--weights: x given twice"
    with pytest.raises(ParameterError, match="--weights: f2 given twice"):
        parse_weights(" f2 = 1 , f2=1")
    assert parse_weights("x=1,theta=2.5") == {"x": 1.0, "theta": 2.5}


def test_weights_given_twice_and_unknown_on_the_command_line() -> None:
    assert one_line_error(run_cli("evaluate", "--weights", "x=1,x=2")) == (
        "halfcar-tune: error: --weights: x given twice")
    assert "unknown key weights.bounce" in one_line_error(
        run_cli("evaluate", "--weights", "bounce=1"))


# ----------------------------------------------------------------------------- item 7
@pytest.mark.parametrize(("port", "why"), [
    ("0", "must be a port number from 1 to 65535, got 0"),
    ("99999", "must be a port number from 1 to 65535, got 99999"),
    ("65536", "must be a port number from 1 to 65535, got 65536"),
    ("-1", "must be a port number from 1 to 65535, got -1"),
    ("http", "expected a port number, got 'http'"),
])
def test_dashboard_port_out_of_range(port: str, why: str) -> None:
    line = one_line_error(run_cli("dashboard", "--port", port, timeout=60))
    assert line == f"halfcar-tune dashboard: error: argument --port: {why}"


def test_dashboard_port_in_use(tmp_path: Path) -> None:
    pytest.importorskip("optuna_dashboard")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        (tmp_path / "d.db").touch()  # an (empty) database: a missing one is refused first
        storage = f"sqlite:///{tmp_path / 'd.db'}"
        try:
            r = run_cli("dashboard", "--port", str(port), "--storage", storage, timeout=60)
        except subprocess.TimeoutExpired:
            pytest.fail(f"dashboard on a port in use ({port}) did not exit within 60 s")
    assert one_line_error(r) == (
        f"halfcar-tune: error: --port {port}: 127.0.0.1:{port} is in use")
    assert [p.name for p in tmp_path.iterdir()] == ["d.db"]  # nothing left behind
    assert (tmp_path / "d.db").stat().st_size == 0


def test_an_extreme_speed_is_one_line_not_a_traceback(tmp_path: Path) -> None:
    """road.speed = 1e308 makes the model's matrices overflow: one line naming the scenario,
    exit 2 (it was a LinAlgError traceback)."""
    bad = tmp_path / "fast.toml"
    bad.write_text("[road]\nspeed = 1e308\n")
    r = run_cli("evaluate", "--scenario", str(bad))
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    (line,) = r.stderr.strip().splitlines()
    assert "fast" in line and "not finite" in line


# ----------------------------------------------------------------------------- issue 17
HUGE = "1" + "0" * 320  # 321 digits: no float holds it


@pytest.mark.parametrize(("body", "field"), [
    (f"[vehicle]\nm = {HUGE}\n", "vehicle.m"),
    (f"[road]\nspeed = {HUGE}\n", "road.speed"),
    (f"[weights]\nx = {HUGE}\n", "weights.x"),
    (f"[limits]\nf1 = -{HUGE}\n", "limits.f1"),
    (f"[calibration]\nx90 = {HUGE}\n", "calibration.x90"),
    (f"[search.bounds]\nx = [1, {HUGE}]\n", "search.bounds.x[1]"),
    (f"[[conditions]]\nname = 'fast'\nroad = {{ speed = {HUGE} }}\n",
     "conditions[0].road.speed"),
    (f"[[conditions]]\nname = 'rough'\ngd_n0_scale = {HUGE}\n", "conditions[0].gd_n0_scale"),
])
def test_a_321_digit_integer_is_one_line_naming_the_field(tmp_path: Path, body: str,
                                                          field: str) -> None:
    """It was an OverflowError traceback, exit 1."""
    p = tmp_path / "huge.toml"
    p.write_text(body)
    with pytest.raises(ScenarioError) as info:
        load_scenario(p)
    assert str(info.value) == (f"{p}: {field} is an integer of 321 digits, too large for a "
                               "number (at most about 1.8e308)")
    line = one_line_error(run_cli("evaluate", "--scenario", str(p)))
    assert line == f"halfcar-tune: error: {info.value}"


def test_a_negative_weight_names_no_unit() -> None:
    """Weights are dimensionless: the message had a stray "-" unit ("got -1.0 -")."""
    line = one_line_error(run_cli("evaluate", "--weights", "x=-1"))
    assert line == "halfcar-tune: error: weights.x must be non-negative, got -1.0"


# ----------------------------------------------------------------------------- issue 17, item 16
def test_tiny_but_positive_force_weights_design() -> None:
    """f1 = f2 = 1e-9 give R = 4e-15 N^-2 on both forces: positive definite relative to its
    own scale, so the design is solved (the absolute 1e-14 test called it "not positive")."""
    r = run_cli("evaluate", "--method", "cm", "--weights", "f1=1e-9,f2=1e-9", "--json")
    assert r.returncode == 0, r.stderr
    assert "positive value" not in r.stderr and "Warning" not in r.stderr


def test_a_zero_force_weight_still_refused() -> None:
    line = one_line_error(run_cli("evaluate", "--method", "cm", "--weights", "f1=0"))
    assert "give both force weights f1 and f2 a positive value" in line


@pytest.mark.parametrize("method", ["cm", "adm"])
def test_an_overflowing_weight_warns_nothing(method: str) -> None:
    """x = 1e300 (Q = 1e304 m^-2): one line (an error) or a result, never a RuntimeWarning."""
    r = run_cli("evaluate", "--method", method, "--weights", "x=1e300")
    assert "Warning" not in r.stderr, r.stderr
    if r.returncode != 0:
        one_line_error(r)

"""`verify` checks the design on cars within their tolerances (issue 28 item 5): the six
actuator-gain corners and seeded model draws on the exact linear loop, one verdict with every
reason."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from tests.helpers import cli

QUICK = ("--realisations", "4", "--duration", "5", "--no-events")


def test_a_state_design_passes_on_every_car_and_says_so() -> None:
    p = cli("verify", "--scenario", "paper", "--controller", "state", *QUICK, "--json")
    data = json.loads(p.stdout)
    tol = data["tolerance"]
    assert tol["cars"] == 26 and tol["passed"] == 26  # 6 corners and 20 draws
    corners = [r for r in tol["results"] if not r["vehicle"]]
    assert [tuple(r["actuator_gain"]) for r in corners] == [
        (0.7, 0.7), (0.7, 1.0), (1.0, 0.7), (1.4, 1.4), (1.4, 1.0), (1.0, 1.4)]
    assert all(r["stable"] and r["ratio"] < 1 for r in tol["results"])
    text = cli("verify", "--scenario", "paper", "--controller", "state", *QUICK)
    assert "26 of 26 cars pass" in text.stdout


def test_the_draws_are_seeded_and_counted() -> None:
    a = json.loads(cli("verify", "--scenario", "paper", "--controller", "state", *QUICK,
                       "--model-draws", "3", "--json").stdout)["tolerance"]
    b = json.loads(cli("verify", "--scenario", "paper", "--controller", "state", *QUICK,
                       "--model-draws", "3", "--json", "--seed", "1").stdout)["tolerance"]
    assert a["cars"] == b["cars"] == 9
    assert a["results"][6]["speed"] != b["results"][6]["speed"]
    off = json.loads(cli("verify", "--scenario", "paper", "--controller", "state", *QUICK,
                         "--no-tolerances", "--json").stdout)
    assert off["tolerance"] is None
    bad = cli("verify", "--scenario", "paper", *QUICK, "--model-draws", "-1")
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert "--model-draws" in bad.stderr.strip().splitlines()[-1]


def test_the_plain_lqg_controller_fails_on_a_car_with_stronger_actuators(tmp_path: Path
                                                                          ) -> None:
    """The plain LQG controller of Table 5 (paper-sensors without its [lqg] structure) goes
    unstable at 1.4 x actuator gain: the verdict says so, exit 1; the structured one passes
    the corners."""
    text = (Path(__file__).parents[1] / "halfcar_tune" / "scenarios"
            / "paper-sensors.toml").read_text()
    plain = re.sub(r"^\[lqg\].*?(?=^\[robustness\])", "", text, flags=re.M | re.S)
    assert "recovery_force" not in plain
    (tmp_path / "plain.toml").write_text(plain)
    p = cli("verify", "--scenario", str(tmp_path / "plain.toml"), *QUICK, "--model-draws",
            "0", "--json")
    assert p.returncode == 1
    data = json.loads(p.stdout)
    assert any(r.startswith("tolerances: unstable on the car with actuator gain 1.4 / 1.4")
               for r in data["reasons"]), data["reasons"]
    robust = json.loads(cli("verify", "--scenario", "paper-sensors", *QUICK, "--model-draws",
                            "0", "--json").stdout)["tolerance"]
    assert all(r["stable"] for r in robust["results"])


def test_the_event_tail_sees_the_slowest_mode(tmp_path: Path) -> None:
    """Issue 28 item 5: the tail after an event is five slowest time constants (plus the
    final window), not a fixed 10 s: the plain LQG controller's 7.98 s filter mode is watched
    for 40.9 s, and its step response, which a 10 s tail misreads, settles after some 25 s
    (30 s before the filter was fed the clipped command; test_verify_lqg shows the short
    tail's reading)."""
    from halfcar_tune.study.verification.verify import event_tail_for

    assert event_tail_for(0.5) == 10.0
    assert event_tail_for(7.98) == 5 * 7.98 + 1.0
    assert event_tail_for(float("inf")) == 120.0
    text = (Path(__file__).parents[1] / "halfcar_tune" / "scenarios"
            / "paper-sensors.toml").read_text()
    plain = re.sub(r"^\[lqg\].*?(?=^\[robustness\])", "", text, flags=re.M | re.S)
    (tmp_path / "plain.toml").write_text(plain)
    p = cli("verify", "--scenario", str(tmp_path / "plain.toml"), "--realisations", "2",
            "--duration", "5", "--event", "step", "--no-tolerances", "--json")
    assert p.returncode == 1  # its slow mode, against the scenario's 4 s
    step = json.loads(p.stdout)["events"][0]
    assert not step["limit_cycle"]
    assert step["settling_time"] == pytest.approx(24.5, abs=3.0)  # 30.3 without anti-windup

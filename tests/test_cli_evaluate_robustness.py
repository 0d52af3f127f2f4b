"""`evaluate` reports the robustness measures of the loop and judges the scenario's
[robustness] limits (issue 28 item 1)."""

from __future__ import annotations

import json
import math

import pytest

from halfcar_tune.compute.evaluate import make_design, prepare
from halfcar_tune.compute.margins import disk_gain_range
from halfcar_tune.compute.robustness import state_feedback_robustness
from tests.helpers import cli


def test_evaluate_json_holds_the_state_loops_measures() -> None:
    p = cli("evaluate", "--json")
    assert p.returncode == 0, p.stderr
    data = json.loads(p.stdout)
    plant = prepare("paper")
    m = state_feedback_robustness(plant.car, make_design(plant, "adm").K)
    dm = data["robustness"]["disk_margin"]
    assert dm["alpha"] == pytest.approx(m.disk_margin.alpha, rel=1e-12)
    low, high, phase = disk_gain_range(dm["alpha"])
    assert dm["phase_deg"] == pytest.approx(phase, rel=1e-9)
    assert dm["gain_db"] == pytest.approx(20 * math.log10(high), rel=1e-9)
    assert low == pytest.approx(1 / high, rel=1e-12)
    # Table 5 on paper: its two robustness limits hold, the relaxed load limits are reported
    assert data["robustness_reasons"] == []
    seat2 = next(r for r in data["robustness"]["static_loads"]
                 if r["load"] == "passenger_seat2")
    assert seat2["force_n"] == pytest.approx([2222.96, -3684.92], abs=0.1)  # the issue's


def test_evaluate_of_the_lqg_controller_names_the_failing_limit() -> None:
    p = cli("evaluate", "--scenario", "paper-sensors")
    assert p.returncode == 0, p.stderr
    assert "robustness (lqg loop): disk margin alpha 0.621" in p.stdout
    assert "  - robustness: disk margin alpha 0.621 (+-5.57 dB, +-34.5 deg) below the limit " \
           "0.67" in p.stdout
    passive = cli("evaluate", "--method", "passive")
    assert "robustness" not in passive.stdout

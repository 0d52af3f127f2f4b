"""Issue 26, item 4: a design passes only when each Table 3 x90 is below its limit with the
stated confidence (or, where the loop stayed linear, when its exact linear x90 is)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from halfcar_tune.compute.evaluate import make_design, prepare
from halfcar_tune.model.hardware import Actuator
from halfcar_tune.model.scenario import load_scenario
from halfcar_tune.study.verification.verify import VerifySettings, verify_design

PAPER = load_scenario("paper")
SHORT = VerifySettings(realisations=4, duration=10.0, events=())


def _with_limit(scenario, var: str, value: float):
    return replace(scenario, limits=replace(scenario.limits, **{var: value}))


def _x_reasons(v) -> list[str]:
    return [r for r in v.reasons if r.startswith("x:")]


def test_a_design_within_the_ci_above_its_limit_does_not_pass() -> None:
    """With a 5 Hz lag (the linear x90 is then not the loop's), the body bounce limit set
    between ``sim - ci`` and ``sim``: the design is not below it with 95 % confidence, so it
    does not pass (on 0fb6274 it passed, "within the CI"); with the limit above ``sim + ci``
    the bounce gives no reason."""
    lagged = replace(PAPER, actuator=Actuator(max_force=500.0, bandwidth=5.0))
    plant = prepare(lagged)
    K = make_design(plant, "adm").K
    v = verify_design(plant, K, rng=np.random.default_rng(1), settings=SHORT)
    sim, ci = v.simulated_x90["x"], v.ci["x"]
    assert 0 < ci < sim
    inside = verify_design(prepare(_with_limit(lagged, "x", sim - 0.5 * ci)), K,
                           rng=np.random.default_rng(1), settings=SHORT)
    assert inside.simulated_x90["x"] == pytest.approx(sim, rel=1e-12)
    assert not inside.passes
    assert len(_x_reasons(inside)) == 1 and "95 % confidence" in _x_reasons(inside)[0]
    above = verify_design(prepare(_with_limit(lagged, "x", sim + 1.01 * ci)), K,
                          rng=np.random.default_rng(1), settings=SHORT)
    assert _x_reasons(above) == []


def test_a_linear_loop_is_judged_on_its_exact_linear_x90() -> None:
    """Table 5 ADM on ``paper`` never saturates, lifts a wheel or hits a stop on these roads:
    the loop is linear, so each limit is judged on the exact covariance x90, whatever the
    realisations' spread: 0.1 % below it fails, 0.1 % above it holds."""
    plant = prepare(PAPER)
    K = make_design(plant, "adm").K
    v = verify_design(plant, K, rng=np.random.default_rng(2), settings=SHORT)
    assert v.saturated_fraction == {"f1": 0.0, "f2": 0.0}
    assert v.stop_hits == {"stop1": 0, "stop2": 0}
    lin = v.linear_x90["x"]
    low = verify_design(prepare(_with_limit(PAPER, "x", 0.999 * lin)), K,
                        rng=np.random.default_rng(2), settings=SHORT)
    assert len(_x_reasons(low)) == 1 and "linear" in _x_reasons(low)[0]
    high = verify_design(prepare(_with_limit(PAPER, "x", 1.001 * lin)), K,
                         rng=np.random.default_rng(2), settings=SHORT)
    assert _x_reasons(high) == []


def test_the_front_decides_an_undecided_design_on_more_roads(tmp_path, monkeypatch) -> None:
    """A front design left undecided by the first look (FRONT_SETTINGS) is simulated again on
    FRONT_RETRY_REALISATIONS fresh roads, and that verdict is stored."""
    from types import SimpleNamespace

    from halfcar_tune.model.buildable import Buildable
    from halfcar_tune.study.engine.search import tune
    from halfcar_tune.study.tables.results import trials_frame
    from halfcar_tune.study.verification import front as vf
    from halfcar_tune.study.verification import verify as verify_mod

    scenario = replace(PAPER, buildable=Buildable())
    study = tune(trials=21, scenario=scenario, refine=False, verify=False,
                 storage=f"sqlite:///{tmp_path / 's.db'}", study_name="u").study
    seen: list[int] = []

    def fake(plant, K, *, rng, label, settings):
        seen.append(settings.realisations)
        if settings.realisations < vf.FRONT_RETRY_REALISATIONS:
            return SimpleNamespace(passes=False, undecided=("x",), reasons=("x: undecided",))
        return SimpleNamespace(passes=True, undecided=(), reasons=())

    monkeypatch.setattr(verify_mod, "verify_design", fake)
    r = vf.verify_front(study, prepare(scenario), "adm", seed=0)
    assert vf.FRONT_SETTINGS.realisations >= 4
    assert r.verified > 0 and r.passed == r.verified
    assert seen == [vf.FRONT_SETTINGS.realisations, vf.FRONT_RETRY_REALISATIONS] * r.verified
    assert set(trials_frame(study).query("verified != ''")["verified"]) == {"pass"}

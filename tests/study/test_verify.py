"""Time-domain verification: linear agreement within the CI, the pass rule, the result."""

from __future__ import annotations

import json

import numpy as np
import pytest

from halfcar_tune.compute.evaluate import make_design
from halfcar_tune.compute.nonlinear import Nonlinearities
from halfcar_tune.errors import ParameterError
from halfcar_tune.model.events import RoadEvent
from halfcar_tune.study.verification.verify import VerifySettings, verify_design


def _linear_agreement(plant, seed: int, factor: float, **kw):
    d = make_design(plant, "adm")
    v = verify_design(plant, d.K, rng=np.random.default_rng(seed),
                      settings=VerifySettings(events=(), switches=Nonlinearities.none(), **kw))
    for name, lin in v.linear_x90.items():
        if lin == 0:
            continue
        # the quantile's mean is within ``factor`` CIs of the covariance x90 (a 95 % interval
        # of 16 responses: about one strays beyond 1 CI; the CI itself is uncertain, by a
        # quarter with 12 realisations, by half with 4)
        assert abs(v.simulated_x90[name] - lin) <= factor * v.ci[name], (name, seed)
    return v


@pytest.mark.parametrize("seed", [1, 2])
def test_linear_agreement_short(plant, seed: int) -> None:
    """Every nonlinearity off, 4 realisations of 100 s: the simulated x90 agree with the
    covariance x90 within three confidence half-widths."""
    v = _linear_agreement(plant, seed, 3.0, realisations=4, duration=100.0)
    assert v.saturated_fraction == {"f1": 0.0, "f2": 0.0}


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_linear_agreement_at_the_default_length(plant, seed: int) -> None:
    """The default length (12 x 600 s): agreement within two confidence half-widths, and
    every half-width below 2 % of the linear x90."""
    v = _linear_agreement(plant, seed, 2.0)
    for name, lin in v.linear_x90.items():
        if lin > 0:
            assert v.ci[name] < 0.02 * lin, (name, v.ci[name] / lin)


def test_table5_adm_passes_the_random_road_and_bump(plant) -> None:
    d = make_design(plant, "adm")
    v = verify_design(plant, d.K, rng=np.random.default_rng(0), label="Table 5 ADM",
                      settings=VerifySettings(realisations=3, duration=60.0,
                                              events=(RoadEvent("bump"), RoadEvent("pothole"))))
    assert v.passes, v.reasons
    assert v.saturated_fraction["f1"] < 0.01
    bump = v.events[0]
    assert not bump.limit_cycle and bump.settling_time is not None
    assert bump.settling_time < 3.0
    d_json = json.loads(json.dumps(v.to_dict()))
    for key in ("design", "linear_x90", "simulated_x90", "ci", "saturated_fraction",
                "lift_off_fraction", "stop_hits", "events", "passes", "reasons"):
        assert key in d_json
    assert d_json["design"] == "Table 5 ADM"
    assert 0 < v.seats["xp1"].rms and 1 < v.seats["xp1"].crest_factor < 10


def test_a_permanent_step_needs_a_steady_force(plant) -> None:
    """State feedback on absolute displacements fights a permanent height change: after a
    5 cm step Table 5 ADM holds 515 N at the front, above the 500 N actuator (the rule
    fails it), and after a 4 cm step 410 N (it passes)."""
    d = make_design(plant, "adm")
    rng = np.random.default_rng(0)
    big = verify_design(plant, d.K, rng=rng, settings=VerifySettings(
        realisations=2, duration=20.0, events=(RoadEvent("step", height=0.05),)))
    assert big.events[0].steady_force[0] == pytest.approx(-515.4, rel=2e-3)
    assert not big.passes and "steady force f1" in big.reasons[-1]
    small = verify_design(plant, d.K, rng=rng, settings=VerifySettings(
        realisations=2, duration=20.0, events=(RoadEvent("step", height=0.04),)))
    assert small.events[0].steady_force[0] == pytest.approx(-410.2, rel=2e-3)
    assert small.passes, small.reasons


def test_bad_options(plant) -> None:
    d = make_design(plant, "adm")
    with pytest.raises(ParameterError, match="realisations"):
        verify_design(plant, d.K, rng=np.random.default_rng(0),
                      settings=VerifySettings(realisations=1))
    with pytest.raises(ParameterError, match="duration"):
        verify_design(plant, d.K, rng=np.random.default_rng(0),
                      settings=VerifySettings(duration=-1.0))

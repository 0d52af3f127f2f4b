"""The H2 SDP cross-check on the designs whose SDP once failed to solve."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from halfcar_tune.compute import h2_crosscheck as h2
from halfcar_tune.compute.evaluate import make_design
from halfcar_tune.model.scenario import Weights

# Trials of the default study (``tune(200)``, seed 0) whose SDP Clarabel abandoned with a
# NumericalError in passive-scaled coordinates; 185 is on the Pareto front.
FAILED_BEFORE = {
    185: dict(x=11.14725008022261, theta=0.032261683366918065, xp1=0.005487546119797014,
              xp2=0.03191965344498042, xt1=0.007549720766199797, xt2=285.48353886180894,
              xp1_acc=24.132837316716316, xp2_acc=192.178566940797, f1=1.1188928378827705,
              f2=0.6127567108412486),
    26: dict(x=0.001724869139758462, theta=16.002655847389867, xp1=0.004134868518089185,
             xp2=3.9516879218503616, xt1=394.3833508883483, xt2=170.73100717315324,
             xp1_acc=4.470851088626565, xp2_acc=262.9339505709784, f1=10.669196589400581,
             f2=0.09260672277886983),
    156: dict(x=11.14725008022261, theta=0.005971174798120434, xp1=0.0032561620572801923,
              xp2=11.77414186149879, xt1=0.5265704047426859, xt2=32.19233159515056,
              xp1_acc=55.56715722248477, xp2_acc=62.49598938452486, f1=44.04171295531297,
              f2=2.235881120082032),
    159: dict(x=0.0033341567154409244, theta=6.0630591691644895, xp1=6.855896664166474,
              xp2=1.5276899004669797, xt1=85.81187117708598, xt2=0.0011167292263663956,
              xp1_acc=0.266215534442214, xp2_acc=695.3495173645792, f1=6.863497293055944,
              f2=34.15103584448952),
}


@pytest.mark.parametrize("trial", sorted(FAILED_BEFORE))
def test_designs_that_failed_to_solve_agree_with_riccati(plant, trial: int) -> None:
    d = make_design(plant, "adm", Weights(**FAILED_BEFORE[trial]))
    r = h2.h2_crosscheck(plant, d)
    assert r.status == "optimal"
    assert r.gain_rel_diff < 1e-4
    assert r.cost_rel_diff < 1e-7


def test_preconditioning_by_the_design_cannot_pass_a_wrong_gain(plant) -> None:
    """The SDP is solved in coordinates that whiten the checked design's closed-loop
    covariance; its optimum does not depend on the coordinates, so a gain that is not the
    H2 optimum still shows as a gain difference of its own size."""
    d = make_design(plant, "adm")
    wrong = replace(d, K=d.K * 1.05)
    r = h2.h2_crosscheck(plant, wrong)
    assert r.status == "optimal"
    assert r.gain_rel_diff == pytest.approx(0.05 / 1.05, rel=1e-2)
    np.testing.assert_allclose(r.K_sdp, d.K, rtol=0, atol=1e-3 * np.abs(d.K).max())

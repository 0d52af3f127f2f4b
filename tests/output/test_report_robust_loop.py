"""The report shows, per verified design, its robustness measures, the cars within the
tolerances and a plot of the disk margin over frequency (issue 28 item 6)."""

from __future__ import annotations

import numpy as np
import pytest

from halfcar_tune.compute.evaluate import make_design, prepare
from halfcar_tune.output.report_robust_loop import (
    disk_margin_curves,
    robustness_table,
    tolerance_paragraph,
)
from halfcar_tune.study.verification.verify import VerifySettings, verify_design


@pytest.fixture(scope="module")
def verified():
    plant = prepare("paper")
    K = make_design(plant, "adm").K
    return verify_design(plant, K, rng=np.random.default_rng(0),
                         settings=VerifySettings(realisations=2, duration=2.0, events=(),
                                                 model_draws=4))


def test_the_table_holds_the_loops_figures(verified) -> None:
    table = robustness_table(verified)
    assert table is not None
    m = verified.robustness
    cells = {row[0]: row[1:] for row in table.rows}
    alpha = cells["disk margin alpha [-] (+-dB, +-deg, at Hz)"][0]
    assert alpha.startswith(f"{m.disk_margin.alpha:.3g} (+-")
    seat2 = cells["passenger_seat2: steady force [N]"]
    assert [float(x) for x in seat2] == pytest.approx([2223.0, -3685.0], abs=1.0)  # Table 5
    assert cells["actuator gain both x1.4: slowest decay [1/s]"][0] != ""


def test_the_tolerances_are_summarised(verified) -> None:
    para = tolerance_paragraph(verified)
    assert para is not None
    text = para.spans[0].text
    assert text.startswith("On 10 cars within the tolerances")  # 6 corners and 4 draws
    assert f": {verified.tolerance.passed} pass;" in text


def test_the_disk_margin_curve_reaches_its_least_value(verified) -> None:
    (f, curve), = disk_margin_curves({"t5": verified}).values()
    dm = verified.robustness.disk_margin
    assert f.shape == curve.shape and f.size > 50
    # the curve's least point is the margin, to the grid's bracketing
    assert curve.min() == pytest.approx(dm.alpha, rel=0.02)
    assert curve.min() >= dm.alpha * (1 - 1e-9)

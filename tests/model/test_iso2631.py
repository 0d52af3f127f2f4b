"""ISO 2631-1 Wk weighting against the standard's table."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from halfcar_tune.model.iso2631 import wk_filter, wk_gain

# ISO 2631-1:1997, Table 3, Wk weighting factors x 1000 at the nominal one-third-octave
# frequencies (the table's values are rounded to three figures).
WK_TABLE = {
    0.1: 31.2, 0.125: 48.6, 0.16: 79.0, 0.2: 121, 0.25: 182, 0.315: 263, 0.4: 352,
    0.5: 418, 0.63: 459, 0.8: 477, 1.0: 482, 1.25: 484, 1.6: 494, 2.0: 531, 2.5: 631,
    3.15: 804, 4.0: 967, 5.0: 1039, 6.3: 1054, 8.0: 1036, 10.0: 988, 12.5: 902, 16.0: 768,
    20.0: 636, 25.0: 513, 31.5: 405, 40.0: 314, 50.0: 246, 63.0: 186, 80.0: 132,
}


def test_wk_gain_matches_iso_table() -> None:
    f = np.array(list(WK_TABLE))
    expected = np.array(list(WK_TABLE.values())) / 1000
    # 1 % covers the table's rounding and its use of nominal band frequencies
    assert_allclose(wk_gain(f), expected, rtol=0.01)


def test_wk_filter_is_stable_and_strictly_proper() -> None:
    wk = wk_filter()
    assert wk.A.shape == (8, 8)
    assert np.max(np.linalg.eigvals(wk.A).real) < 0
    assert wk.D == 0
    assert wk_gain([1e4])[0] < 1e-3  # band-limited above 100 Hz
    assert wk_gain([1e-3])[0] < 1e-3  # and below 0.4 Hz


@pytest.mark.parametrize("f", [0.5, 5.0, 50.0])
def test_wk_realisation_matches_product_of_sections(f: float) -> None:
    from halfcar_tune.model.iso2631 import WK_SECTIONS

    s = 2j * np.pi * f
    h = 1.0
    for (b2, b1, b0), (a1, a0) in WK_SECTIONS:
        h *= (b2 * s**2 + b1 * s + b0) / (s**2 + a1 * s + a0)
    assert_allclose(wk_filter().frequency_response([f])[0], h, rtol=1e-10)

"""The spectrum of the sampled road profile: the continuous one folded about Nyquist."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.signal import welch

from halfcar_tune.errors import ParameterError
from halfcar_tune.model.road import RoadParams, generate_profile


@pytest.mark.parametrize("spacing", [0.04, 0.2, 1.0])
def test_sampled_psd_is_the_folded_continuous_psd(spacing: float) -> None:
    road = RoadParams(speed=20.0, gd_n0=16e-6)
    ns = 1 / spacing
    n = np.linspace(0.01, ns / 2, 40)
    k = np.arange(-200_000, 200_001)
    folded = np.array([road.spatial_psd(np.abs(x + k * ns)).sum() for x in n])
    # the terms beyond |k| = 2e5 add at most 2 (n / ns)^2 / 2e5 = 2.5e-6 of the sum
    np.testing.assert_allclose(road.sampled_psd(n, spacing), folded, rtol=1e-5)


def test_sampled_psd_integrates_to_the_variance() -> None:
    road = RoadParams(speed=20.0, gd_n0=16e-6)
    dx = 0.2
    total, _ = quad(lambda x: float(road.sampled_psd(x, dx)), 0, 0.5 / dx, limit=200)
    assert total == pytest.approx(road.variance, rel=1e-8)


def test_sampled_psd_at_nyquist_is_pi_squared_over_four() -> None:
    """Far above n00 the fold at the Nyquist frequency sums (1 / (2k + 1))^2 over all k."""
    road = RoadParams(speed=20.0, gd_n0=16e-6, n00=1e-4)
    dx = 0.04
    ratio = road.sampled_psd(0.5 / dx, dx) / road.spatial_psd(0.5 / dx)
    assert ratio == pytest.approx(math.pi**2 / 4, rel=1e-4)


def test_welch_of_a_generated_profile_follows_the_sampled_psd() -> None:
    """The rise of the Welch estimate above Gd(n) near Nyquist is aliasing, not an error of
    the generator: at dx = 0.2 m the estimate is 1.75 Gd at 2 cycle/m, as the folded PSD."""
    road = RoadParams(speed=20.0, gd_n0=16e-6)
    prof = generate_profile(road, wheelbase=2.984, duration=1000.0, dt=0.01,
                            rng=np.random.default_rng(3))
    dx = prof.speed * prof.dt
    n, pxx = welch(prof.y1, fs=1 / dx, nperseg=2**12)
    for lo, hi in ((0.05, 0.2), (0.5, 1.0), (1.0, 1.5), (1.5, 2.0), (2.0, 2.5)):
        band = (n >= lo) & (n < hi)
        ratio = pxx[band].mean() / road.sampled_psd(n[band], dx).mean()
        assert ratio == pytest.approx(1.0, abs=0.06), (lo, hi)
    band = (n >= 1.8) & (n < 2.2)
    assert road.sampled_psd(n[band], dx).mean() / road.spatial_psd(n[band]).mean() > 1.6


def test_sampled_psd_needs_a_positive_spacing() -> None:
    with pytest.raises(ParameterError, match="spacing must be positive"):
        RoadParams().sampled_psd(1.0, 0.0)

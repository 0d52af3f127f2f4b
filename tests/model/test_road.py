"""ISO 8608 road: class tables, spectrum, generated profiles, delay and Pade approximation."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import quad
from scipy.signal import welch

from halfcar_tune.compute.augmented import pade_delay
from halfcar_tune.model.road import (
    ISO8608_CLASSES,
    PAPER_TABLE1_CLASSES,
    RoadParams,
    generate_profile,
    iso8608_psd,
)


def test_class_tables_are_kept_apart() -> None:
    assert ISO8608_CLASSES["D"].mean == pytest.approx(1024e-6)
    assert PAPER_TABLE1_CLASSES["D"].mean == pytest.approx(256e-6)
    for k in "ABCDEFGH":  # docs/paper-notes.md §5: the paper's are the standard's / 4
        assert PAPER_TABLE1_CLASSES[k].mean == pytest.approx(ISO8608_CLASSES[k].mean / 4)
        c = ISO8608_CLASSES[k]
        assert c.upper == pytest.approx(4 * c.lower) or c.lower == 0
    assert RoadParams(gd_n0=256e-6).roughness_class(PAPER_TABLE1_CLASSES) == "D"
    assert RoadParams(gd_n0=256e-6).roughness_class(ISO8608_CLASSES) == "C"


def test_iso_psd_law() -> None:
    n = np.array([0.05, 0.1, 0.2, 1.0])
    assert_allclose(iso8608_psd(n, 1e-4), 1e-4 * (n / 0.1) ** -2, rtol=1e-14)
    # the shaped spectrum tends to the ISO law well above n00
    road = RoadParams(gd_n0=1e-4)
    assert road.spatial_psd(2.0) == pytest.approx(iso8608_psd(2.0, 1e-4), rel=2e-4)


def test_paper_table2_road_has_12_mm_std() -> None:
    road = RoadParams(speed=20.0, gd_n0=256e-6, n0=0.1, n00=0.0279)
    assert road.std == pytest.approx(0.012, rel=2e-3)
    # closed form against quadrature of the PSD, and against the shaping filter W / (2a)
    var, _ = quad(road.spatial_psd, 0, np.inf, limit=200)
    assert road.variance == pytest.approx(var, rel=1e-8)
    assert road.variance == pytest.approx(road.noise_intensity / (2 * road.pole), rel=1e-12)


@pytest.mark.parametrize("seed", [3, 11])
def test_generated_profile_matches_the_spectrum(seed: int) -> None:
    road = RoadParams(speed=20.0, gd_n0=256e-6, n0=0.1, n00=0.0279)
    # 160 km: the lowest third-octave band (0.011 to 0.014 cycle/m) then holds a
    # bandwidth-length product of about 450, a standard error of about 5 %, so +-15 % is 3 sigma
    prof = generate_profile(road, wheelbase=2.984, duration=8000.0, dt=2e-3,
                            rng=np.random.default_rng(seed))
    dx = road.speed * prof.dt
    n, pxx = welch(prof.y1, fs=1 / dx, nperseg=2**14, detrend=False)
    target = road.spatial_psd(n)
    # third-octave bands over the ISO 8608 range 0.011 to 2.83 cycle/m
    edges = 0.011 * 2 ** (np.arange(0, 25) / 3)
    edges = edges[edges <= 2.83]
    for lo, hi in itertools.pairwise(edges):
        band = (n >= lo) & (n < hi)
        ratio = pxx[band].mean() / target[band].mean()
        assert abs(ratio - 1) < 0.15, (lo, hi, ratio)
    # standard deviation: the error of a 160 km record is about 1 % (correlation length 5.7 m)
    assert np.std(prof.y1) == pytest.approx(road.std, rel=0.04)


def test_rear_wheel_sees_the_front_profile_delayed() -> None:
    road = RoadParams()
    prof = generate_profile(road, wheelbase=2.984, duration=5.0, dt=1e-3,
                            rng=np.random.default_rng(0))
    k = prof.delay_steps
    assert k * prof.dt == pytest.approx(2.984 / road.speed, rel=1e-12)
    assert prof.dt <= 1e-3
    assert_allclose(prof.y2[k:], prof.y1[:-k], rtol=0, atol=0)


@pytest.mark.parametrize("order", [2, 4, 6, 10])
def test_pade_matches_python_control(order: int) -> None:
    import control

    tau = 0.1492
    num, den = control.pade(tau, order)
    ss = pade_delay(tau, order)
    f = np.array([0.1, 1.0, 3.0, 10.0, 30.0])
    s = 2j * np.pi * f
    ref = np.polyval(num, s) / np.polyval(den, s)
    assert_allclose(ss.frequency_response(f), ref, rtol=1e-6)
    # an all-pass: unit gain at every frequency
    assert_allclose(np.abs(ss.frequency_response(np.geomspace(0.01, 1e3, 40))), 1.0, rtol=1e-6)


def test_pade_phase_accuracy_at_low_frequency() -> None:
    tau = 0.1492
    f = np.array([0.1, 1.0, 3.0])
    h = pade_delay(tau, 10).frequency_response(f)
    assert_allclose(h, np.exp(-2j * math.pi * f * tau), atol=1e-6)

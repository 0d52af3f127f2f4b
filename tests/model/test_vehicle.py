"""The half-car model: derivation against the printed Eq. (1), symmetry, statics and modes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from halfcar_tune.errors import ParameterError
from halfcar_tune.model.vehicle import (
    VehicleParams,
    build_half_car,
    natural_frequencies,
    static_deflection,
)

P = VehicleParams()
CAR = build_half_car(P)


def printed_eq1(p: VehicleParams):
    """Eq. (1) exactly as printed: (K_rows, C_rows, Bq_rows, Ky, Cy) as coefficient arrays of
    the accelerations (already divided by the masses). Order q = [x, th, xp1, xp2, xt1, xt2]."""
    m, Ip = p.m, p.I_p
    k1, k2, kp1, kp2, kt1, kt2 = p.k1, p.k2, p.k_p1, p.k_p2, p.k_t1, p.k_t2
    c1, c2, cp1, cp2, ct1, ct2 = p.c1, p.c2, p.c_p1, p.c_p2, p.c_t1, p.c_t2
    b1, b2, d1, d2 = p.b1, p.b2, p.d1, p.d2
    # acceleration = Kd q + Cd q' + Bd u + Kyd y + Cyd y'

    def coupling(s1: float, s2: float, sp1: float, sp2: float, st1: float, st2: float
                 ) -> np.ndarray:
        """The same Newton-Euler rows for springs (Kd) and dampers (Cd)."""
        return np.array([
            [-(s1 + s2 + sp1 + sp2) / m, -(s1 * b1 - s2 * b2 + sp1 * d1 - sp2 * d2) / m,
             sp1 / m, sp2 / m, s1 / m, s2 / m],
            [-(s1 * b1 - s2 * b2 + sp1 * d1 - sp2 * d2) / Ip,
             -(s1 * b1**2 + s2 * b2**2 + sp1 * d1**2 + sp2 * d2**2) / Ip,
             -sp1 * d1 / Ip, sp2 * d2 / Ip, -s1 * b1 / Ip, s2 * b2 / Ip],
            [sp1 / p.m_p1, sp1 * d1 / p.m_p1, -sp1 / p.m_p1, 0, 0, 0],
            [sp2 / p.m_p2, -sp2 * d2 / p.m_p2, 0, -sp2 / p.m_p2, 0, 0],
            [s1 / p.m_t1, s1 * b1 / p.m_t1, 0, 0, -(s1 + st1) / p.m_t1, 0],
            [s2 / p.m_t2, -s2 * b2 / p.m_t2, 0, 0, 0, -(s2 + st2) / p.m_t2],
        ])

    Kd = coupling(k1, k2, kp1, kp2, kt1, kt2)
    Cd = coupling(c1, c2, cp1, cp2, ct1, ct2)
    Bd = np.array([[1 / m, 1 / m], [b1 / Ip, -b2 / Ip], [0, 0], [0, 0],
                   [-1 / p.m_t1, 0], [0, -1 / p.m_t2]])
    Kyd = np.zeros((6, 2))
    Kyd[4, 0], Kyd[5, 1] = kt1 / p.m_t1, kt2 / p.m_t2
    Cyd = np.zeros((6, 2))
    Cyd[4, 0], Cyd[5, 1] = ct1 / p.m_t1, ct2 / p.m_t2
    return Kd, Cd, Bd, Kyd, Cyd


def ours():
    A, B, G = CAR.A, CAR.B, CAR.G
    return A[6:, :6], A[6:, 6:], B[6:], G[6:, :2], G[6:, 2:]


def test_stiffness_and_damping_are_symmetric() -> None:
    assert_allclose(CAR.K, CAR.K.T, rtol=0, atol=1e-9 * np.abs(CAR.K).max())
    assert_allclose(CAR.C, CAR.C.T, rtol=0, atol=1e-9 * np.abs(CAR.C).max())
    # positive definite stiffness (the car rests on its tyres)
    assert np.linalg.eigvalsh(CAR.K).min() > 0


@pytest.mark.parametrize("row", [0, 2, 3, 4, 5], ids=["x", "xp1", "xp2", "xt1", "xt2"])
def test_rows_other_than_pitch_equal_the_printed_equation(row: int) -> None:
    for mine, printed in zip(ours(), printed_eq1(P), strict=True):
        assert_allclose(mine[row], printed[row], rtol=1e-12, atol=1e-12)


def test_pitch_row_differs_only_by_the_noted_sign_errors() -> None:
    Kd, Cd, Bd, Kyd, Cyd = printed_eq1(P)
    mK, mC, mB, mKy, mCy = ours()
    flipped = [2, 3, 4, 5]  # xp1, xp2, xt1, xt2 (docs/paper-notes.md §1)
    same = [0, 1]
    assert_allclose(mK[1, same], Kd[1, same], rtol=1e-12)
    assert_allclose(mC[1, same], Cd[1, same], rtol=1e-12)
    assert_allclose(mK[1, flipped], -Kd[1, flipped], rtol=1e-12)
    assert_allclose(mC[1, flipped], -Cd[1, flipped], rtol=1e-12)
    assert_allclose(mB[1], Bd[1], rtol=1e-12)
    assert_allclose(mKy[1], Kyd[1], atol=0)
    assert_allclose(mCy[1], Cyd[1], atol=0)
    # and the printed pitch row is not symmetric with the printed bounce/seat/axle rows
    Kfull = Kd * np.diag(CAR.M)[:, None]
    assert not np.allclose(Kfull, Kfull.T)


def test_rigid_lift_needs_no_force() -> None:
    """Raising both road inputs by h lifts every vertical coordinate by h (pitch stays 0, it is
    an angle) and is an equilibrium with zero actuator force."""
    h = 0.037
    lift = h * np.array([1, 0, 1, 1, 1, 1.0])
    q = np.linalg.solve(CAR.K, CAR.Ky @ np.array([h, h]))
    assert_allclose(q, lift, rtol=1e-12, atol=1e-15)
    # in state space: x = [lift, 0] is an equilibrium with u = 0 and w = [h, h, 0, 0]
    x = np.concatenate([lift, np.zeros(6)])
    xdot = CAR.A @ x + CAR.G @ np.array([h, h, 0, 0])
    assert_allclose(xdot, 0, atol=1e-12)


def test_undamped_modes_in_expected_bands() -> None:
    """Exact values with the Nomenclature: 0.7097, 0.9956 Hz (body); 2.2152, 2.2881 Hz
    (seats); 4.6653, 7.0371 Hz (axle hop)."""
    f, shapes = natural_frequencies(CAR)
    assert_allclose(f, [0.7097, 0.9956, 2.2152, 2.2881, 4.6653, 7.0371], atol=5e-5)
    assert 0.5 < f[0] < f[1] < 1.5
    assert 2.0 < f[2] < f[3] < 2.5
    assert 4.0 < f[4] < f[5] < 8.0
    # the axle modes are dominated by the axle coordinates
    for j in (4, 5):
        energy = shapes[:, j] ** 2 * np.diag(CAR.M)
        assert energy[4:].sum() / energy.sum() > 0.9


def test_static_deflection_balances_weight() -> None:
    s = static_deflection(CAR)
    total = (P.m + P.m_p1 + P.m_p2 + P.m_t1 + P.m_t2) * 9.80665
    assert_allclose(s["load1"] + s["load2"], total, rtol=1e-10)
    # moment balance about the body centre of mass: the seats' weights act at d1 and -d2
    body_side = (s["load1"] - (P.m_t1) * 9.80665) * P.b1 - (s["load2"] - P.m_t2 * 9.80665) * P.b2
    seats = (P.m_p1 * P.d1 - P.m_p2 * P.d2) * 9.80665
    assert_allclose(body_side, seats, rtol=1e-9)
    assert s["tyre1"] > 0 and s["tyre2"] > 0


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("m", -1.0, "m must be positive"),
        ("I_p", 0.0, "I_p must be positive"),
        ("k_t1", math.nan, "k_t1 must be finite"),
        ("c1", -5.0, "c1 must be non-negative"),
        ("b2", math.inf, "b2 must be finite"),
        ("m_p1", "75", "m_p1 must be a number"),
        ("d1", True, "d1 must be a number"),
    ],
)
def test_bad_parameters_name_the_field(field: str, value: object, match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        VehicleParams(**{field: value})  # type: ignore[arg-type]


def test_zero_damping_is_allowed() -> None:
    car = build_half_car(VehicleParams(c_t1=0.0, c_t2=0.0))
    assert np.all(car.G[:, 2:] == 0)

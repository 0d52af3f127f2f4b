"""Disk margins and the slowest mode, against python-control and slycot, a closed form, and the
eigenvalues of the loop perturbed by the gains the margin guarantees."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from halfcar_tune.compute import margins as mg
from halfcar_tune.compute.evaluate import make_design, prepare
from halfcar_tune.compute.lqg import lqg_design
from halfcar_tune.compute.lqg_statistics import closed_loop
from halfcar_tune.study.problem.objectives import lqg_problem, sampled_plant

control = pytest.importorskip("control")


@pytest.fixture(scope="module")
def lqg():
    plant = prepare("paper-sensors")
    sp = sampled_plant(plant)
    return sp, lqg_design(sp, lqg_problem(plant, "adm", plant.scenario.weights))


def _split(sp, ctrl):
    """The loop with the plant input explicit: plant [z, a[k-1]], controller, as matrices."""
    nz, nu = sp.Gam.shape
    Ap = np.zeros((nz + nu, nz + nu))
    Ap[:nz, :nz] = sp.Phi
    Bp = np.vstack([sp.Gam, np.eye(nu)])
    Cp = np.hstack([sp.Cy, sp.Dy])
    return Ap, Bp, Cp, ctrl.apply_row


def _perturbed_radius(sp, ctrl, gains) -> float:
    Ap, Bp, Cp, Cc = _split(sp, ctrl)
    G = np.diag(gains)
    Acl = np.block([[Ap, Bp @ G @ Cc], [ctrl.B @ Cp, ctrl.A]])
    return float(np.abs(np.linalg.eigvals(Acl)).max())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_mu_of_two_scalars_equals_slycot(seed: int) -> None:
    slycot = pytest.importorskip("slycot", reason="slycot (dev extra) checks mu")
    rng = np.random.default_rng(seed)
    for _ in range(50):
        M = rng.normal(size=(2, 2)) + 1j * rng.normal(size=(2, 2))
        M *= 10 ** rng.uniform(-2, 2, size=(2, 2))
        ub = slycot.ab13md(M, np.array([1, 1]), np.array([2, 2]))[0]
        assert mg.mu_diagonal(M[None])[0] == pytest.approx(ub, rel=1e-6)
        # mu lies between the spectral radius and the largest singular value
        assert mg.mu_diagonal(M[None])[0] <= np.linalg.norm(M, 2) * (1 + 1e-12)
        assert mg.mu_diagonal(M[None])[0] >= np.abs(np.linalg.eigvals(M)).max() * (1 - 1e-12)


def test_siso_closed_forms() -> None:
    """L = k / (s (s + 1)) (x' = A x + B u, u = -K x with A = [[0, 1], [0, -1]]):
    S - 1/2 = (s^2 + s - k) / (2 (s^2 + s + k)), largest at w = sqrt(k), where it is
    sqrt(4 k + 1) / 2, so alpha = 2 / sqrt(4 k + 1); L = k / (s + 1): |S - 1/2| rises to 1/2
    at infinite frequency, alpha = 2."""
    k = 4.0
    A, B = np.array([[0.0, 1.0], [0.0, -1.0]]), np.array([[0.0], [1.0]])
    dm = mg.disk_margin(mg.state_feedback_loop(A, B, np.array([[k, 0.0]])), stable=True,
                        f_min=1e-4, f_max=1e2)
    assert dm.alpha == pytest.approx(2 / math.sqrt(4 * k + 1), rel=1e-8)
    assert dm.frequency == pytest.approx(math.sqrt(k) / (2 * math.pi), rel=1e-3)
    dm = mg.disk_margin(mg.state_feedback_loop(np.array([[-1.0]]), np.array([[1.0]]),
                                               np.array([[k]])),
                        stable=True, f_min=1e-6, f_max=1e4)
    assert dm.alpha == pytest.approx(2.0, rel=1e-6)


def test_state_feedback_margin_equals_python_control(plant) -> None:
    d = make_design(plant, "adm", plant.scenario.weights)
    car = plant.car
    mine = mg.disk_margin(mg.state_feedback_loop(car.A, car.B, d.K), stable=True,
                          f_min=1e-3, f_max=1e3, points=400)
    L = control.ss(car.A, car.B, d.K, np.zeros((2, 2)))
    omega = 2 * np.pi * np.geomspace(1e-3, 1e3, 4000)
    if not hasattr(control, "disk_margins"):
        pytest.skip("python-control without disk_margins")
    try:
        ref, gm, pm = control.disk_margins(L, omega)
    except control.ControlMIMONotImplemented:
        pytest.skip("python-control's MIMO disk margin needs slycot (dev extra)")
    assert mine.alpha == pytest.approx(ref, rel=2e-4)  # its grid, our refined minimum
    assert mine.alpha <= ref * (1 + 1e-9)
    assert mine.gain_db == pytest.approx(gm, rel=5e-4)
    assert mine.phase_deg == pytest.approx(pm, rel=5e-4)
    # Table 5's state feedback: a sound loop (issue 28: +-9 to +-16 dB for every offered one)
    assert 9.0 < mine.gain_db < 17.0


def test_lqg_margin_equals_python_control_and_the_perturbed_eigenvalues(lqg) -> None:
    sp, ctrl = lqg
    mine = mg.disk_margin(mg.sampled_loop(sp, ctrl), stable=True, f_min=1e-4,
                          f_max=0.499 / sp.sample_time, points=600)
    Ap, Bp, Cp, Cc = _split(sp, ctrl)
    T = sp.sample_time
    L = -(control.ss(ctrl.A, ctrl.B, Cc, np.zeros((2, Cp.shape[0])), T)
          * control.ss(Ap, Bp, Cp, 0, T))
    try:
        ref, _, _ = control.disk_margins(L, 2 * np.pi * np.geomspace(1e-4, 249.5, 800))
    except control.ControlMIMONotImplemented:
        ref = None
    if ref is not None:
        assert mine.alpha == pytest.approx(ref, rel=1e-3)
    # the split loop is the loop that runs: its eigenvalues are the closed loop's, plus the
    # two of the applied-force memory at 0
    Acl, *_ = closed_loop(sp, ctrl)
    nominal = _perturbed_radius(sp, ctrl, [1.0, 1.0])
    assert nominal == pytest.approx(float(np.abs(np.linalg.eigvals(Acl)).max()), abs=1e-9)
    # every simultaneous gain inside the guaranteed range keeps it stable
    low, high = mine.gain_range
    for g in ([low, low], [high, high], [low, high], [high, low]):
        shrunk = [1 + 0.98 * (x - 1) for x in g]
        assert _perturbed_radius(sp, ctrl, shrunk) < 1.0, g
    # Table 5's LQG: almost no margin (issue 28: +0.23 % actuator gain destabilises #197)
    assert mine.alpha < 0.01
    assert _perturbed_radius(sp, ctrl, [1.05, 1.05]) > 1.0


def test_an_unstable_loop_has_no_margin() -> None:
    dm = mg.disk_margin(mg.state_feedback_loop(np.array([[1.0]]), np.array([[1.0]]),
                                               np.array([[0.5]])),
                        stable=False, f_min=1e-3, f_max=1e3)
    assert dm.alpha == 0.0 and dm.gain_db == 0.0 and dm.phase_deg == 0.0


def test_gain_range_of_the_issue_limit() -> None:
    """alpha 2/3: gains 1/2 to 2 (+-6.02 dB) and +-36.87 deg at once; the issue's 0.67 is it
    rounded up (+-6.05 dB, +-37.04 deg)."""
    low, high, phase = mg.disk_gain_range(2 / 3)
    assert (low, high) == pytest.approx((0.5, 2.0), rel=1e-12)
    assert phase == pytest.approx(math.degrees(2 * math.atan(1 / 3)), rel=1e-12)
    low, high, phase = mg.disk_gain_range(0.67)
    assert 20 * math.log10(high) == pytest.approx(6.05, abs=0.005)
    assert phase == pytest.approx(37.04, abs=0.005)


def test_slowest_time_constants(lqg) -> None:
    assert mg.slowest_time_constant(np.array([-2.0, -0.25 + 3j, -0.25 - 3j])) == 4.0
    assert mg.slowest_time_constant(np.array([-1.0, 0.1])) == math.inf
    T = 0.01
    assert mg.slowest_time_constant_discrete(np.array([math.exp(-T / 3.0), 0.1]), T) == \
        pytest.approx(3.0, rel=1e-12)
    sp, ctrl = lqg
    Acl, *_ = closed_loop(sp, ctrl)
    tau = mg.slowest_time_constant_discrete(np.linalg.eigvals(Acl), sp.sample_time)
    assert tau == pytest.approx(7.98, abs=0.02)  # issue 28: the filter's height estimate


def test_disk_margin_finds_the_lower_of_two_near_equal_dips() -> None:
    """A gain whose curve 1/mu has two dips within 0.4 % of each other (4.2 and 6.1 Hz):
    the margin is the lower dip's, to a dense grid's accuracy. Before the fix only the grid's
    least point was refined, so the other dip stood at its coarse grid value and the margin
    was overstated (0.67141 against a true 0.67133), and jumped by 1.4e-3 in the constraint
    under a gain change of 1e-6 (which dip the grid favoured flipped)."""
    from pathlib import Path

    data = json.loads((Path(__file__).parent.parent / "data" / "two_dip_gain.json").read_text())
    K = np.array(data["K"])
    car = prepare("paper").car
    loop = mg.state_feedback_loop(car.A, car.B, K)
    dm = mg.disk_margin(loop, stable=True, f_min=1e-3, f_max=1e3)
    f = np.geomspace(1e-3, 1e3, 400_000)
    dense = float(mg._balanced_inverse_mu(loop(f)).min())
    assert dm.alpha <= dense * (1 + 1e-6)
    assert dm.alpha >= dense * (1 - 1e-4)  # a true minimum, not below the curve
    # and continuous in the gain: a change of 1e-6 of one entry moves it by less than 1e-5
    K2 = K.copy()
    K2[0, 0] *= 1 + 1e-6
    moved = mg.disk_margin(mg.state_feedback_loop(car.A, car.B, K2), stable=True,
                        f_min=1e-3, f_max=1e3).alpha
    assert abs(moved - dm.alpha) < 1e-5

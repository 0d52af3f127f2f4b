"""The fixed-structure output-feedback reference of issue 28
(:mod:`halfcar_tune.compute.fixed_structure`): its static gain, its passive limit, its
discretisation, the tuned gains of ``tests/data/fixed_structure_gains.json`` under the
project's measures, and their disk margin recomputed with python-control."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from halfcar_tune.compute.evaluate import evaluate_design, make_design, prepare
from halfcar_tune.compute.fixed_structure import (
    FixedStructureGains,
    continuous_filter,
    equivalent_state_gain,
    fixed_structure_controller,
)
from halfcar_tune.compute.lqg_statistics import evaluate_lqg
from halfcar_tune.compute.static import controller_dc_gain
from halfcar_tune.errors import ParameterError
from halfcar_tune.model.scenario import TABLE3_VARIABLES
from halfcar_tune.study.problem import objectives as ob
from tests.helpers import independent_disk_margin

GAINS = Path(__file__).resolve().parents[1] / "data" / "fixed_structure_gains.json"

SOME = FixedStructureGains(sky_body=(3000.0, 2500.0), sky_seat=(-1200.0, 800.0),
                           rel_damping=(400.0, -300.0), pitch=(700.0, 900.0),
                           travel_stiffness=1.0e4, washout=0.3, derivative=30.0)
"""Every gain nonzero, both signs."""


@pytest.fixture(scope="module")
def car():
    plant = prepare("paper-sensors")
    return plant, ob.sampled_plant(plant)


@pytest.fixture(scope="module")
def tuned():
    data = json.loads(GAINS.read_text())
    return data, FixedStructureGains.from_dict(data["gains"])


def _response(Ac, Bc, Cc, Dc, z):
    return Cc @ np.linalg.solve(z * np.eye(Ac.shape[0]) - Ac, Bc) + Dc


def test_the_static_gain_is_zero_but_the_travel_stiffness(car) -> None:
    """From every sensor to the command and to the force applied (the buffer's end), the
    static gain is zero but ``-k_t`` from each travel sensor to its own axle: 1e-9 of the
    column's gain at 1 Hz."""
    _, sp = car
    c = fixed_structure_controller(sp, SOME)
    names = sp.meas.names
    z1 = np.exp(2j * np.pi * 1.0 * sp.sample_time)
    for Cc, Dc in ((c.C, c.D), (c.apply_row, np.zeros_like(c.D))):
        K0 = controller_dc_gain(c.A, c.B, Cc, Dc)
        scale = np.abs(_response(c.A, c.B, Cc, Dc, z1)).max(axis=0)
        want = np.zeros_like(K0)
        want[0, names.index("travel1")] = want[1, names.index("travel2")] = -1.0e4
        assert np.all(np.abs(K0 - want) <= 1e-9 * np.maximum(scale, 1e4)), K0
        # and the rate sensors' columns are not zero at 1 Hz: the test tests something
        for s in ("body_acc1", "body_acc2", "seat_acc1", "seat_acc2", "pitch_rate"):
            assert scale[names.index(s)] > 1.0


def test_the_tustin_filter_is_the_continuous_structure(car) -> None:
    """The command path (without the buffer) at 0.5, 2 and 10 Hz is the continuous structure
    of the module docstring, evaluated by hand, within the bilinear transform's frequency
    warping (``(w T)^2 / 12`` relative, 4e-4 at 10 Hz)."""
    _, sp = car
    c = fixed_structure_controller(sp, SOME)
    nf = continuous_filter(SOME, sp.meas.names)[0].shape[0]
    idx = {n: i for i, n in enumerate(sp.meas.names)}
    T = sp.sample_time
    w = 2 * math.pi * SOME.washout
    tau = 1 / (2 * math.pi * SOME.derivative)
    for f in (0.5, 2.0, 10.0):
        z = np.exp(2j * np.pi * f * T)
        # the continuous frequency the bilinear transform maps onto z
        s = 2 / T * (z - 1) / (z + 1)
        Kd = _response(c.A[:nf, :nf], c.B[:nf], c.C[:, :nf], c.D, z)
        integ = s / (s + w) ** 2
        hp2 = (s / (s + w)) ** 2
        deriv = s / (tau * s + 1)
        want = np.zeros((2, len(idx)), dtype=complex)
        for i, sign in ((0, 1.0), (1, -1.0)):
            want[i, idx[f"body_acc{i + 1}"]] = -SOME.sky_body[i] * integ
            want[i, idx[f"seat_acc{i + 1}"]] = -SOME.sky_seat[i] * integ
            want[i, idx[f"travel{i + 1}"]] = (-SOME.rel_damping[i] * deriv
                                              - SOME.travel_stiffness)
            want[i, idx["pitch_rate"]] = -sign * SOME.pitch[i] * hp2
        np.testing.assert_allclose(Kd, want, rtol=1e-12, atol=1e-9 * np.abs(want).max())
        # and against the unwarped frequency, the discretisation error is small
        s_true = 2j * np.pi * f
        true_integ = s_true / (s_true + w) ** 2
        assert abs(integ / true_integ - 1) < (2 * math.pi * f * T) ** 2 / 12 * 1.5


def test_all_gains_zero_is_the_passive_car(car) -> None:
    """With every gain zero the sampled loop is the passive car: its x90 at the sample
    instants are the passive design's continuous ones (a stationary process has the same
    variance at every instant; both come from the same augmented model) to 1e-6 relative
    (measured: 4e-7 on the rear tyre, whose road arrives through the Pade delay, 2e-9 or
    less elsewhere), and the forces are zero."""
    plant, sp = car
    ev = evaluate_lqg(sp, fixed_structure_controller(sp, FixedStructureGains()))
    passive = evaluate_design(plant, make_design(plant, "passive"))
    ref = dict(passive.x90)
    for v in TABLE3_VARIABLES:
        if v in ("f1", "f2"):
            assert ev.x90[v] == 0.0 and ref[v] == 0.0
        else:
            assert ev.x90[v] == pytest.approx(ref[v], rel=1e-6), v
    for v in ("travel1", "travel2", "tyre1", "tyre2"):
        assert ev.x90[v] == pytest.approx(ref[v], rel=1e-6), v


def test_the_buffer_delays_the_command(car) -> None:
    """The force applied is the command of ``delay_samples`` samples before, and the force the
    accelerometers see one more sample before: a command pulse shows in ``apply_row`` one
    sample later and in ``held_row`` two."""
    _, sp = car
    c = fixed_structure_controller(sp, SOME)
    assert sp.delay_samples == 1 and c.buffer == 2 and not c.plain
    y = np.zeros((6, len(sp.meas.names)))
    y[0, sp.meas.names.index("travel1")] = 1e-3
    xc = np.zeros(c.A.shape[0])
    u, applied, held = [], [], []
    for k in range(6):
        applied.append(c.apply_row @ xc)
        held.append(c.held_row @ xc)
        u.append(c.C @ xc + c.D @ y[k])
        xc = c.A @ xc + c.B @ y[k]
    np.testing.assert_allclose(np.array(applied)[1:], np.array(u)[:-1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.array(held)[2:], np.array(u)[:-2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(c.simulate(y), np.array(u), rtol=0, atol=1e-12)


def test_the_equivalent_state_gain(car) -> None:
    """``equivalent_state_gain`` is the structure on the true velocities: the command of the
    ideal sensors, checked on the sensor rows of the plant for a random state."""
    _, sp = car
    K = equivalent_state_gain(sp, SOME)
    x = np.random.default_rng(1).standard_normal(12)
    q, qd = x[:6], x[6:]
    t = sp.Cy[:2, :6] @ q
    td = sp.Cy[:2, :6] @ qd
    b1, b2 = sp.plant.car.params.b1, sp.plant.car.params.b2
    body = np.array([qd[0] + b1 * qd[1], qd[0] - b2 * qd[1]])
    seat = qd[2:4]
    f = (-np.array(SOME.sky_body) * body - np.array(SOME.sky_seat) * seat
         - np.array(SOME.rel_damping) * td - SOME.travel_stiffness * t
         - np.array([1.0, -1.0]) * np.array(SOME.pitch) * qd[1])
    np.testing.assert_allclose(-K @ x, f, rtol=1e-12)


def test_bad_gains_and_sensors_are_refused(car) -> None:
    _, sp = car
    with pytest.raises(ParameterError, match="washout"):
        FixedStructureGains(washout=0.0)
    with pytest.raises(ParameterError, match="two values"):
        FixedStructureGains(sky_body=(1.0,))  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="unknown"):
        FixedStructureGains.from_dict({"skyhook": 1.0})
    assert FixedStructureGains.from_dict(SOME.to_dict()) == SOME
    fewer = replace(sp, meas=replace(sp.meas, names=(*sp.meas.names[:-1], "axle_acc1")))
    with pytest.raises(ParameterError, match="pitch_rate"):
        fixed_structure_controller(fewer, SOME)


def test_the_tuned_gains_are_feasible_at_their_comfort(car, tuned) -> None:
    """The stored gains meet every constraint the search holds its LQG designs to
    (``measure_lqg_controller`` on paper-sensors, the ``[robustness]`` limits included) and
    reach the stored comfort (1e-6 relative), below issue 28's 0.45."""
    plant, sp = car
    data, gains = tuned
    m = ob.measure_lqg_controller(plant, sp, fixed_structure_controller(sp, gains))
    assert m.feasible, {k: v for k, v in m.constraints.items() if v > 0}
    assert m.comfort == pytest.approx(data["comfort"], rel=1e-6)
    assert m.comfort <= 0.45
    assert set(m.constraints) == set(data["constraints"])
    assert "disk_margin" in m.constraints and "saturation:f1" in m.constraints


def test_the_disk_margin_agrees_with_python_control(car, tuned) -> None:
    """The tuned loop built independently in python-control, as the export's disk-margin test
    does: the plant as a discrete system of state ``[z, a[k-1]]`` (``y = Cy z + Dy a[k-1]``),
    the controller from the sensors to the force applied (``apply_row``), each evaluated by
    python-control at ``z = exp(j 2 pi f T)`` and multiplied, ``L = -K(z) P(z)``; the balanced
    disk margin ``1 / mu(S - I/2)``, ``S = (I + L)^-1``, with mu from slycot's AB13MD (exact for
    two complex scalar blocks). At the project's dip it agrees with the project's disk margin
    to 1e-6, and on a 300-point grid none is smaller (1e-6).

    (python-control's own ``disk_margins`` on the series system ``-(K * P)`` is not used: on
    this loop, whose states span metres to m/s^2, the series realisation's frequency response
    is off by 1e-4 relative.)"""
    control = pytest.importorskip("control")
    pytest.importorskip("slycot")
    from halfcar_tune.compute.robustness import lqg_robustness

    _, sp = car
    _, gains = tuned
    c = fixed_structure_controller(sp, gains)
    T = sp.sample_time
    alpha, P, K = independent_disk_margin(sp, c)

    m = lqg_robustness(sp, c)
    assert m.disk_margin.stable and m.disk_margin.dips
    assert min(alpha(f) for f in m.disk_margin.dips) == pytest.approx(m.disk_margin.alpha,
                                                                        rel=1e-6)
    grid = np.geomspace(0.05, 0.49 / T, 300)
    assert min(alpha(f) for f in grid) >= m.disk_margin.alpha * (1 - 1e-6)
    # python-control's closed loop (a = K y, y = P a: positive feedback) is stable
    assert np.abs(np.linalg.eigvals(control.feedback(P, K, sign=1).A)).max() < 1.0

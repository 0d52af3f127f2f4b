"""The robustness measures of a design, on the loop the car runs.

For a state-feedback gain, the continuous loop ``u = -K x`` with the scenario's actuator lag
where it declares one; for a sampled LQG controller, the sampled loop with its delay, its lag
and its estimator (:mod:`halfcar_tune.compute.margins`, :mod:`halfcar_tune.compute.static`):

- the balanced multi-loop disk margin at the actuator inputs (both channels perturbed at once);
- the slowest closed-loop time constant, every mode included (the estimator's too);
- the static behaviour: travel and force under each static load, force from each sensor offset;
- stability with each actuator's gain at 0.7 and 1.4 (each channel alone and both) and with
  the rear actuator lost (gain 0; reported, not limited);
- stability with the actuators saturated: each delivering any fraction from 0 to 1 of its
  command (:data:`SATURATED_GAINS`). A saturation's describing gain is a real number in
  ``(0, 1]``; a limit cycle of the describing-function analysis sits where the loop with such
  a pair of gains has a mode on the imaginary axis, so a loop stable for every pair (the
  passive car, both at 0, is) has none. Measured on ``paper`` under the whole recommended
  set: gain designs that met every linear limit went unstable with the front actuator at 0
  and the rear at 1 (growth rate up to 2.1 1/s), and their time-domain check settled into a
  limit cycle after a 5 cm road step, forces swinging +-500 N (docs/robust-loop.md).

:func:`robustness_constraints` turns them into the search's constraints (``<= 0`` holds) for a
scenario's ``[robustness]`` limits (:class:`~halfcar_tune.model.robustness.Robustness`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.compute.lqg import LqgController
from halfcar_tune.compute.margins import (
    DiskMargin,
    LoopResponse,
    disk_margin,
    disk_margin_at,
    sampled_loop,
    slowest_time_constant,
    slowest_time_constant_discrete,
    state_feedback_loop,
)
from halfcar_tune.compute.sampled import SampledPlant
from halfcar_tune.compute.static import (
    StaticBehaviour,
    controller_dc_gain,
    lqg_static,
    state_feedback_static,
)
from halfcar_tune.model.robustness import Robustness
from halfcar_tune.model.vehicle import HalfCar

__all__ = [
    "ACTUATOR_GAINS",
    "SATURATED_GAINS",
    "STATE_SATURATED_GAINS",
    "STATE_SATURATION_GRID",
    "GainCase",
    "RobustnessMeasures",
    "lqg_loop_damping",
    "lqg_robustness",
    "robustness_constraints",
    "saturated_cases",
    "slowest_gain_case",
    "slowest_saturated_case",
    "state_feedback_robustness",
]

Array = NDArray[np.float64]

ACTUATOR_GAINS: tuple[tuple[str, tuple[float, float]], ...] = (
    ("both x0.7", (0.7, 0.7)), ("both x1.4", (1.4, 1.4)),
    ("f1 x0.7", (0.7, 1.0)), ("f1 x1.4", (1.4, 1.0)),
    ("f2 x0.7", (1.0, 0.7)), ("f2 x1.4", (1.0, 1.4)),
    ("f2 lost", (1.0, 0.0)),
)
"""The actuator gain cases checked: name, (gain of f1, gain of f2) [-]. The loss of the rear
actuator is reported, not limited."""

LIMITED_GAIN_CASES: tuple[str, ...] = tuple(n for n, _ in ACTUATOR_GAINS if "lost" not in n)
"""The gain cases a design must stay stable in (issue: actuator gain 0.7 to 1.4)."""

SATURATION_GRID: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75, 1.0)
"""The fractions of its command [-] each saturated actuator delivers in the search's check."""


def _gain_pairs(grid: Sequence[float]) -> tuple[tuple[str, tuple[float, float]], ...]:
    """Every pair of ``grid`` [-] but the nominal (1, 1) and the passive car (0, 0), named."""
    return tuple((f"f1 x{a:g}, f2 x{b:g}", (float(a), float(b))) for a in grid for b in grid
                 if (a, b) not in ((0.0, 0.0), (1.0, 1.0)))


SATURATED_GAINS: tuple[tuple[str, tuple[float, float]], ...] = _gain_pairs(SATURATION_GRID)
"""The saturated-actuator cases the search checks on a sampled (LQG) loop: name, (fraction of
f1's command delivered, f2's) [-], 23 pairs of :data:`SATURATION_GRID` (the verification
checks a grid of 21 x 21 as well, :func:`saturated_cases`)."""

STATE_SATURATION_GRID: tuple[float, ...] = tuple(round(0.1 * k, 10) for k in range(11))
"""The fractions [-] of a state feedback's saturated cases in the search: tenths. On the
quarters of :data:`SATURATION_GRID` the gain solve found designs unstable between them,
where the verification's 21 x 21 grid looks (on ``paper``, seed 0: 19 of its 439 pairs
around f1 x0.1, f2 x0.15, growth 0.127 1/s); a state feedback's loop is small (14 states),
so its 119 cases cost some 2.4 ms a design (an LQG loop's 23 already cost more)."""
STATE_SATURATED_GAINS: tuple[tuple[str, tuple[float, float]], ...] = _gain_pairs(
    STATE_SATURATION_GRID)
"""The saturated-actuator cases the search checks on a state feedback: the 119 pairs of
:data:`STATE_SATURATION_GRID`, named as :data:`SATURATED_GAINS`."""

CONTINUOUS_BAND = (1e-3, 1e3)
"""Frequency range of the continuous loop's disk margin [Hz] (the loop has rolled off long
before 1 kHz; below 1 mHz it is at its static gain)."""
SAMPLED_LOW = 1e-4
"""Lowest frequency of the sampled loop's disk margin [Hz]; the highest is 0.499 fs."""


@dataclass(frozen=True)
class GainCase:
    """The loop with the actuators' gains changed."""

    name: str
    gains: tuple[float, float]
    """Gain of ``f1`` and ``f2`` [-] (1: nominal)."""
    stable: bool
    decay: float
    """The slowest mode's decay rate [1/s] (negative: a growing mode)."""


@dataclass(frozen=True)
class RobustnessMeasures:
    """Every robustness measure of one design's loop."""

    kind: Literal["state", "lqg"]
    """``state``: the continuous state-feedback loop; ``lqg``: the sampled controller's."""
    disk_margin: DiskMargin
    time_constant: float
    """Slowest closed-loop time constant [s] (inf: not stable)."""
    static: StaticBehaviour
    gain_cases: tuple[GainCase, ...]
    saturated: tuple[GainCase, ...] = ()
    """The loop with the actuators saturated, each delivering a fraction 0-1 of its command
    (:data:`SATURATED_GAINS`, or those asked for)."""

    @property
    def stable_gain_range(self) -> bool:
        """Stable in every limited gain case (0.7 and 1.4, each channel and both)."""
        return all(c.stable for c in self.gain_cases if c.name in LIMITED_GAIN_CASES)

    @property
    def saturated_time_constant(self) -> float:
        """The slowest time constant over the saturated cases [s] (inf: one is not stable;
        NaN: none computed)."""
        if not self.saturated:
            return math.nan
        least = min(c.decay for c in self.saturated)
        return 1.0 / least if least > 0 else math.inf

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (RFC 8259: a value that is not finite is null): SI units."""
        def num(v: float) -> float | None:
            return float(v) if math.isfinite(v) else None

        dm = self.disk_margin
        return {
            "loop": self.kind,
            "disk_margin": {"alpha": num(dm.alpha), "gain_db": num(dm.gain_db),
                            "phase_deg": num(dm.phase_deg), "frequency_hz": num(dm.frequency)},
            "time_constant_s": num(self.time_constant),
            "static_loads": [
                {"load": r.load.name, "mass_kg": r.load.mass, "place": r.load.place,
                 "travel_m": [num(v) for v in r.travel],
                 "passive_travel_m": [num(v) for v in r.passive_travel],
                 "travel_ratio": [num(v) for v in r.ratio],
                 "force_n": [num(v) for v in r.force]} for r in self.static.loads],
            "sensor_offsets": [
                {"offset": r.offset.name, "sensor": r.sensor, "value": r.offset.value,
                 "force_n": [num(v) for v in r.force], "travel_m": [num(v) for v in r.travel]}
                for r in self.static.offsets],
            "actuator_gains": [
                {"case": c.name, "gains": list(c.gains), "stable": c.stable,
                 "decay_per_s": num(c.decay)} for c in self.gain_cases],
            "saturated_actuators": [
                {"case": c.name, "fractions": list(c.gains), "stable": c.stable,
                 "decay_per_s": num(c.decay)} for c in self.saturated],
        }


def _lag_loops(car: HalfCar, K: Array, bw: float | None,
               gains: Sequence[tuple[float, float]]) -> Array:
    """The closed-loop matrices of ``u = -K x`` with each pair of actuator ``gains``, through
    the lag if any, stacked (k, n, n)."""
    g = np.asarray(gains, dtype=float)  # (k, 2)
    A, B = np.asarray(car.A, dtype=float), np.asarray(car.B, dtype=float)
    n = A.shape[0]
    if bw is None:
        return np.asarray(A[None] - np.einsum("ij,kj,jl->kil", B, g, K), dtype=float)
    wb = 2 * math.pi * bw
    Acl = np.zeros((g.shape[0], n + 2, n + 2))
    Acl[:, :n, :n] = A
    Acl[:, :n, n:] = B[None] * g[:, None, :]
    Acl[:, n:, :n] = -wb * K
    Acl[:, n:, n:] = -wb * np.eye(2)
    return Acl


def _margin_at(loop: LoopResponse, dips: Sequence[float], stable: bool) -> DiskMargin:
    """The disk margin of ``loop`` at the frequencies ``dips`` [Hz] alone
    (:func:`~halfcar_tune.compute.margins.disk_margin_at`: for a loop near one whose margin
    has these dips, the derivatives' points); 0 where the loop is unstable."""
    f = np.asarray(dips, dtype=float)
    alpha = float(disk_margin_at([loop], tuple(dips))[0]) if stable else 0.0
    return DiskMargin(alpha=alpha, frequency=math.nan, frequencies=f,
                      curve=np.full(f.size, math.nan), stable=stable, dips=tuple(f))


def state_feedback_robustness(car: HalfCar, K: Array, *, actuator_bandwidth: float | None = None,
                              points: int = 150, static: bool = True,
                              dips: Sequence[float] | None = None,
                              cases: Sequence[str] | None = None,
                              saturated: Sequence[str] | None = None) -> RobustnessMeasures:
    """The :class:`RobustnessMeasures` of ``u = -K x`` (``K`` (2, 12) [N per state unit]) on
    ``car``, through a first-order actuator lag of ``actuator_bandwidth`` [Hz] if given;
    ``points``: the disk margin's frequency grid; ``static=False`` leaves the static loads
    and offsets out (no case: for a caller that limits neither); ``dips``: the disk margin
    at these frequencies [Hz] alone (:func:`~halfcar_tune.compute.margins.disk_margin_at`:
    for a gain near one whose margin has these dips, the derivatives' points); ``cases``:
    only these of :data:`ACTUATOR_GAINS` and ``saturated`` only these of
    :data:`SATURATED_GAINS` (the derivatives' points, near a gain whose slowest cases are
    known).

    The eigenvalues of the nominal loop and of every case are one batched LAPACK call
    (the same routine on each matrix as one call each, so the same values)."""
    gain_pairs = tuple(c for c in ACTUATOR_GAINS if cases is None or c[0] in cases)
    sat_pairs = _chosen(saturated, STATE_SATURATED_GAINS)
    loops = _lag_loops(car, K, actuator_bandwidth,
                       ((1.0, 1.0), *(g for _, g in gain_pairs), *(g for _, g in sat_pairs)))
    eig = np.linalg.eigvals(loops).astype(complex)
    decays = -eig.real.max(axis=1)
    lam = eig[0]
    stable = bool(lam.real.max() < 0)
    loop = state_feedback_loop(car.A, car.B, K, actuator_bandwidth=actuator_bandwidth)
    if dips:
        dm = _margin_at(loop, dips, stable)
    else:
        dm = disk_margin(loop, stable=stable, f_min=CONTINUOUS_BAND[0],
                         f_max=CONTINUOUS_BAND[1], points=points)
    n = len(gain_pairs)
    gain_cases = _cases(gain_pairs, decays[1:1 + n])
    sat_cases = _cases(sat_pairs, decays[1 + n:])
    return RobustnessMeasures(kind="state", disk_margin=dm,
                              time_constant=slowest_time_constant(lam),
                              static=(state_feedback_static(car, K) if static
                                      else StaticBehaviour(loads=(), offsets=())),
                              gain_cases=gain_cases, saturated=sat_cases)


def _chosen(names: Sequence[str] | None,
            pool: tuple[tuple[str, tuple[float, float]], ...] = SATURATED_GAINS
            ) -> tuple[tuple[str, tuple[float, float]], ...]:
    """The cases of ``pool`` named (all of them for None)."""
    return pool if names is None else tuple(c for c in pool if c[0] in names)


def state_saturated_cases(car: HalfCar, K: Array, actuator_bandwidth: float | None,
                          pairs: Sequence[tuple[str, tuple[float, float]]] = SATURATED_GAINS
                          ) -> tuple[GainCase, ...]:
    """The loop ``u = -diag(a) K x`` for each named pair ``a`` of fractions of the command
    delivered [-] (through the lag, which commutes with a diagonal gain); the eigenvalues
    in one batched call."""
    if not pairs:
        return ()
    loops = _lag_loops(car, K, actuator_bandwidth, [g for _, g in pairs])
    return _cases(pairs, -np.linalg.eigvals(loops).real.max(axis=1))


def _cases(pairs: Sequence[tuple[str, tuple[float, float]]], decays: Array
           ) -> tuple[GainCase, ...]:
    """The named pairs with their loops' decay rates [1/s] (stable where positive)."""
    return tuple(GainCase(name, g, float(d) > 0, float(d))
                 for (name, g), d in zip(pairs, decays, strict=True))


def saturated_cases(points: int = 21) -> tuple[tuple[str, tuple[float, float]], ...]:
    """The pairs of a ``points`` x ``points`` grid of fractions over ``[0, 1]^2`` (but the
    nominal and the passive car), named as :data:`SATURATED_GAINS`: the verification's
    check between the search's points."""
    return _gain_pairs(tuple(np.linspace(0.0, 1.0, points).tolist()))


def _split_loop(sp: SampledPlant, ctrl: LqgController, gains: tuple[float, float]) -> Array:
    """The sampled loop with the applied force explicit, ``[z, a[k-1], xc]``, the actuators'
    gains on the force applied (and seen by the accelerometers)."""
    nz, nu = sp.Gam.shape
    Ap = np.zeros((nz + nu, nz + nu))
    Ap[:nz, :nz] = sp.Phi
    Bp = np.vstack([sp.Gam, np.eye(nu)])
    Cp = np.hstack([sp.Cy, sp.Dy])
    G = np.diag(gains)
    if sp.delay_samples > 0:
        Cc, Dc = ctrl.apply_row, np.zeros((nu, Cp.shape[0]))
    else:
        Cc, Dc = ctrl.C, ctrl.D
    return np.block([[Ap + Bp @ G @ Dc @ Cp, Bp @ G @ Cc], [ctrl.B @ Cp, ctrl.A]])


def _saturated_split_loop(sp: SampledPlant, ctrl: LqgController,
                          fractions: tuple[float, float]) -> Array:
    """The sampled loop of :func:`_split_loop` with each actuator delivering ``fractions``
    [-] of the command, and the controller fed the force delivered (its anti-windup: the law
    of :mod:`halfcar_tune.compute.controller_law` feeds its state the command applied through
    ``G``, ``A = A0 + G C``, ``B = B0 + G D``): the controller's state moves by
    ``A0 + G N C``, ``B0 + G N D``; with a delay the applied-command row reads the buffer,
    which holds the delivered force already."""
    G = ctrl.command_input
    cut = G @ (np.eye(2) - np.diag(fractions))
    shed = replace(ctrl, A=ctrl.A - cut @ ctrl.C, B=ctrl.B - cut @ ctrl.D)
    if sp.delay_samples > 0:
        return _split_loop(sp, shed, (1.0, 1.0))
    return _split_loop(sp, shed, fractions)


def lqg_saturated_cases(sp: SampledPlant, ctrl: LqgController,
                        pairs: Sequence[tuple[str, tuple[float, float]]] = SATURATED_GAINS
                        ) -> tuple[GainCase, ...]:
    """The sampled loop with the actuators saturated for each named pair of fractions of
    the command delivered [-] (:func:`_saturated_split_loop`); none for a controller
    without a command input ``G`` (no law that feeds it the command applied)."""
    if ctrl.command_input.shape != (ctrl.A.shape[0], 2):
        return ()
    T = sp.sample_time
    out = []
    for name, g in pairs:
        r = float(np.abs(np.linalg.eigvals(_saturated_split_loop(sp, ctrl, g))).max())
        decay = -math.log(r) / T if r > 0 else math.inf
        out.append(GainCase(name, g, r < 1, decay))
    return tuple(out)


def lqg_robustness(sp: SampledPlant, ctrl: LqgController, *, points: int = 150,
                   dips: Sequence[float] | None = None,
                   cases: Sequence[str] | None = None,
                   saturated: Sequence[str] | None = None) -> RobustnessMeasures:
    """The :class:`RobustnessMeasures` of the sampled controller ``ctrl`` on ``sp``;
    ``dips``: the disk margin at these frequencies [Hz] alone, as
    :func:`state_feedback_robustness`'s; ``cases``: only these of :data:`ACTUATOR_GAINS`
    (for a loop near one whose slowest gain case is known: the derivatives' points);
    ``saturated``: only these of :data:`SATURATED_GAINS`, likewise."""
    T = sp.sample_time
    lam = np.linalg.eigvals(_split_loop(sp, ctrl, (1.0, 1.0))).astype(complex)
    stable = bool(np.abs(lam).max() < 1)
    loop = sampled_loop(sp, ctrl)
    if dips:
        dm = _margin_at(loop, dips, stable)
    else:
        dm = disk_margin(loop, stable=stable, f_min=SAMPLED_LOW, f_max=0.499 / T,
                         points=points)
    cases_out = []
    for name, g in ACTUATOR_GAINS:
        if cases is not None and name not in cases:
            continue
        r = float(np.abs(np.linalg.eigvals(_split_loop(sp, ctrl, g))).max())
        decay = -math.log(r) / T if r > 0 else math.inf
        cases_out.append(GainCase(name, g, r < 1, decay))
    if sp.delay_samples > 0:
        Cc, Dc = ctrl.apply_row, np.zeros((2, sp.Cy.shape[0]))
    else:
        Cc, Dc = ctrl.C, ctrl.D
    static = lqg_static(sp.plant.car, sp.meas.names, controller_dc_gain(ctrl.A, ctrl.B, Cc, Dc))
    return RobustnessMeasures(kind="lqg", disk_margin=dm,
                              time_constant=slowest_time_constant_discrete(lam, T),
                              static=static, gain_cases=tuple(cases_out),
                              saturated=lqg_saturated_cases(sp, ctrl, _chosen(saturated)))


def slowest_gain_case(m: RobustnessMeasures) -> str:
    """The name of the limited actuator-gain case of least decay (the one the
    ``gain_stability`` constraint holds), or "" without one."""
    limited = [c for c in m.gain_cases if c.name in LIMITED_GAIN_CASES]
    return min(limited, key=lambda c: c.decay).name if limited else ""


def slowest_saturated_case(m: RobustnessMeasures) -> str:
    """The name of the saturated case of least decay (the one the ``saturated_stability``
    constraint holds), or "" without one."""
    return min(m.saturated, key=lambda c: c.decay).name if m.saturated else ""


def lqg_loop_damping(sp: SampledPlant, ctrl: LqgController) -> Array:
    """Damping ratio [-] of every mode of the sampled loop the controller moves: the plant,
    its actuator lag, the applied-force memory and the controller (its filter and command
    buffer) with the actuators nominal; the truth's road, delay and Wk filter states, which
    no controller moves, left out. A mode ``z`` maps to ``s = ln(z) / T``; a mode at ``z = 0``
    (a buffer) is fully damped (1)."""
    A = _split_loop(sp, ctrl, (1.0, 1.0))
    nz = sp.Phi.shape[0]
    keep = np.r_[sp.i_x, np.arange(nz, A.shape[0])]
    z = np.linalg.eigvals(A[np.ix_(keep, keep)]).astype(complex)
    r = np.abs(z)
    live = r > 1e-12
    s = np.log(np.where(live, z, 1.0)) / sp.sample_time
    mag = np.abs(s)
    return np.where(live & (mag > 0), -s.real / np.where(mag > 0, mag, 1.0), 1.0)


LIMITED_LOADS: tuple[str, ...] = ("passenger_seat1", "passenger_seat2")
"""The load cases the ``load_*`` limits hold (the luggage is reported only)."""


def robustness_constraints(m: RobustnessMeasures, limits: Robustness) -> dict[str, float]:
    """The search's constraints of the limits that are set (``<= 0``: the limit holds):

    - ``disk_margin``: ``1 - alpha / min_disk_margin``;
    - ``time_constant``: ``tau / max_time_constant - 1``;
    - ``gain_stability``: ``1 - decay / (1 / max_time_constant)`` of the slowest gain case
      (with a time-constant limit; every limited gain case as stable as the nominal must be);
    - ``load_travel_low:<load>:<axle>`` ``-ratio`` and ``load_travel_high:...``
      ``ratio / load_travel_ratio - 1`` for each seat's passenger and axle;
    - ``load_force:<load>:f<i>``: ``(force / load_force)^2 - 1``;
    - ``offset_force:<sensor>:f<i>``: ``(force / offset_force)^2 - 1`` of the worst offset of
      each sensor;
    - ``saturated_stability``: ``1 - decay * max_saturated_time_constant`` of the slowest
      saturated case (1 where none was computed: a controller without the law's ``G``).

    A loop that is not stable violates each by at least 1.
    """
    out: dict[str, float] = {}
    unstable = not m.disk_margin.stable
    if limits.min_disk_margin is not None:
        out["disk_margin"] = 1.0 - m.disk_margin.alpha / limits.min_disk_margin
    if limits.max_time_constant is not None:
        tau = m.time_constant
        out["time_constant"] = (tau / limits.max_time_constant - 1.0 if math.isfinite(tau)
                                else 1.0)
        least = min((c.decay for c in m.gain_cases if c.name in LIMITED_GAIN_CASES),
                    default=math.inf)
        out["gain_stability"] = (1.0 - least * limits.max_time_constant
                                 if math.isfinite(least) else -1.0)
    for r in m.static.loads:
        if r.load.name not in LIMITED_LOADS:
            continue
        if limits.load_travel_ratio is not None:
            for axle, ratio in zip(("front", "rear"), r.ratio, strict=True):
                ok = math.isfinite(ratio) and not unstable
                out[f"load_travel_low:{r.load.name}:{axle}"] = -ratio if ok else 1.0
                out[f"load_travel_high:{r.load.name}:{axle}"] = (
                    ratio / limits.load_travel_ratio - 1.0 if ok else 1.0)
        if limits.load_force is not None:
            for i, f in enumerate(r.force):
                out[f"load_force:{r.load.name}:f{i + 1}"] = (
                    (f / limits.load_force) ** 2 - 1.0 if not unstable else 1.0)
    if limits.offset_force is not None:
        worst: dict[str, Array] = {}
        for o in m.static.offsets:
            worst[o.sensor] = np.maximum(worst.get(o.sensor, np.zeros(2)), np.abs(o.force))
        for sensor, f in worst.items():
            for i in range(2):
                out[f"offset_force:{sensor}:f{i + 1}"] = (
                    (f[i] / limits.offset_force) ** 2 - 1.0 if not unstable else 1.0)
    if limits.max_saturated_time_constant is not None:
        # no case computed (a controller without the command input G of the law on the
        # car): the limit cannot be shown to hold
        least = min((c.decay for c in m.saturated), default=-math.inf)
        out["saturated_stability"] = (1.0 - least * limits.max_saturated_time_constant
                                      if math.isfinite(least) else
                                      (-1.0 if least > 0 else 1.0))
    return out
